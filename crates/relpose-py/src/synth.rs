//! Bindings of `relpose_core::synth`: synthetic image pairs with exact ground truth as
//! numpy arrays, rendered without the GIL.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use relpose_core::ImageSize;
use relpose_core::synth::{
    Family, PairSample, RigChoice, SceneSampler, SynthConfig, SynthError, TextureBank,
};

use crate::errors::to_pyerr;

/// The texture bank of the last call, reused while its folder and settings stay the same
/// (building it decodes every photograph).
type BankKey = (Option<PathBuf>, usize, u64);
static BANK: Mutex<Option<(BankKey, Arc<TextureBank>)>> = Mutex::new(None);

fn sampler_for(config: SynthConfig) -> Result<SceneSampler, SynthError> {
    config.validate()?;
    let key: BankKey = (config.textures_dir.clone(), config.procedural_textures, config.bank_seed);
    let cached = BANK
        .lock()
        .ok()
        .and_then(|g| g.as_ref().filter(|(k, _)| *k == key).map(|(_, b)| Arc::clone(b)));
    if let Some(bank) = cached {
        return SceneSampler::with_bank(config, bank);
    }
    let sampler = SceneSampler::new(config)?;
    if let Ok(mut g) = BANK.lock() {
        *g = Some((key, Arc::clone(sampler.bank())));
    }
    Ok(sampler)
}

/// Everything of a batch as flat buffers, filled without the GIL.
struct Flat {
    image_a: Vec<u8>,
    image_b: Vec<u8>,
    q: Vec<f64>,
    t: Vec<f64>,
    k_a: Vec<f64>,
    k_b: Vec<f64>,
    pose_a: Vec<f64>,
    pose_b: Vec<f64>,
    textured: Vec<bool>,
    baseline: Vec<f64>,
    baseline_m: Vec<f64>,
    rotation_deg: Vec<f64>,
    index: Vec<u64>,
    rig: Vec<&'static str>,
    family: Vec<&'static str>,
}

fn flatten(samples: Vec<PairSample>) -> Flat {
    let n = samples.len();
    let mut f = Flat {
        image_a: Vec::new(),
        image_b: Vec::new(),
        q: Vec::with_capacity(4 * n),
        t: Vec::with_capacity(3 * n),
        k_a: Vec::with_capacity(9 * n),
        k_b: Vec::with_capacity(9 * n),
        pose_a: Vec::with_capacity(12 * n),
        pose_b: Vec::with_capacity(12 * n),
        textured: Vec::with_capacity(n),
        baseline: Vec::with_capacity(n),
        baseline_m: Vec::with_capacity(n),
        rotation_deg: Vec::with_capacity(n),
        index: Vec::with_capacity(n),
        rig: Vec::with_capacity(n),
        family: Vec::with_capacity(n),
    };
    for s in samples {
        f.image_a.extend_from_slice(s.image_a.as_raw());
        f.image_b.extend_from_slice(s.image_b.as_raw());
        f.q.extend_from_slice(&s.relative.q_wxyz());
        f.t.extend_from_slice(&s.relative.t());
        for (k, cam) in [(&mut f.k_a, &s.camera_a), (&mut f.k_b, &s.camera_b)] {
            for r in 0..3 {
                for c in 0..3 {
                    k.push(cam.k[(r, c)]);
                }
            }
        }
        for (p, cam) in [(&mut f.pose_a, &s.camera_a), (&mut f.pose_b, &s.camera_b)] {
            let m = cam.pose.matrix3x4();
            for r in 0..3 {
                for c in 0..4 {
                    p.push(m[(r, c)]);
                }
            }
        }
        f.textured.push(s.tag.textured);
        f.baseline.push(s.tag.baseline);
        f.baseline_m.push(s.tag.baseline_m);
        f.rotation_deg.push(s.tag.rotation_deg);
        f.index.push(s.index);
        f.rig.push(s.tag.rig.as_str());
        f.family.push(s.tag.rig.family());
    }
    f
}

