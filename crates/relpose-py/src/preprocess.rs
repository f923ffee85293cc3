//! Bindings of `relpose_core::preprocess`: image loading and model input preparation, so that
//! training feeds the network exactly what inference feeds it.

use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use relpose_core::ImageSize;
use relpose_core::preprocess::{
    self, CropOffset, IMAGENET_MEAN, IMAGENET_STD, InputPolicy, ResizeKind, ResizeMode, RgbImage,
};

use crate::errors::{Class, RelposeError, to_pyerr};

/// Builds a policy from the Python arguments.
pub fn policy_from_args(
    width: u32,
    height: u32,
    resize: &str,
    shorter: Option<u32>,
    mean: [f32; 3],
    std: [f32; 3],
) -> PyResult<InputPolicy> {
    let resize = match (resize.parse::<ResizeKind>().map_err(to_pyerr)?, shorter) {
        (ResizeKind::Squash, None) => ResizeMode::Squash,
        (ResizeKind::Squash, Some(_)) => {
            return Err(PyValueError::new_err(
                "`shorter` is only used with resize=\"shorter-crop\"",
            ));
        }
        (ResizeKind::ShorterCrop, Some(shorter)) => ResizeMode::ShorterCrop { shorter },
        (ResizeKind::ShorterCrop, None) => {
            return Err(PyValueError::new_err("resize=\"shorter-crop\" needs `shorter`"));
        }
    };
    let policy = InputPolicy { size: Some(ImageSize::new(width, height)), resize, mean, std };
    policy.validate().map_err(to_pyerr)?;
    Ok(policy)
}

/// Runs `f`, turning a panic (a bug: no input should cause one) into a `RelposeError` that
/// says so, instead of pyo3's `PanicException`, which `except Exception` does not catch.
pub fn catch_panic<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_owned());
        Err(RelposeError::new_err(format!(
            "internal error in relpose (a bug, please report it): {what}"
        )))
    })
}

/// Copies a uint8 array of shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) into an RGB image.
/// The shape is checked against the image limits before anything is copied.
pub fn rgb_from_array(image: &PyReadonlyArrayDyn<'_, u8>) -> PyResult<RgbImage> {
    image_shape(image.shape())?;
    let view = image.as_array();
    match view.as_slice() {
        Some(contiguous) => rgb_from_bytes(image.shape(), contiguous),
        None => rgb_from_bytes(image.shape(), &view.iter().copied().collect::<Vec<u8>>()),
    }
}

/// The size and channel count of an image array shape, within the image limits.
fn image_shape(shape: &[usize]) -> PyResult<(ImageSize, usize)> {
    let (h, w, channels) = match shape {
        [h, w] => (*h, *w, 1),
        [h, w, c] if matches!(c, 1 | 3 | 4) => (*h, *w, *c),
        _ => {
            return Err(PyValueError::new_err(format!(
                "image must have shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), got {shape:?}"
            )));
        }
    };
    let too_big = || {
        Class::Image.err(format!(
            "image array of shape {shape:?} is too large: the limit is {} pixels a side",
            preprocess::MAX_IMAGE_SIDE
        ))
    };
    let size = ImageSize::new(
        u32::try_from(w).map_err(|_| too_big())?,
        u32::try_from(h).map_err(|_| too_big())?,
    );
    preprocess::check_image_size(size, &format!("image array of shape {shape:?}"))
        .map_err(to_pyerr)?;
    Ok((size, channels))
}

/// An RGB image from interleaved bytes of shape (H, W) or (H, W, C), C in 1, 3, 4.
fn rgb_from_bytes(shape: &[usize], bytes: &[u8]) -> PyResult<RgbImage> {
    let (size, channels) = image_shape(shape)?;
    preprocess::rgb_from_interleaved(size, channels, bytes).map_err(to_pyerr)
}

