//! The model folder format (docs/FORMATS.md): `encoder.onnx` + `head.onnx`, with the model's
//! metadata in the encoder's `metadata_props`. Every `relpose.*` metadata key lives here, those
//! the core reads ([`KEY_FORMAT`], [`KEY_INPUT_SIZE`], ...) and those training writes for
//! people and for itself ([`KEY_CHANNELS`], [`KEY_TRAIN_CONFIG`], ...); so does the mapping
//! between the metadata and an [`InputPolicy`].

use std::collections::HashMap;
use std::path::Path;

use crate::camera::ImageSize;
use crate::preprocess::{
    IMAGENET_MEAN, IMAGENET_STD, InputPolicy, PreprocessError, ResizeKind, ResizeMode, invalid,
    join3,
};

use super::error::ModelError;

/// The model format version this crate reads (`relpose.format`).
pub const FORMAT_VERSION: &str = "1";
/// The encoder's file name in a model folder.
pub const ENCODER_FILE: &str = "encoder.onnx";
/// The head's file name in a model folder.
pub const HEAD_FILE: &str = "head.onnx";

/// Metadata key of the format version.
pub const KEY_FORMAT: &str = "relpose.format";
/// Metadata key of the architecture name.
pub const KEY_ARCH: &str = "relpose.arch";
/// Metadata key of the free-text description.
pub const KEY_DESCRIPTION: &str = "relpose.description";
/// Metadata key of the input size (`WxH` or `dynamic`).
pub const KEY_INPUT_SIZE: &str = "relpose.input_size";
/// Metadata key of the resize mode (`squash` or `shorter-crop`).
pub const KEY_RESIZE: &str = "relpose.resize";
/// The metadata keys of the input policy's shorter side, mean and standard deviation (defined
/// with [`InputPolicy`], whose checks name them).
pub use crate::preprocess::{KEY_MEAN, KEY_RESIZE_SHORTER, KEY_STD};
/// Metadata key of the branch's channel plan (informational; written by training).
pub const KEY_CHANNELS: &str = "relpose.channels";
/// Metadata key of the pose convention of `q`, `t` (informational; written by training).
pub const KEY_CONVENTION: &str = "relpose.convention";
/// Metadata key of the data the model was trained on (informational; written by training).
pub const KEY_TRAINING_DATA: &str = "relpose.training_data";
/// Metadata key of the relpose version that exported the model (informational).
pub const KEY_VERSION: &str = "relpose.version";
/// Metadata key of the training network's configuration, JSON (read by training).
pub const KEY_TRAIN_CONFIG: &str = "relpose.train_config";
/// Metadata key of the training options, JSON (read by training's evaluation).
pub const KEY_TRAIN_OPTIONS: &str = "relpose.train_options";
/// Metadata key of the mean translation direction of the training pairs (the image-blind
/// baseline's `t`, read by training's evaluation).
pub const KEY_TRAIN_MEAN_T: &str = "relpose.train_mean_t";

/// Every `relpose.*` key of docs/FORMATS.md, in the order of its table.
pub const ALL_KEYS: &[&str] = &[
    KEY_FORMAT,
    KEY_ARCH,
    KEY_INPUT_SIZE,
    KEY_RESIZE,
    KEY_RESIZE_SHORTER,
    KEY_MEAN,
    KEY_STD,
    KEY_CHANNELS,
    KEY_CONVENTION,
    KEY_TRAINING_DATA,
    KEY_DESCRIPTION,
    KEY_VERSION,
    KEY_TRAIN_CONFIG,
    KEY_TRAIN_OPTIONS,
    KEY_TRAIN_MEAN_T,
];

/// The default model's encoder, embedded in the binary.
pub(super) static DEFAULT_ENCODER: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default/encoder.onnx"));
/// The default model's head, embedded in the binary.
pub(super) static DEFAULT_HEAD: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default/head.onnx"));