/// Renders synthetic image pairs with exact ground truth.
///
/// Signature::
///
///     synth_pairs(seed: int, start: int, count: int, width: int = 227, height: int = 227,
///                 family: str = "mixed", rig: str = "random", textureless_share: float = 0.3,
///                 textures_dir: str | None = None, supersample: int = 2, noise: bool = True,
///                 photo_share: float = 0.5, photo_effects: bool = False,
///                 specular: bool = False)
///                 -> dict[str, numpy.ndarray | list[str]]
///
/// Sample ``i`` of a call is sample ``start + i`` of the stream of ``seed``: the same
/// (seed, index) always gives the same pixels and poses, whatever ``start``/``count`` split
/// is used. ``family`` is ``"object"`` (object group on a table, cameras around it),
/// ``"free"`` (room or street, cameras moving freely around a common point), ``"forward"``
/// (room or street, the second camera ahead of or behind the first: driving, walking),
/// ``"handheld"`` (turned on the spot, tiny baseline) or ``"mixed"`` (object and free, half
/// each). ``rig``
/// picks the object family's cameras: ``"dtu49"``/``"dtu64"`` (the real DTU robot
/// positions, 1600x1200 intrinsics squashed to width x height), ``"ring"`` (Middlebury-like
/// ring, focal 5.2x the width, rolls of 0/90/180 degrees), ``"cap"`` (random lens on a sphere
/// cap) or ``"random"`` (a mix of these). ``textures_dir`` is a folder of .png/.jpg
/// photographs used as textures (e.g. ``skimage.data_dir``); ``photo_share`` of textured
/// surfaces show a photograph then. ``photo_effects`` gives each view vignetting, blur and
/// JPEG compression, drawn per view (off: the same pixels as before the option existed).
/// ``specular`` gives 60 % of the surfaces specular highlights (Blinn-Phong, random strength
/// and sharpness per surface; the same materials in both views), also without changing
/// anything but the pixels.
/// The images are rendered without holding the GIL.
///
/// Returns a dict with (N = count, H = height, W = width):
///
/// - ``image_a``, ``image_b``: uint8 (N, H, W, 3), RGB.
/// - ``q``: float64 (N, 4), relative rotation (w, x, y, z) with w >= 0, camera A -> B.
/// - ``t``: float64 (N, 3), unit relative translation: ``x_b = R x_a + t``.
/// - ``k_a``, ``k_b``: float64 (N, 3, 3), intrinsics for the W x H images.
/// - ``pose_a``, ``pose_b``: float64 (N, 3, 4), world-to-camera ``[R | t]`` (metric, world
///   units: millimetres for the object family, metres for free motion).
/// - ``textured``: bool (N,), false for textureless scenes (one albedo per surface).
/// - ``baseline``: float64 (N,), centre distance over the distance from A to the point both
///   cameras look at.
/// - ``baseline_m``: float64 (N,), centre distance in metres.
/// - ``rotation_deg``: float64 (N,), relative rotation angle in degrees.
/// - ``index``: uint64 (N,), the sample indices.
/// - ``rig``: list[str], one of ``dtu49``, ``dtu64``, ``ring``, ``cap``, ``free``,
///   ``forward``, ``handheld``.
/// - ``family``: list[str], ``object``, ``free``, ``forward`` or ``handheld``.
///
/// Limits: ``width`` x ``height`` at most 65535 a side and 100 megapixels in all (the
/// environment variable ``RELPOSE_MAX_IMAGE_PIXELS`` raises the latter); the images of one
/// call at most 4 GiB (``count * 2 * height * width * 3`` bytes: ask for fewer pairs per call).
///
/// Raises ValueError for bad settings or sizes beyond the limits, FileNotFoundError/OSError
/// for a bad textures_dir.
#[pyfunction]
#[pyo3(signature = (seed, start, count, width = 227, height = 227, family = "mixed", rig = "random", textureless_share = 0.3, textures_dir = None, supersample = 2, noise = true, photo_share = 0.5, photo_effects = false, specular = false))]
#[allow(clippy::too_many_arguments)]
fn synth_pairs<'py>(
    py: Python<'py>,
    seed: u64,
    start: u64,
    count: usize,
    width: u32,
    height: u32,
    family: &str,
    rig: &str,
    textureless_share: f64,
    textures_dir: Option<PathBuf>,
    supersample: u32,
    noise: bool,
    photo_share: f64,
    photo_effects: bool,
    specular: bool,
) -> PyResult<Bound<'py, PyDict>> {
    crate::preprocess::catch_panic(|| {
        let config = SynthConfig::default()
            .with_seed(seed)
            .with_size(ImageSize::new(width, height))
            .with_family(family.parse::<Family>().map_err(to_pyerr)?)
            .with_rig(rig.parse::<RigChoice>().map_err(to_pyerr)?)
            .with_textureless_share(textureless_share)
            .with_photo_share(photo_share)
            .with_supersample(supersample)
            .with_noise(noise)
            .with_photo_effects(photo_effects)
            .with_specular(specular)
            .with_textures_dir(textures_dir);
        let flat = py
            .detach(move || -> Result<Flat, SynthError> {
                let sampler = sampler_for(config)?;
                Ok(flatten(sampler.batch(start, count)?))
            })
            .map_err(to_pyerr)?;
        let (n, h, w) = (count, height as usize, width as usize);
        let d = PyDict::new(py);
        d.set_item("image_a", PyArray1::from_vec(py, flat.image_a).reshape([n, h, w, 3])?)?;
        d.set_item("image_b", PyArray1::from_vec(py, flat.image_b).reshape([n, h, w, 3])?)?;
        d.set_item("q", PyArray1::from_vec(py, flat.q).reshape([n, 4])?)?;
        d.set_item("t", PyArray1::from_vec(py, flat.t).reshape([n, 3])?)?;
        d.set_item("k_a", PyArray1::from_vec(py, flat.k_a).reshape([n, 3, 3])?)?;
        d.set_item("k_b", PyArray1::from_vec(py, flat.k_b).reshape([n, 3, 3])?)?;
        d.set_item("pose_a", PyArray1::from_vec(py, flat.pose_a).reshape([n, 3, 4])?)?;
        d.set_item("pose_b", PyArray1::from_vec(py, flat.pose_b).reshape([n, 3, 4])?)?;
        d.set_item("textured", PyArray1::from_vec(py, flat.textured))?;
        d.set_item("baseline", PyArray1::from_vec(py, flat.baseline))?;
        d.set_item("baseline_m", PyArray1::from_vec(py, flat.baseline_m))?;
        d.set_item("rotation_deg", PyArray1::from_vec(py, flat.rotation_deg))?;
        d.set_item("index", PyArray1::from_vec(py, flat.index))?;
        d.set_item("rig", flat.rig)?;
        d.set_item("family", flat.family)?;
        Ok(d)
    })
}

/// Adds this module's functions and classes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(synth_pairs, m)?)?;
    Ok(())
}