/// Floats in [0, 1] to bytes; errors name the first value outside the range.
fn float_to_u8<T>(image: &PyReadonlyArrayDyn<'_, T>) -> PyResult<(Vec<usize>, Vec<u8>)>
where
    T: numpy::Element + Copy + Into<f64>,
{
    image_shape(image.shape())?;
    let view = image.as_array();
    let mut out = Vec::with_capacity(view.len());
    for v in view.iter() {
        let v: f64 = (*v).into();
        if !(0.0..=1.0).contains(&v) {
            return Err(
                Class::Image.err(format!("float images must hold values in [0, 1], found {v}"))
            );
        }
        out.push((v * 255.0).round() as u8);
    }
    Ok((image.shape().to_vec(), out))
}

/// An image from a Python object, if it is one: a uint8 array (H, W) / (H, W, C), a float
/// array with values in [0, 1], or a PIL image (converted to RGB as the core's decoder converts
/// the same file). `None` for anything else
/// (for example a path).
///
/// With `bgr`, the last axis of an array is in blue, green, red order (as OpenCV gives images);
/// a PIL image is RGB whatever `bgr` says.
pub fn image_from_py_in(obj: &Bound<'_, PyAny>, bgr: bool) -> PyResult<Option<RgbImage>> {
    let swap = |mut image: RgbImage| {
        if bgr {
            image.pixels_mut().for_each(|p| p.0.swap(0, 2));
        }
        image
    };
    if let Ok(array) = obj.extract::<PyReadonlyArrayDyn<'_, u8>>() {
        return rgb_from_array(&array).map(swap).map(Some);
    }
    let floats = if let Ok(array) = obj.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        Some(float_to_u8(&array)?)
    } else if let Ok(array) = obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        Some(float_to_u8(&array)?)
    } else {
        None
    };
    if let Some((shape, bytes)) = floats {
        return rgb_from_bytes(&shape, &bytes).map(swap).map(Some);
    }
    // PIL images (anything with `convert`, `size` and `mode`, such as PIL.Image.Image).
    if obj.hasattr("convert")? && obj.hasattr("size")? && obj.hasattr("mode")? {
        return rgb_from_pil(obj).map(Some);
    }
    // Anything numpy can view as an array (`__array__`: a CPU torch tensor, a dask or xarray
    // array), by the array rules above; not strings and paths, which name files.
    if obj.hasattr("__array__")? && !obj.is_instance_of::<pyo3::types::PyString>() {
        let array = obj.py().import("numpy")?.call_method1("asarray", (obj,))?;
        if !array.is(obj) {
            return image_from_py_in(&array, bgr);
        }
    }
    Ok(None)
}

/// PIL modes whose pixels numpy gives as 8-bit gray, RGB or RGBA, exactly as the core's
/// decoder reads the same pixels from a file.
const PIL_BYTE_MODES: &[&str] = &["L", "RGB", "RGBA"];
/// PIL modes a PNG holds without loss: these go through an in-memory PNG and the core's
/// decoder, so they convert exactly as the same file given as a path (16-bit gray is scaled
/// to 8 bits, not clipped at 255 as PIL's `convert("RGB")` does).
const PIL_PNG_MODES: &[&str] = &["1", "LA", "P", "I;16", "I;16B"];
/// Integer gray modes that hold 16-bit images (older Pillow opens 16-bit PNGs as `I`): made
/// `I;16` first, so they too convert as the file does.
const PIL_WIDE_GRAY_MODES: &[&str] = &["I", "I;16L", "I;16N"];

/// A PIL image as 8-bit RGB by the core's decoder rules (see [`PIL_PNG_MODES`]); modes no PNG
/// holds (CMYK, YCbCr, LAB, HSV, F, ...) use PIL's own `convert("RGB")`.
fn rgb_from_pil(obj: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
    let py = obj.py();
    let numpy = py.import("numpy")?;
    let mode: String = obj.getattr("mode")?.extract()?;
    let mode = mode.as_str();
    if PIL_BYTE_MODES.contains(&mode) {
        let array = numpy.call_method1("asarray", (obj,))?;
        if let Ok(array) = array.extract::<PyReadonlyArrayDyn<'_, u8>>() {
            return rgb_from_array(&array);
        }
    }
    if PIL_PNG_MODES.contains(&mode) {
        return rgb_via_png(obj);
    }
    if PIL_WIDE_GRAY_MODES.contains(&mode) {
        let array = numpy.call_method1("asarray", (obj,))?;
        if array.getattr("size")?.extract::<usize>()? > 0 {
            let lo: i64 = array.call_method0("min")?.extract()?;
            let hi: i64 = array.call_method0("max")?.extract()?;
            if lo < 0 || hi > 65535 {
                return Err(Class::Image.err(format!(
                    "a PIL image of mode {mode} is read as 16-bit gray, so its values must \
                         lie in [0, 65535]; found [{lo}, {hi}]"
                )));
            }
        }
        let wide = array.call_method1("astype", ("uint16",))?;
        let image = py.import("PIL.Image")?.call_method1("fromarray", (wide,))?;
        return rgb_via_png(&image);
    }
    let converted = if mode == "PA" {
        obj.call_method1("convert", ("RGBA",))?
    } else {
        obj.call_method1("convert", ("RGB",))?
    };
    let array = numpy.call_method1("asarray", (converted,))?;
    let array = array.extract::<PyReadonlyArrayDyn<'_, u8>>()?;
    rgb_from_array(&array)
}

