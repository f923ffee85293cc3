//! Building ONNX Runtime sessions ([`ModelOptions`], [`session`]), reading their metadata and
//! outputs, and checking a model's inputs and outputs against docs/FORMATS.md
//! ([`check_signatures`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::ValueType;

use crate::preprocess::InputPolicy;

use super::error::ModelError;

/// The most ONNX Runtime threads a model may be given (`--threads`, `Estimator(threads=)`).
pub const MAX_THREADS: usize = 256;

/// `threads` as a thread count for [`ModelOptions::with_threads`], if it is one from 1 to
/// [`MAX_THREADS`]: the one check of the CLI's `--threads` and the binding's `threads=`.
pub fn check_threads(threads: i64) -> Result<usize, ModelError> {
    usize::try_from(threads)
        .ok()
        .filter(|t| (1..=MAX_THREADS).contains(t))
        .ok_or(ModelError::Threads { threads })
}

/// The most images one encoder run may take: 1,024 images of 227x227 are 633 MB of input.
pub const MAX_BATCH_SIZE: usize = 1024;

/// `batch` as an encoder batch size for [`ModelOptions::with_batch_size`], if it is one from 1
/// to [`MAX_BATCH_SIZE`]: the one check of the CLI's `--batch` and the binding's `batch_size=`.
pub fn check_batch_size(batch: i128) -> Result<usize, ModelError> {
    usize::try_from(batch)
        .ok()
        .filter(|b| (1..=MAX_BATCH_SIZE).contains(b))
        .ok_or_else(|| ModelError::BatchSize { batch: batch.to_string() })
}

/// How a model is loaded and run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelOptions {
    /// The ONNX Runtime library (file or folder); `None` searches (see [`crate::model`]).
    /// It must exist, and must be the library already loaded if one is.
    pub runtime_library: Option<PathBuf>,
    /// The host's runtime (file or folder): the Python binding passes the `onnxruntime`
    /// package of the running interpreter. Tried after `ORT_DYLIB_PATH`, before the search;
    /// unlike `runtime_library` it gives way to a library already loaded.
    pub host_runtime_library: Option<PathBuf>,
    /// Threads ONNX Runtime uses inside each run; `None` uses all cores.
    pub threads: Option<usize>,
    /// Images per encoder run (and pairs per head run is [`super::HEAD_BATCH_FACTOR`] times
    /// that).
    pub batch_size: usize,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self { runtime_library: None, host_runtime_library: None, threads: None, batch_size: 16 }
    }
}

impl ModelOptions {
    /// These options with `threads` runtime threads.
    pub fn with_threads(self, threads: usize) -> Self {
        Self { threads: Some(threads), ..self }
    }

    /// These options with another encoder batch size (at least 1).
    pub fn with_batch_size(self, batch_size: usize) -> Self {
        Self { batch_size, ..self }
    }

    /// These options with an explicit runtime library.
    pub fn with_runtime_library(self, path: impl Into<PathBuf>) -> Self {
        Self { runtime_library: Some(path.into()), ..self }
    }

    /// These options with the host's runtime library (see [`ModelOptions::host_runtime_library`]).
    pub fn with_host_runtime_library(self, path: impl Into<PathBuf>) -> Self {
        Self { host_runtime_library: Some(path.into()), ..self }
    }
}

/// Where nothing can exist: external data of a model given as bytes resolves under it.
#[cfg(unix)]
const NO_FOLDER: &str = "/dev/null";
#[cfg(not(unix))]
const NO_FOLDER: &str = "NUL";

