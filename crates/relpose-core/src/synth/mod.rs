//! Synthetic multi-view scenes with exact ground truth.
//!
//! A [`SceneSampler`] turns `(seed, index)` into a [`PairSample`]: two rendered images of one
//! random scene, both cameras (intrinsics for the output image size, world-to-camera
//! poses), their relative pose in the project convention and a [`SampleTag`] for stratified
//! evaluation. Everything is deterministic in the seed and the index, and batches render in
//! parallel (rayon).
//!
//! Two families of scene: object-centric (an object group on a table in front of walls,
//! seen by the real DTU rig, a Middlebury-like ring or a random sphere cap) and free motion
//! (a room or a street, cameras moving and turning freely). Surfaces are textured
//! (procedural patterns or photographs) or, for a configurable share of scenes, textureless
//! (one albedo each, shading only).
//!
//! Cameras are made for their own original image size (1600x1200 for DTU, 640x480 for the
//! ring, a random common size otherwise) and squashed per axis to the output size with
//! [`Camera::resized`], exactly as resizing a rendered original image would do; the images
//! are rendered directly through the squashed camera with `supersample x supersample` rays
//! per pixel (box filter).
//!
//! [`Camera::resized`]: crate::camera::Camera::resized

mod config;
pub mod photo;
pub mod render;
pub mod rig;
mod sampler;
pub mod shape;
pub mod sheet;
pub mod texture;
pub mod world;

use std::path::{Path, PathBuf};

use image::RgbImage;

pub use config::{Family, RigChoice, RigKind, SynthConfig};
pub use render::{RenderOptions, render, render_depth};
pub use rig::Shot;
pub use sampler::{MAX_BATCH_BYTES, PairSample, SampleTag, SceneSampler, SynthScene};
pub use sheet::contact_sheet;
pub use texture::TextureBank;
pub use world::World;

use crate::camera::ImageSize;
use crate::pose::GeometryError;
// What tests.rs (`use super::*`) takes from here besides the items above.
#[cfg(test)]
use crate::{camera::Camera, pose::RelativePose};

/// Why synthetic data could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// A texture image could not be read.
    #[error("texture {path}: {message}")]
    Texture {
        /// The image.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The texture folder could not be used.
    #[error("texture folder {path}: {message}")]
    TextureDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A configuration value is out of range.
    #[error("invalid synth setting {name} = {value}: {reason}")]
    Config {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
    /// A name (family, rig) is not known.
    #[error("unknown {what} '{name}' (expected one of {expected})")]
    UnknownName {
        /// What was being parsed.
        what: &'static str,
        /// The name given.
        name: String,
        /// The accepted names.
        expected: &'static str,
    },
    /// A camera rig could not be built.
    #[error("camera rig: {message}")]
    Rig {
        /// Why.
        message: String,
    },
    /// A pose was degenerate.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The output images are beyond the image size limits (`preprocess`, "Limits").
    #[error("{0}")]
    Size(#[source] crate::preprocess::PreprocessError),
    /// A batch would hold more image bytes than [`MAX_BATCH_BYTES`].
    #[error(
        "a batch of {count} pairs at {size} holds {bytes} bytes of images, more than the limit \
         of {max} bytes (4 GiB) for one call: ask for fewer pairs per call",
        max = MAX_BATCH_BYTES
    )]
    BatchTooLarge {
        /// Pairs asked for.
        count: usize,
        /// Image size.
        size: ImageSize,
        /// Bytes the two images of every pair would take.
        bytes: u64,
    },
    /// An image could not be written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Writes an RGB image as PNG with the strongest compression (for files that ship in the
/// repository).
pub fn write_png(image: &RgbImage, path: &Path) -> Result<(), SynthError> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let err = |message: String| SynthError::Write { path: path.to_path_buf(), message };
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let encoder = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Best,
        FilterType::Adaptive,
    );
    encoder
        .write_image(image.as_raw(), image.width(), image.height(), image::ExtendedColorType::Rgb8)
        .map_err(|e| err(e.to_string()))
}

/// Where skimage-style folders of photographs are looked for is up to the caller; this
/// checks that a folder exists and holds at least one usable image file.
pub fn check_textures_dir(dir: &Path) -> Result<usize, SynthError> {
    let files = texture::image_files(dir)?;
    if files.is_empty() {
        return Err(SynthError::TextureDir {
            path: dir.to_path_buf(),
            message: "holds no .png/.jpg image".into(),
        });
    }
    Ok(files.len())
}

#[cfg(test)]
mod tests;