/// What a model says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Where it was loaded from: the folder, or `embedded default`.
    pub source: String,
    /// `relpose.arch`.
    pub arch: String,
    /// `relpose.description`.
    pub description: String,
    /// The input policy from the metadata.
    pub policy: InputPolicy,
    /// All metadata entries of the encoder.
    pub metadata: HashMap<String, String>,
}

impl ModelInfo {
    /// The information in an encoder's metadata (read from `encoder`, named `source`): the
    /// format version must be [`FORMAT_VERSION`] and the input policy valid.
    pub fn from_metadata(
        source: String,
        metadata: HashMap<String, String>,
        encoder: &Path,
    ) -> Result<Self, ModelError> {
        match metadata.get(KEY_FORMAT).map(|s| s.trim()) {
            Some(FORMAT_VERSION) => {}
            other => {
                return Err(ModelError::FormatVersion {
                    path: encoder.to_path_buf(),
                    got: other.map(str::to_owned),
                });
            }
        }
        let policy = InputPolicy::from_metadata(&metadata)
            .map_err(|source| ModelError::Metadata { path: encoder.to_path_buf(), source })?;
        Ok(Self {
            source,
            arch: metadata.get(KEY_ARCH).cloned().unwrap_or_default(),
            description: metadata.get(KEY_DESCRIPTION).cloned().unwrap_or_default(),
            policy,
            metadata,
        })
    }
}

/// The bytes of a model folder's encoder and head, or why the folder is not one.
pub(super) fn read_folder(dir: &Path) -> Result<(Vec<u8>, Vec<u8>), ModelError> {
    if !dir.is_dir() {
        if dir.is_file() {
            return Err(ModelError::NotAFolder { path: dir.to_path_buf() });
        }
        return Err(ModelError::ModelNotFound { path: dir.to_path_buf() });
    }
    let read = |file: &'static str| {
        let path = dir.join(file);
        if !path.is_file() {
            return Err(ModelError::MissingFile { dir: dir.to_path_buf(), file });
        }
        std::fs::read(&path).map_err(|source| ModelError::Read { path, source })
    };
    Ok((read(ENCODER_FILE)?, read(HEAD_FILE)?))
}

impl InputPolicy {
    /// Parses the policy from a model's metadata (keys of docs/FORMATS.md). `relpose.mean` and
    /// `relpose.std` default to ImageNet's when absent; `relpose.input_size` and
    /// `relpose.resize` are required.
    pub fn from_metadata(metadata: &HashMap<String, String>) -> Result<Self, PreprocessError> {
        let get = |key: &'static str| metadata.get(key).map(|s| s.trim());
        let size_text =
            get(KEY_INPUT_SIZE).ok_or(PreprocessError::MissingKey { key: KEY_INPUT_SIZE })?;
        let size = match size_text {
            "dynamic" => None,
            text => Some(text.parse::<ImageSize>().map_err(|e| {
                invalid(KEY_INPUT_SIZE, text, &format!("{}; or `dynamic`", e.reason))
            })?),
        };
        let resize_text = get(KEY_RESIZE).ok_or(PreprocessError::MissingKey { key: KEY_RESIZE })?;
        let kind = resize_text
            .parse::<ResizeKind>()
            .map_err(|_| invalid(KEY_RESIZE, resize_text, "expected `squash` or `shorter-crop`"))?;
        let resize = match kind {
            ResizeKind::Squash => ResizeMode::Squash,
            ResizeKind::ShorterCrop => {
                let text = get(KEY_RESIZE_SHORTER)
                    .ok_or(PreprocessError::MissingKey { key: KEY_RESIZE_SHORTER })?;
                let shorter = text
                    .parse::<u32>()
                    .map_err(|e| invalid(KEY_RESIZE_SHORTER, text, &e.to_string()))?;
                ResizeMode::ShorterCrop { shorter }
            }
        };
        let mean = match get(KEY_MEAN) {
            Some(text) => parse3(KEY_MEAN, text)?,
            None => IMAGENET_MEAN,
        };
        let std = match get(KEY_STD) {
            Some(text) => parse3(KEY_STD, text)?,
            None => IMAGENET_STD,
        };
        let policy = Self { size, resize, mean, std };
        policy.validate()?;
        Ok(policy)
    }