/// A session from the bytes of an ONNX file. Tensors stored outside the file ("external
/// data") are read only from `data_dir` (the model folder; ONNX Runtime refuses absolute
/// locations and ones that leave it): without this, a model given as bytes would read them
/// from the working directory. Without a folder, no external data can be read.
pub(crate) fn session(
    env: &ort::environment::Environment,
    bytes: &[u8],
    path: &Path,
    data_dir: Option<&Path>,
    options: &ModelOptions,
) -> Result<Session, ModelError> {
    let threads = options
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    let ctx = |what: &str| format!("configuring the session for {} ({what})", path.display());
    let builder = Session::builder(env)
        .map_err(|source| ModelError::Runtime { context: ctx("builder"), source })?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(|e| ModelError::Runtime { context: ctx("optimisation level"), source: e.into() })?
        .with_intra_threads(threads.max(1))
        .map_err(|e| ModelError::Runtime { context: ctx("threads"), source: e.into() })?
        .with_inter_threads(1)
        .map_err(|e| ModelError::Runtime { context: ctx("threads"), source: e.into() })?;
    let data_dir = data_dir
        .and_then(|d| std::path::absolute(d).ok())
        .and_then(|d| d.to_str().map(str::to_owned))
        .unwrap_or_else(|| NO_FOLDER.to_owned());
    let builder = builder
        .with_config_entry("session.model_external_initializers_file_folder_path", &data_dir)
        .map_err(|e| ModelError::Runtime {
            context: ctx("external data folder"),
            source: e.into(),
        })?;
    let mut builder = builder;
    builder
        .commit_from_memory(bytes)
        .map_err(|source| ModelError::InvalidOnnx { path: path.to_path_buf(), source })
}

/// The `f32` output `name` of one run of `file` (`encoder`, `head`, `xfeat`), refused with
/// [`ModelError::OutputShape`] unless `shape_ok(dims, len)` holds (`expected` says what
/// would have).
pub(crate) fn output_f32<'o>(
    outputs: &'o ort::session::SessionOutputs<'_>,
    file: &'static str,
    name: &'static str,
    shape_ok: impl FnOnce(&[i64], usize) -> bool,
    expected: impl FnOnce() -> String,
) -> Result<&'o [f32], ModelError> {
    let missing =
        || ModelError::OutputShape { file, name, got: vec![], expected: "an output".into() };
    let (shape, data) =
        outputs.get(name).ok_or_else(missing)?.try_extract_tensor::<f32>().map_err(|source| {
            ModelError::Runtime { context: format!("reading the {file} output {name}"), source }
        })?;
    let dims: Vec<i64> = shape.iter().copied().collect();
    if !shape_ok(&dims, data.len()) {
        return Err(ModelError::OutputShape { file, name, got: dims, expected: expected() });
    }
    Ok(data)
}

pub(super) fn read_metadata(
    session: &Session,
    path: &Path,
) -> Result<HashMap<String, String>, ModelError> {
    let ctx = || format!("reading the metadata of {}", path.display());
    let meta =
        session.metadata().map_err(|source| ModelError::Runtime { context: ctx(), source })?;
    let keys =
        meta.custom_keys().map_err(|source| ModelError::Runtime { context: ctx(), source })?;
    Ok(keys.into_iter().filter_map(|k| meta.custom(&k).map(|v| (k, v))).collect())
}

fn describe(t: &ValueType) -> String {
    match t {
        ValueType::Tensor { ty, shape, .. } => {
            format!("{} [{}]", format!("{ty:?}").to_lowercase(), dims_text(shape))
        }
        other => format!("{other:?}"),
    }
}

/// Dimensions as `3, ?, ?` (`?` where dynamic, i.e. negative).
pub(super) fn dims_text(dims: &[i64]) -> String {
    dims.iter()
        .map(|&d| if d < 0 { "?".to_owned() } else { d.to_string() })
        .collect::<Vec<_>>()
        .join(", ")
}

fn tensor_f32_dims(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => {
            Some(shape.iter().copied().collect())
        }
        _ => None,
    }
}