/// A PIL image written to an in-memory PNG and read back by the core's decoder.
fn rgb_via_png(image: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
    let py = image.py();
    let (width, height): (u32, u32) = image.getattr("size")?.extract()?;
    if width == 0 || height == 0 {
        // No PNG holds an empty image; the core reports the zero side when preparing it.
        return Ok(RgbImage::new(width, height));
    }
    let buffer = py.import("io")?.call_method0("BytesIO")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("format", "PNG")?;
    kwargs.set_item("compress_level", 0)?;
    image.call_method("save", (&buffer,), Some(&kwargs))?;
    let bytes: Vec<u8> = buffer.call_method0("getvalue")?.extract()?;
    py.detach(|| preprocess::decode_rgb(&bytes)).map_err(to_pyerr)
}

/// Prepares an image for a model: resize (`squash`: whole image to width x height;
/// `shorter-crop`: shorter side to `shorter`, then a width x height crop, centred unless
/// `crop_offset=(x, y)` in resized pixels is given), then `(v / 255 - mean) / std` per RGB
/// channel. `image` is uint8 of shape (H, W) or (H, W, C) with C in 1, 3, 4 (alpha dropped).
/// Returns float32 of shape (3, height, width), C-contiguous.
///
/// Limits: the image and width x height have at most 65535 pixels a side and 100 megapixels
/// in all (the environment variable RELPOSE_MAX_IMAGE_PIXELS raises the latter); beyond them
/// ImageError (a ValueError) is raised before anything large is allocated.
#[pyfunction]
#[pyo3(signature = (image, width, height, resize = "squash", shorter = None, mean = IMAGENET_MEAN, std = IMAGENET_STD, crop_offset = None))]
#[allow(clippy::too_many_arguments)]
fn prepare_image<'py>(
    py: Python<'py>,
    image: PyReadonlyArrayDyn<'py, u8>,
    width: u32,
    height: u32,
    resize: &str,
    shorter: Option<u32>,
    mean: [f32; 3],
    std: [f32; 3],
    crop_offset: Option<(u32, u32)>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    catch_panic(|| {
        let policy = policy_from_args(width, height, resize, shorter, mean, std)?;
        let rgb = rgb_from_array(&image)?;
        drop(image);
        let prepared = py.detach(move || match crop_offset {
            Some((x, y)) => preprocess::prepare_at(&rgb, &policy, CropOffset { x, y }),
            None => preprocess::prepare(&rgb, &policy),
        });
        chw_to_numpy(py, prepared.map_err(to_pyerr)?)
    })
}

/// Converts a prepared image to a (3, H, W) float32 array.
pub fn chw_to_numpy(
    py: Python<'_>,
    chw: preprocess::ChwImage,
) -> PyResult<Bound<'_, PyArray3<f32>>> {
    let shape = (3, chw.size.height as usize, chw.size.width as usize);
    let array = Array3::from_shape_vec(shape, chw.data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// Reads an image file (JPEG or PNG; grayscale, RGBA and 16-bit are converted) as uint8 RGB of
/// shape (H, W, 3), upright: its EXIF orientation applied (as ``PIL.ImageOps.exif_transpose``).
/// Raises ImageError for a truncated file, data that is not PNG or JPEG, an
/// image beyond the limits of `prepare_image` or a file over 1 GiB (RELPOSE_MAX_FILE_BYTES
/// raises it), RelposeFileNotFoundError for a missing file.
#[pyfunction]
fn load_image<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    catch_panic(|| {
        let rgb = py.detach(move || preprocess::load_rgb(&path)).map_err(to_pyerr)?;
        let shape = (rgb.height() as usize, rgb.width() as usize, 3);
        let array = Array3::from_shape_vec(shape, rgb.into_raw())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(array.into_pyarray(py))
    })
}

/// The `relpose.*` metadata entries (docs/FORMATS.md) describing an input policy, for writing
/// into `encoder.onnx`'s `metadata_props`.
#[pyfunction]
#[pyo3(signature = (width, height, resize = "squash", shorter = None, mean = IMAGENET_MEAN, std = IMAGENET_STD))]
fn input_policy_metadata<'py>(
    py: Python<'py>,
    width: u32,
    height: u32,
    resize: &str,
    shorter: Option<u32>,
    mean: [f32; 3],
    std: [f32; 3],
) -> PyResult<Bound<'py, PyDict>> {
    catch_panic(|| {
        let policy = policy_from_args(width, height, resize, shorter, mean, std)?;
        let dict = PyDict::new(py);
        for (k, v) in policy.to_metadata() {
            dict.set_item(k, v)?;
        }
        Ok(dict)
    })
}

/// Adds this module's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(prepare_image, m)?)?;
    m.add_function(wrap_pyfunction!(load_image, m)?)?;
    m.add_function(wrap_pyfunction!(input_policy_metadata, m)?)?;
    Ok(())
}
