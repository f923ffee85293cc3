//! Bindings of `relpose_core::model` and `relpose_core::pipeline`: the `Estimator` class (a
//! loaded Siamese model, with XFeat for the `features` and `two-stage` methods), whose
//! results are `PoseEstimate` objects (`RelativePose`s with their record). Arguments are
//! converted to owned Rust values under the GIL; the work runs with the GIL released.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Mutex;

use numpy::ndarray::ArrayD;
use numpy::{IntoPyArray, PyArray3, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use relpose_core::features::LighterGlueOptions;
use relpose_core::model::{
    Embedding, Model, ModelError, ModelOptions, check_batch_size, check_threads,
};
use relpose_core::pipeline::config::{
    DEFAULT_KEYPOINTS, DEFAULT_MAX_KEYPOINTS, DEFAULT_MAX_SIDE, MIN_FOCAL_SUPPORT, MIN_MATCH_SCORE,
    Matcher, Method, PRIOR_FOCAL, TwoStageOptions,
};
use relpose_core::pipeline::images::InputImage;
use relpose_core::pipeline::intrinsics::{IntrinsicsOptions, IntrinsicsTable};
use relpose_core::pipeline::{
    Estimator as CoreEstimator, EstimatorConfig, PairListOptions, RunControl,
};
use relpose_core::preprocess::{self, PreprocessError, RgbImage};
use relpose_core::records::PairRecord;
use relpose_core::source::{Cancel, ImageSource, Progress};

use crate::errors::to_pyerr;
use crate::methods::{PyPoseEstimate, k_from_py, pairs_from_py};
use crate::pose::PyRelativePose;
use crate::preprocess::chw_to_numpy;
use crate::records::to_py;

/// What `estimate_batch` shares an encoding by: a path by value, anything else by identity.
#[derive(PartialEq, Eq, Hash)]
enum InputKey {
    Path(PathBuf),
    Object(usize),
}

/// An image argument: a path (decoded in Rust) or an array already in memory.
pub(crate) enum Input {
    Path(PathBuf),
    Array(RgbImage),
}

impl ImageSource for Input {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        match self {
            Self::Path(p) => preprocess::load_rgb(p),
            Self::Array(a) => Ok(a.clone()),
        }
    }
    fn label(&self) -> String {
        match self {
            Self::Path(p) => p.display().to_string(),
            Self::Array(a) => format!("{}x{} array", a.width(), a.height()),
        }
    }
    fn path(&self) -> Option<&std::path::Path> {
        match self {
            Self::Path(p) => Some(p),
            Self::Array(_) => None,
        }
    }
}

/// The core's view of an argument: its decoded image, its file (for the EXIF), its K.
fn input_image<'a>(
    input: &'a Input,
    image: &'a RgbImage,
    k: Option<relpose_core::nalgebra::Matrix3<f64>>,
) -> InputImage<'a> {
    InputImage { image, path: input.path(), k }
}

/// A path, an array (its last axis in `channels` order: `"rgb"`, or `"bgr"` as OpenCV gives
/// images) or a PIL image, as the core's input.
pub(crate) fn extract_input_in(obj: &Bound<'_, PyAny>, channels: &str) -> PyResult<Input> {
    let bgr = match channels {
        "rgb" => false,
        "bgr" => true,
        other => {
            return Err(PyValueError::new_err(format!(
                "channels must be 'rgb' or 'bgr' (the order of an array's last axis), got {other:?}"
            )));
        }
    };
    if let Some(image) = crate::preprocess::image_from_py_in(obj, bgr)? {
        return Ok(Input::Array(image));
    }
    if let Ok(path) = obj.extract::<PathBuf>() {
        return Ok(Input::Path(path));
    }
    Err(PyTypeError::new_err(format!(
        "an image is a path (str or os.PathLike), a numpy array (H, W) / (H, W, 3) / (H, W, 4) of \
         uint8 or of floats in [0, 1] (or anything with __array__, such as a CPU torch tensor in \
         that layout), or a PIL image; got {}",
        obj.get_type().name()?
    )))
}

