//! The CNN's encoder batch size: its bounds and the one check of every front end.

use super::error::ModelError;

/// The most images one encoder run may take: 1,024 images of 227x227 are 633 MB of input.
pub const MAX_BATCH_SIZE: usize = 1024;

/// `batch` as an encoder batch size for [`crate::onnx::ModelOptions::with_batch_size`], if it
/// is one from 1 to [`MAX_BATCH_SIZE`]: the one check of the CLI's `--batch` and the binding's
/// `batch_size=`.
pub fn check_batch_size(batch: i128) -> Result<usize, ModelError> {
    usize::try_from(batch)
        .ok()
        .filter(|b| (1..=MAX_BATCH_SIZE).contains(b))
        .ok_or_else(|| ModelError::BatchSize { batch: batch.to_string() })
}