    /// The metadata entries describing this policy, as written into `encoder.onnx`.
    pub fn to_metadata(&self) -> Vec<(String, String)> {
        let mut out = vec![
            (
                KEY_INPUT_SIZE.to_owned(),
                self.size.map_or_else(|| "dynamic".to_owned(), |s| s.to_string()),
            ),
            (KEY_RESIZE.to_owned(), self.resize.kind().name().to_owned()),
        ];
        if let ResizeMode::ShorterCrop { shorter } = self.resize {
            out.push((KEY_RESIZE_SHORTER.to_owned(), shorter.to_string()));
        }
        out.push((KEY_MEAN.to_owned(), join3(&self.mean)));
        out.push((KEY_STD.to_owned(), join3(&self.std)));
        out
    }
}

fn parse3(key: &'static str, text: &str) -> Result<[f32; 3], PreprocessError> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    if values.len() != 3 {
        return Err(invalid(
            key,
            text,
            &format!("expected 3 comma-separated numbers, got {}", values.len()),
        ));
    }
    let mut out = [0.0f32; 3];
    for (o, v) in out.iter_mut().zip(&values) {
        *o = v.parse::<f32>().map_err(|e| invalid(key, text, &format!("{v:?}: {e}")))?;
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn meta(pairs: &[(&str, &str)]) -> HashMap<String, String> {
        pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect()
    }

    #[test]
    fn metadata_round_trip() {
        for policy in [
            InputPolicy::squash(227, 113),
            InputPolicy::shorter_crop(224, 160, 256).with_normalisation([0.5; 3], [0.25, 0.5, 1.0]),
            InputPolicy { size: None, ..InputPolicy::default() },
        ] {
            let m: HashMap<String, String> = policy.to_metadata().into_iter().collect();
            assert_eq!(InputPolicy::from_metadata(&m).unwrap(), policy);
        }
        let m = meta(&[(KEY_INPUT_SIZE, "227x227"), (KEY_RESIZE, "squash")]);
        assert_eq!(InputPolicy::from_metadata(&m).unwrap(), InputPolicy::default());
    }

    #[test]
    fn metadata_errors_name_the_key() {
        let cases = [
            (meta(&[(KEY_RESIZE, "squash")]), KEY_INPUT_SIZE),
            (meta(&[(KEY_INPUT_SIZE, "227")]), KEY_INPUT_SIZE),
            (meta(&[(KEY_INPUT_SIZE, "0x5"), (KEY_RESIZE, "squash")]), KEY_INPUT_SIZE),
            (meta(&[(KEY_INPUT_SIZE, "227x227")]), KEY_RESIZE),
            (meta(&[(KEY_INPUT_SIZE, "227x227"), (KEY_RESIZE, "stretch")]), KEY_RESIZE),
            (
                meta(&[(KEY_INPUT_SIZE, "227x227"), (KEY_RESIZE, "shorter-crop")]),
                KEY_RESIZE_SHORTER,
            ),
            (
                meta(&[
                    (KEY_INPUT_SIZE, "227x227"),
                    (KEY_RESIZE, "shorter-crop"),
                    (KEY_RESIZE_SHORTER, "100"),
                ]),
                KEY_RESIZE_SHORTER,
            ),
            (
                meta(&[(KEY_INPUT_SIZE, "8x8"), (KEY_RESIZE, "squash"), (KEY_MEAN, "0.5,0.5")]),
                KEY_MEAN,
            ),
            (meta(&[(KEY_INPUT_SIZE, "8x8"), (KEY_RESIZE, "squash"), (KEY_STD, "1,0,1")]), KEY_STD),
        ];
        for (m, key) in cases {
            let err = InputPolicy::from_metadata(&m).unwrap_err();
            assert!(err.to_string().contains(key), "{err} should name {key}");
        }
    }
}