/// A relative-pose estimator on ONNX Runtime, the core's `Estimator` (the one the CLI runs:
/// same options, same defaults, same records). `model` is a model folder (encoder.onnx +
/// head.onnx) or None for the model embedded in relpose; `method` is ``"cnn"`` (the Siamese
/// CNN), ``"features"`` (XFeat matches + the robust solver) or ``"two-stage"`` (the CNN's
/// pose as the prior of matching, the CNN where matching fails; the default, as ``relpose
/// infer --method``). Only the networks of the method are loaded: `embed`, `embed_batch`,
/// `estimate_embedded`, `prepare` and retrieval need the CNN (``"cnn"``, ``"two-stage"``).
/// `intrinsics` (fx, fy, cx, cy of every image), `intrinsics_file` and `exif` as
/// ``--intrinsics``, ``--intrinsics-file`` and ``--no-exif``; `keypoints`, `max_keypoints`,
/// `feature_max_side` (None: the stored size), `min_match_score`, `matcher` (``"lighterglue"``
/// or ``"mnn"``), `match_threshold` (None: LighterGlue's default), `focal_support`,
/// `prior_focal` and `min_inliers` as ``--keypoints``, ``--max-keypoints``, ``--feature-max-side``,
/// ``--min-match-score``, ``--matcher``, ``--match-threshold``, ``--focal-support``,
/// ``--prior-focal`` and ``--min-inliers``.
#[pyclass(frozen, module = "relpose._relpose")]
pub struct Estimator {
    pub(crate) inner: CoreEstimator,
}