/// Checks names, types and shapes against docs/FORMATS.md; returns the embedding shape
/// without the batch dimension.
pub(super) fn check_signatures(
    encoder: &Session,
    head: &Session,
    policy: &InputPolicy,
    enc_path: &Path,
    head_path: &Path,
) -> Result<Vec<i64>, ModelError> {
    let sig = |path: &Path, what: String, expected: String, got: String| ModelError::Signature {
        path: path.to_path_buf(),
        what,
        expected,
        got,
    };
    let names = |outlets: &[ort::value::Outlet]| -> String {
        let n: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
        format!("[{}]", n.join(", "))
    };
    // Encoder: one input `image` float32 [N, 3, H, W].
    let inputs = encoder.inputs();
    if inputs.len() != 1 || inputs[0].name() != "image" {
        return Err(sig(
            enc_path,
            "the inputs".into(),
            "one input named `image`".into(),
            names(inputs),
        ));
    }
    let image = &inputs[0];
    let expected_image = match policy.size {
        Some(s) => format!("float32 [N, 3, {}, {}] (relpose.input_size is {s})", s.height, s.width),
        None => "float32 [N, 3, H, W]".to_owned(),
    };
    let dims = tensor_f32_dims(image.dtype()).ok_or_else(|| {
        sig(enc_path, "input `image`".into(), expected_image.clone(), describe(image.dtype()))
    })?;
    let size_ok = match policy.size {
        Some(s) => {
            dims.len() == 4
                && dims[1] == 3
                && (dims[2] == i64::from(s.height) || dims[2] < 0)
                && (dims[3] == i64::from(s.width) || dims[3] < 0)
        }
        None => dims.len() == 4 && dims[1] == 3,
    };
    if !size_ok {
        return Err(sig(enc_path, "input `image`".into(), expected_image, describe(image.dtype())));
    }
    let outputs = encoder.outputs();
    let Some(embedding) = outputs.iter().find(|o| o.name() == "embedding") else {
        return Err(sig(
            enc_path,
            "the outputs".into(),
            "an output named `embedding`".into(),
            names(outputs),
        ));
    };
    let emb_dims =
        tensor_f32_dims(embedding.dtype()).filter(|d| d.len() >= 2).ok_or_else(|| {
            sig(
                enc_path,
                "output `embedding`".into(),
                "float32 [N, ...]".into(),
                describe(embedding.dtype()),
            )
        })?;
    let emb_rest: Vec<i64> = emb_dims[1..].to_vec();

    // Head: inputs `embedding_a`, `embedding_b` shaped as the embedding; outputs q [N, 4], t [N, 3].
    let hin = head.inputs();
    let mut head_names: Vec<&str> = hin.iter().map(|o| o.name()).collect();
    head_names.sort_unstable();
    if head_names != ["embedding_a", "embedding_b"] {
        return Err(sig(
            head_path,
            "the inputs".into(),
            "`embedding_a` and `embedding_b`".into(),
            names(hin),
        ));
    }
    let mut known_rest = emb_rest.clone();
    for input in hin {
        let d = tensor_f32_dims(input.dtype()).filter(|d| d.len() == emb_dims.len()).ok_or_else(
            || {
                sig(
                    head_path,
                    format!("input `{}`", input.name()),
                    format!(
                        "float32 shaped as the encoder's embedding {}",
                        describe(embedding.dtype())
                    ),
                    describe(input.dtype()),
                )
            },
        )?;
        for (k, (&h, e)) in d[1..].iter().zip(known_rest.iter_mut()).enumerate() {
            if h >= 0 && *e >= 0 && h != *e {
                return Err(sig(
                    head_path,
                    format!("input `{}` dimension {}", input.name(), k + 1),
                    format!("{} (the encoder's embedding {})", e, describe(embedding.dtype())),
                    describe(input.dtype()),
                ));
            }
            if *e < 0 {
                *e = h;
            }
        }
    }
    let hout = head.outputs();
    for (name, width) in [("q", 4), ("t", 3)] {
        let Some(o) = hout.iter().find(|o| o.name() == name) else {
            return Err(sig(
                head_path,
                "the outputs".into(),
                "outputs named `q` and `t`".into(),
                names(hout),
            ));
        };
        let ok =
            tensor_f32_dims(o.dtype()).is_some_and(|d| d.len() == 2 && (d[1] == width || d[1] < 0));
        if !ok {
            return Err(sig(
                head_path,
                format!("output `{name}`"),
                format!("float32 [N, {width}]"),
                describe(o.dtype()),
            ));
        }
    }
    Ok(known_rest)
}