fn embedding_from(array: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Embedding>> {
    let a = array
        .extract::<PyReadonlyArrayDyn<'_, f32>>()
        .map_err(|_| PyTypeError::new_err(format!("{what} must be a float32 numpy array")))?;
    let shape = a.shape().to_vec();
    let view = a.as_array();
    let data: Vec<f32> = view.iter().copied().collect();
    let bad = || {
        PyValueError::new_err(format!(
            "{what} must have shape (D,) or (N, D), or (C, h, w) or (N, C, h, w) for a model \
             whose embeddings are maps of any size; got {shape:?}"
        ))
    };
    if shape.contains(&0) {
        return Err(bad());
    }
    let split = |n: usize, one: &[usize]| -> PyResult<Vec<Embedding>> {
        let per: usize = one.iter().product();
        data.chunks_exact(per)
            .take(n)
            .map(|c| Embedding::with_shape(c.to_vec(), one.to_vec()).ok_or_else(bad))
            .collect()
    };
    match shape.as_slice() {
        [_] => Ok(vec![Embedding::flat(data)]),
        [n, d] => split(*n, &[*d]),
        [_, _, _] => split(1, &shape),
        [n, rest @ ..] if rest.len() == 3 => split(*n, rest),
        _ => Err(bad()),
    }
}

/// A numpy array of embeddings, each with `one`'s shape: (D,) or (N, D) for vectors and
/// fixed-size maps (flattened), (C, h, w) or (N, C, h, w) for maps of any size.
fn embeddings_to_array<'py>(
    py: Python<'py>,
    model: &Model,
    embeddings: Vec<Embedding>,
    batch: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let maps = model.takes_maps_of_any_size();
    let shape_of = |e: &Embedding| if maps { e.shape().to_vec() } else { vec![e.values().len()] };
    let one = embeddings.first().map_or_else(|| vec![0], shape_of);
    if let Some(other) = embeddings.iter().map(shape_of).find(|s| *s != one) {
        return Err(PyValueError::new_err(format!(
            "the images give embeddings of different shapes ({one:?} and {other:?}: images of \
             different sizes in a model that takes any size); embed them one at a time"
        )));
    }
    let mut dims = if batch { vec![embeddings.len()] } else { Vec::new() };
    dims.extend(&one);
    let flat: Vec<f32> = embeddings.into_iter().flat_map(Embedding::into_values).collect();
    let array =
        ArrayD::from_shape_vec(dims, flat).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

impl Estimator {
    /// How a pair list is run from Python: images under `dir`, the cache on, and a cancel
    /// flag of its own (set on Ctrl-C).
    fn list_options(&self, dir: PathBuf, keep_going: bool) -> (PairListOptions, Cancel) {
        let cancel = Cancel::new();
        let options = PairListOptions {
            images_dir: dir,
            control: RunControl { keep_going, cache: true, cancel: cancel.clone() },
        };
        (options, cancel)
    }

    /// The CNN, or why there is none: `embed`, `prepare` and retrieval need it.
    pub(crate) fn cnn(&self) -> PyResult<&Model> {
        self.inner.cnn().ok_or_else(|| {
            PyValueError::new_err(
                "the features method loads no CNN; embeddings and retrieval need \
                 Estimator(method=\"cnn\") or method=\"two-stage\"",
            )
        })
    }
}

// The keyword defaults above are literals (so that Python's signature shows them): the core's.
const _: () = assert!(DEFAULT_KEYPOINTS == 2048 && DEFAULT_MAX_KEYPOINTS == 4096);
const _: () = assert!(DEFAULT_MAX_SIDE == 1600 && MIN_MATCH_SCORE == 0.4);
const _: () = assert!(MIN_FOCAL_SUPPORT == 0.9 && PRIOR_FOCAL == 1.0);

#[pymethods]
impl Estimator {
    #[new]
    #[pyo3(signature = (
        model = None, threads = None, batch_size = 16, runtime = None, method = "two-stage",
        intrinsics = None, intrinsics_file = None, exif = true,
        keypoints = 2048, max_keypoints = 4096, feature_max_side = Some(1600),
        min_match_score = 0.4, matcher = "lighterglue", match_threshold = None,
        focal_support = 0.9, prior_focal = 1.0, min_inliers = 0
    ),
    // As the signature above, with feature_max_side's default as Python writes it (pyo3 shows
    // `Some(1600)` as `...`); tests/test_package.py checks the two agree.
    text_signature = "(model=None, threads=None, batch_size=16, runtime=None, \
        method='two-stage', intrinsics=None, intrinsics_file=None, exif=True, keypoints=2048, \
        max_keypoints=4096, feature_max_side=1600, min_match_score=0.4, matcher='lighterglue', \
        match_threshold=None, focal_support=0.9, prior_focal=1.0, min_inliers=0)")]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments
    fn new(
        py: Python<'_>,
        model: Option<PathBuf>,
        threads: Option<i64>,
        batch_size: i64,
        runtime: Option<PathBuf>,
        method: &str,
        intrinsics: Option<[f64; 4]>,
        intrinsics_file: Option<PathBuf>,
        exif: bool,
        keypoints: usize,
        max_keypoints: usize,
        feature_max_side: Option<u32>,
        min_match_score: f64,
        matcher: &str,
        match_threshold: Option<f32>,
        focal_support: f64,
        prior_focal: f64,
        min_inliers: usize,
    ) -> PyResult<Self> {
        let method: Method = method.parse().map_err(PyValueError::new_err)?;
        let matcher: Matcher = matcher.parse().map_err(PyValueError::new_err)?;
        // the CLI's --keypoints, --max-keypoints, --feature-max-side (None: the stored size),
        // --min-match-score, --matcher, --match-threshold, --focal-support, --prior-focal
        let mut lighterglue = LighterGlueOptions::default();
        if let Some(p) = match_threshold {
            lighterglue.min_score = p;
        }
        let two_stage = TwoStageOptions {
            matcher,
            keypoints,
            max_keypoints,
            max_side: feature_max_side,
            min_match_score,
            lighterglue,
            min_focal_support: focal_support,
            prior_focal,
            required_inliers: min_inliers,
            ..TwoStageOptions::default()
        };
        let batch_size = check_batch_size(i128::from(batch_size))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let mut runtime_options = ModelOptions::default().with_batch_size(batch_size);
        if let Some(t) = threads {
            let t = check_threads(t).map_err(|e| PyValueError::new_err(e.to_string()))?;
            runtime_options = runtime_options.with_threads(t);
        }
        if let Some(r) = runtime {
            runtime_options = runtime_options.with_runtime_library(r);
        }
        // Inside Python, the onnxruntime package of this interpreter is the natural runtime
        // (after an explicit one and ORT_DYLIB_PATH).
        if let Some(host) = this_pythons_onnxruntime(py) {
            runtime_options = runtime_options.with_host_runtime_library(host);
        }
        let table = match &intrinsics_file {
            Some(f) => py
                .detach(|| IntrinsicsTable::read(f))
                .map_err(|e| to_pyerr(relpose_core::pipeline::EstimateError::from(e)))?,
            None => IntrinsicsTable::default(),
        };
        let config = EstimatorConfig {
            method,
            model,
            runtime: runtime_options,
            two_stage,
            intrinsics: IntrinsicsOptions { every: intrinsics, table, exif },
        };
        let inner = py.detach(move || CoreEstimator::load(config)).map_err(to_pyerr)?;
        Ok(Self { inner })
    }

    /// The method: ``"cnn"``, ``"features"`` or ``"two-stage"``.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method().name()
    }

    /// Where the model came from, its architecture, description, input policy, metadata and
    /// the ONNX Runtime library loaded.
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = self.inner.cnn_info();
        let d = PyDict::new(py);
        d.set_item("source", info.map(|i| &i.source))?;
        d.set_item("arch", info.map(|i| &i.arch))?;
        d.set_item("description", info.map(|i| &i.description))?;
        d.set_item("input_size", info.and_then(|i| i.policy.size.map(|s| (s.width, s.height))))?;
        let meta = PyDict::new(py);
        for (k, v) in info.iter().flat_map(|i| &i.metadata) {
            meta.set_item(k, v)?;
        }
        d.set_item("metadata", meta)?;
        d.set_item("runtime", relpose_core::model::loaded_library())?;
        Ok(d)
    }

    /// The image as the model sees it: float32 (3, H, W). `channels`: the order of an
    /// array's last axis, ``"rgb"`` or ``"bgr"`` (OpenCV's), as for every image argument.
    #[pyo3(signature = (image, channels = "rgb"))]
    fn prepare<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        channels: &str,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let input = extract_input_in(image, channels)?;
        let model = self.cnn()?;
        let chw =
            py.detach(|| input.load().and_then(|img| model.prepare(&img))).map_err(to_pyerr)?;
        chw_to_numpy(py, chw)
    }

    /// The relative pose from image `a` to image `b` (paths, arrays or PIL images) by the
    /// estimator's method, as a `PoseEstimate`. `K_a`, `K_b`: intrinsics of each image (3x3
    /// or (fx, fy, cx, cy), in pixels of the image upright: a path's EXIF orientation is
    /// applied on decode, arrays and PIL images are taken as given), first before the
    /// estimator's `intrinsics`, `intrinsics_file` and the EXIF (features and two-stage only).
    /// Raises `GeometryError` when the features method finds no pose (none at all, or one
    /// under `min_inliers`). `channels`: ``"bgr"`` for arrays in OpenCV's order (files and PIL
    /// images are read as they are).
    #[pyo3(signature = (a, b, K_a = None, K_b = None, channels = "rgb"))]
    #[allow(non_snake_case)] // K as in the docs
    fn estimate(
        &self,
        py: Python<'_>,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        K_a: Option<&Bound<'_, PyAny>>,
        K_b: Option<&Bound<'_, PyAny>>,
        channels: &str,
    ) -> PyResult<Py<PyPoseEstimate>> {
        if self.inner.method() == Method::Cnn && (K_a.is_some() || K_b.is_some()) {
            return Err(PyValueError::new_err(
                "K_a / K_b are used by the features and two-stage methods; the cnn method \
                 takes none (Estimator(method=\"two-stage\"))",
            ));
        }
        let k_a = K_a.map(|k| k_from_py(k, "K_a")).transpose()?;
        let k_b = K_b.map(|k| k_from_py(k, "K_b")).transpose()?;
        let (a, b) = (extract_input_in(a, channels)?, extract_input_in(b, channels)?);
        let pair = PairRecord {
            image_a: Some(a.label()),
            image_b: Some(b.label()),
            ..PairRecord::default()
        };
        let files = match (&a, &b) {
            (Input::Path(a), Input::Path(b)) => Some([a.clone(), b.clone()]),
            _ => None,
        };
        let estimate = py
            .detach(|| {
                let load = |i: &Input| {
                    i.load().map_err(|source| ModelError::Image { label: i.label(), source })
                };
                let (ia, ib) = rayon::join(|| load(&a), || load(&b));
                let (ia, ib) = (ia?, ib?);
                let (ia, ib) = (input_image(&a, &ia, k_a), input_image(&b, &ib, k_b));
                self.inner.estimate(&pair, &ia, &ib)
            })
            .map_err(to_pyerr)?;
        let why = format!(
            "{} found no pose: {} inliers among the matches (try method=\"two-stage\", or give K_a and K_b)",
            estimate.record.method,
            estimate.record.inliers.unwrap_or(0)
        );
        PyPoseEstimate::from_estimate(py, estimate, files)?
            .ok_or_else(|| crate::errors::Class::Geometry.err(why))
    }

    /// Runs the estimator's method over a pair list, as ``relpose infer --pairs`` does: `pairs`
    /// is a pair-list file (JSON or CSV) or a list of dicts in that format; relative image
    /// paths are resolved against `images_dir` (default: the file's folder, or the working
    /// folder for a list). Returns one estimate record (dict, docs/FORMATS.md) per pair, in
    /// order. With `keep_going`, pairs whose images cannot be read (or whose intrinsics are
    /// rejected) are failed records instead of an error.
    #[pyo3(signature = (pairs, images_dir = None, keep_going = false))]
    fn estimate_pairs<'py>(
        &self,
        py: Python<'py>,
        pairs: &Bound<'py, PyAny>,
        images_dir: Option<PathBuf>,
        keep_going: bool,
    ) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let (list, dir) = pairs_from_py(py, pairs, images_dir)?;
        let (options, cancel) = self.list_options(dir, keep_going);
        let run = interruptible(py, |check| {
            self.inner.run_pair_list(&list, &options, &cancel_on_break(check, &cancel))
        })?;
        run.records.iter().map(|r| to_py(py, r)).collect()
    }

    /// Runs the estimator's method over a pair list (as :meth:`estimate_pairs`) and writes a
    /// COLMAP database `out` of its matches, as ``relpose export-colmap --out database.db``
    /// does (docs/FORMATS.md, "COLMAP database"): one camera per image, keypoints, matches and
    /// two-view geometries, which ``pycolmap.incremental_mapping`` reads. Images are named
    /// relative to `image_root` (default: the folder that holds them all). Returns what the
    /// database holds: a dict of ``images``, ``calibrated_images``, ``pairs``, ``matches``,
    /// ``inliers``, ``repeated_pairs``, ``same_image_pairs``, ``image_root``, ``turned``
    /// (images stored with an EXIF orientation) and ``records`` (one estimate record a pair).
    #[pyo3(signature = (pairs, out, images_dir = None, image_root = None, keep_going = false))]
    fn export_colmap<'py>(
        &self,
        py: Python<'py>,
        pairs: &Bound<'py, PyAny>,
        out: PathBuf,
        images_dir: Option<PathBuf>,
        image_root: Option<PathBuf>,
        keep_going: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        use relpose_core::export::colmap_database::export_pairs;
        let (list, dir) = pairs_from_py(py, pairs, images_dir)?;
        let (options, cancel) = self.list_options(dir, keep_going);
        let exported = interruptible(py, |check| {
            let report = cancel_on_break(check, &cancel);
            export_pairs(&self.inner, &list, &options, image_root.as_deref(), &out, &report)
        })?;
        let d = to_py(py, &exported.summary)?.cast_into::<PyDict>()?;
        d.set_item("image_root", exported.image_root.display().to_string())?;
        let turned: Vec<String> = exported.turned.iter().map(|p| p.display().to_string()).collect();
        d.set_item("turned", turned)?;
        let records: Vec<Bound<'py, PyAny>> =
            exported.run.records.iter().map(|r| to_py(py, r)).collect::<PyResult<_>>()?;
        d.set_item("records", records)?;
        Ok(d)
    }

    /// The estimates of many pairs `[(a, b), ...]` by the estimator's method, as
    /// :meth:`estimate` gives them (a `PoseEstimate` with its record and matches), each
    /// distinct path, or array object, decoded, encoded (the Siamese cache) and, for
    /// `features` and `two-stage`, detected once. With `keep_going`, pairs whose images cannot
    /// be read give None instead of raising; a pair `features` finds no pose for gives None.
    #[pyo3(signature = (pairs, keep_going = false, channels = "rgb"))]
    fn estimate_batch(
        &self,
        py: Python<'_>,
        pairs: Vec<(Bound<'_, PyAny>, Bound<'_, PyAny>)>,
        keep_going: bool,
        channels: &str,
    ) -> PyResult<Vec<Option<Py<PyPoseEstimate>>>> {
        let mut inputs: Vec<Input> = Vec::new();
        // Paths are shared by value (the path itself, not its display string), arrays and
        // images by identity (the objects live in `pairs` for the whole call).
        let mut seen: HashMap<InputKey, usize> = HashMap::new();
        let mut index = |obj: &Bound<'_, PyAny>| -> PyResult<usize> {
            let key = match obj.extract::<PathBuf>() {
                Ok(p) => InputKey::Path(p),
                Err(_) => InputKey::Object(obj.as_ptr() as usize),
            };
            if let Some(&i) = seen.get(&key) {
                return Ok(i);
            }
            inputs.push(match &key {
                InputKey::Path(p) => Input::Path(p.clone()),
                InputKey::Object(_) => extract_input_in(obj, channels)?,
            });
            seen.insert(key, inputs.len() - 1);
            Ok(inputs.len() - 1)
        };
        let mut jobs = Vec::with_capacity(pairs.len());
        for (a, b) in &pairs {
            jobs.push((index(a)?, index(b)?));
        }
        let found = interruptible(py, |check| {
            self.inner.estimate_image_pairs(&inputs, &jobs, keep_going, check)
        })?;
        let file = |i: usize| match &inputs[i] {
            Input::Path(p) => Some(p.clone()),
            _ => None,
        };
        let mut estimates = Vec::with_capacity(found.len());
        for (estimate, &(a, b)) in found.into_iter().zip(&jobs) {
            let Some(estimate) = estimate else {
                estimates.push(None);
                continue;
            };
            let files = file(a).zip(file(b)).map(|(a, b)| [a, b]);
            estimates.push(PyPoseEstimate::from_estimate(py, estimate, files)?);
        }
        Ok(estimates)
    }

    /// The embedding of one image: float32 (D,); (C, h, w) for a model whose embeddings are
    /// feature maps of any size (their size follows the image's).
    #[pyo3(signature = (image, channels = "rgb"))]
    fn embed<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        channels: &str,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let input = extract_input_in(image, channels)?;
        let model = self.cnn()?;
        let emb = py
            .detach(|| {
                let img = input
                    .load()
                    .map_err(|source| ModelError::Image { label: input.label(), source })?;
                let chw = model
                    .prepare(&img)
                    .map_err(|source| ModelError::Image { label: input.label(), source })?;
                model.encode(&[&chw])
            })
            .map_err(to_pyerr)?;
        embeddings_to_array(py, model, emb, false)
    }

    /// The embeddings of several images in batched encoder runs: float32 (N, D); (N, C, h, w)
    /// for a model whose embeddings are maps of any size (the images then need one size).
    #[pyo3(signature = (images, channels = "rgb"))]
    fn embed_batch<'py>(
        &self,
        py: Python<'py>,
        images: Vec<Bound<'py, PyAny>>,
        channels: &str,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let inputs: Vec<Input> =
            images.iter().map(|i| extract_input_in(i, channels)).collect::<PyResult<_>>()?;
        let model = self.cnn()?;
        let embeddings = interruptible(py, |check| model.embed_images(&inputs, check))?;
        embeddings_to_array(py, model, embeddings, true)
    }

    /// The relative pose from embeddings: `a`, `b` float32 (D,) (or (C, h, w) maps) give one
    /// RelativePose; (N, D) (or (N, C, h, w)) give a list of N.
    fn estimate_embedded(
        &self,
        py: Python<'_>,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
    ) -> PyResult<Py<PyAny>> {
        let single = a
            .extract::<PyReadonlyArrayDyn<'_, f32>>()
            .map(|x| x.ndim() == 1 || x.ndim() == 3)
            .unwrap_or(false);
        let ea = embedding_from(a, "a")?;
        let eb = embedding_from(b, "b")?;
        if ea.len() != eb.len() {
            return Err(PyValueError::new_err(format!(
                "a has {} embeddings, b has {}",
                ea.len(),
                eb.len()
            )));
        }
        let pairs: Vec<(&Embedding, &Embedding)> = ea.iter().zip(&eb).collect();
        let model = self.cnn()?;
        let poses = interruptible(py, |check| model.estimate_embedded(&pairs, check))?;
        let mut results: Vec<PyRelativePose> =
            poses.into_iter().map(|pose| PyRelativePose { inner: pose }).collect();
        if single && results.len() == 1 {
            let one = results.pop().ok_or_else(|| PyValueError::new_err("no embedding"))?;
            Ok(Py::new(py, one)?.into_any())
        } else {
            Ok(results.into_pyobject(py)?.into_any().unbind())
        }
    }

    fn __repr__(&self) -> String {
        let text = |v: Option<&String>| v.map_or_else(|| "None".to_owned(), |s| format!("'{s}'"));
        let info = self.inner.cnn_info();
        format!(
            "Estimator(method='{}', source={}, arch={})",
            self.inner.method().name(),
            text(info.map(|i| &i.source)),
            text(info.map(|i| &i.arch)),
        )
    }
}

/// Runs `f` with the GIL released, giving it a progress callback that stops the run on
/// Ctrl-C: the core reports progress after every encoder and head batch, and each report
/// takes the GIL for a moment to run Python's signal handlers. The `KeyboardInterrupt` is
/// raised as it came.
fn interruptible<T: Send, E: Into<relpose_core::Error> + Send>(
    py: Python<'_>,
    f: impl FnOnce(&(dyn Fn(Progress) -> ControlFlow<()> + Sync)) -> Result<T, E> + Send,
) -> PyResult<T> {
    let interrupt: Mutex<Option<PyErr>> = Mutex::new(None);
    let check = |_: Progress| -> ControlFlow<()> {
        Python::attach(|py| match py.check_signals() {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                *interrupt.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(e);
                ControlFlow::Break(())
            }
        })
    };
    let result = py.detach(|| f(&check));
    if let Some(e) = interrupt.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner) {
        return Err(e);
    }
    result.map_err(to_pyerr)
}

/// A pair-list progress callback for [`interruptible`]'s `check`: a break sets `cancel`.
fn cancel_on_break<'a>(
    check: &'a (dyn Fn(Progress) -> ControlFlow<()> + Sync),
    cancel: &'a Cancel,
) -> impl Fn(Progress) + Sync + 'a {
    move |p| {
        if check(p).is_break() {
            cancel.cancel();
        }
    }
}

/// The ONNX Runtime library of this interpreter's `onnxruntime` package, if installed (found
/// with `importlib.util.find_spec`, which does not import it).
pub(crate) fn this_pythons_onnxruntime(py: Python<'_>) -> Option<PathBuf> {
    let util = py.import("importlib.util").ok()?;
    let spec = util.call_method1("find_spec", ("onnxruntime",)).ok()?;
    if spec.is_none() {
        return None;
    }
    let origin: PathBuf = spec.getattr("origin").ok()?.extract().ok()?;
    let capi = origin.parent()?.join("capi");
    capi.is_dir().then_some(capi)
}

/// Adds this module's classes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Estimator>()?;
    m.add_class::<PyPoseEstimate>()?;
    Ok(())
}
