//! Dataset readers. Each returns a [`Scene`]: images with calibrated cameras in the project
//! convention (world -> camera, OpenCV axes). Converters from other conventions live here
//! and nowhere else.
//!
//! The readers give cameras for the images as stored; [`orientation::upright`] moves the views
//! of images stored turned (EXIF orientation 3, 6, 8) into the upright frame relpose decodes
//! them in, and refuses mirrored ones. [`load`] applies it; a caller of one reader's own
//! `load`/`read` applies it too.

pub mod bundler;
pub mod colmap;
pub mod dtu;
pub mod middlebury;
pub mod mvsnet;
pub mod orientation;
pub mod strecha;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraError, ImageSize};
use crate::frustum::DepthRange;

/// Why a dataset could not be read. Every variant names the file (and line where there is one).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file's content is malformed.
    #[error("{}: {message}", located(path, *line))]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the problem is the file as a whole).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A camera in a file is invalid (singular projection, not a rotation, ...).
    #[error("{}: invalid camera: {source}", located(path, *line))]
    Camera {
        /// The file.
        path: PathBuf,
        /// 1-based line number where the camera starts.
        line: usize,
        /// Why.
        #[source]
        source: CameraError,
    },
    /// An image's size could not be read.
    #[error("cannot read the size of image {path}: {message}")]
    Image {
        /// The image.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A view's image is stored mirrored (EXIF orientation 2, 4, 5 or 7): no camera sees the
    /// upright image, so the view's ground truth cannot be put in the frame relpose decodes it
    /// in ([`orientation`]).
    #[error(
        "{}: its EXIF orientation {orientation} mirrors the image, and no camera pose gives a \
         mirror image: the dataset's camera cannot be turned into the upright frame relpose \
         decodes the image in (un-mirror the image and its camera, or leave the view out)",
        .path.display()
    )]
    Mirrored {
        /// The image.
        path: PathBuf,
        /// Its EXIF orientation value.
        orientation: u8,
    },
    /// A DTU scan's calibration folder does not exist (the caller may name another).
    #[error("no DTU calibration folder at {path}")]
    NoCalibration {
        /// The folder looked for.
        path: PathBuf,
    },
    /// Something a layout needs is not there.
    #[error("{message}")]
    Missing {
        /// What was looked for, and where.
        message: String,
    },
}

/// `path:line`, or the path alone for line 0 (the file as a whole, or a binary file).
fn located(path: &Path, line: usize) -> String {
    if line == 0 { path.display().to_string() } else { format!("{}:{line}", path.display()) }
}

impl DatasetError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io { path: path.to_path_buf(), source }
    }
    pub(crate) fn parse(path: &Path, line: usize, message: impl Into<String>) -> Self {
        Self::Parse { path: path.to_path_buf(), line, message: message.into() }
    }
    pub(crate) fn camera(path: &Path, line: usize, source: impl Into<CameraError>) -> Self {
        Self::Camera { path: path.to_path_buf(), line, source: source.into() }
    }
}

/// One calibrated view of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// Identifier from the dataset (file stem or position number).
    pub id: String,
    /// The image, if the dataset has one for this view.
    pub image: Option<PathBuf>,
    /// Camera for an image of `image_size`.
    pub camera: Camera,
    /// Size of the image the camera is calibrated for (the image's actual size where known).
    pub image_size: ImageSize,
    /// Depth range from the dataset, if it has one.
    pub depth_range: Option<DepthRange>,
    /// Lens distortion the dataset gives for this view, which relpose does not model (`camera`
    /// is then the pinhole part); `None` for an undistorted pinhole camera.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Distortion>,
}

/// A view's lens distortion as its dataset gives it (COLMAP: the camera model's parameters
/// after the focal lengths and principal point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    /// The camera model, e.g. `OPENCV` or `SIMPLE_RADIAL`.
    pub model: String,
    /// The coefficients' names, in the dataset's order (`k1`, `k2`, `p1`, ...).
    pub names: Vec<String>,
    /// The coefficients, in the same order.
    pub coefficients: Vec<f64>,
}

/// A set of calibrated views of one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Scene name (usually the folder name).
    pub name: String,
    /// The views, in dataset order.
    pub views: Vec<View>,
}

/// The size of an image file as stored, read from its header only: its EXIF orientation is
/// not applied, since readers compare it with the sizes their cameras (for the stored pixels)
/// are calibrated for; [`orientation::upright`] turns both afterwards.
/// [`crate::preprocess::read_header`] gives the upright size.
pub fn image_size_of(path: &Path) -> Result<ImageSize, DatasetError> {
    let (width, height) = image::image_dimensions(path)
        .map_err(|e| DatasetError::Image { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(ImageSize::new(width, height))
}

/// Reads a whole text file (at most [`crate::io::max_file_bytes`]).
pub(crate) fn read_text(path: &Path) -> Result<String, DatasetError> {
    crate::io::read_text_bounded(path).map_err(|e| DatasetError::io(path, e))
}

/// The largest camera file read (one camera: a few hundred bytes).
pub const MAX_CAMERA_FILE_BYTES: u64 = 1 << 20;

/// Reads a one-camera text file (at most [`MAX_CAMERA_FILE_BYTES`]).
pub(crate) fn read_camera_text(path: &Path) -> Result<String, DatasetError> {
    crate::io::read_text_limited(path, MAX_CAMERA_FILE_BYTES).map_err(|e| DatasetError::io(path, e))
}

/// Parses a count or index: a non-negative integer token (no sign, no fraction, no exponent).
pub(crate) fn parse_count(path: &Path, line_no: usize, tok: &str) -> Result<usize, DatasetError> {
    tok.parse::<usize>().map_err(|_| {
        DatasetError::parse(path, line_no, format!("'{tok}' is not a non-negative integer"))
    })
}

/// A count or index given as a number of a numeric row: must be a non-negative integer no
/// larger than `max` (so that no count read from a file sizes anything by itself).
pub(crate) fn as_count(
    path: &Path,
    line_no: usize,
    value: f64,
    max: usize,
    what: &str,
) -> Result<usize, DatasetError> {
    if !(value >= 0.0 && value.fract() == 0.0 && value <= max as f64) {
        return Err(DatasetError::parse(
            path,
            line_no,
            format!("{what} {value:?} is not an integer in 0..={max}"),
        ));
    }
    Ok(value as usize)
}

/// Parses whitespace-separated numbers of one line; errors name the token.
pub(crate) fn parse_numbers(
    path: &Path,
    line_no: usize,
    line: &str,
) -> Result<Vec<f64>, DatasetError> {
    line.split_whitespace()
        .map(|tok| {
            let v: f64 = tok.parse().map_err(|_| {
                DatasetError::parse(path, line_no, format!("'{tok}' is not a number"))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DatasetError::parse(path, line_no, format!("'{tok}' is not a finite number")))
            }
        })
        .collect()
}

/// Non-empty lines with their 1-based numbers.
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty())
}

/// Returns the camera rescaled to the actual image size when it differs from the
/// calibration size.
pub(crate) fn fit_to_image(camera: Camera, calibrated: ImageSize, actual: ImageSize) -> Camera {
    if calibrated == actual { camera } else { camera.resized(calibrated, actual) }
}

/// The dataset layouts [`load`] recognises.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// DTU native (`Rectified/scanN` with `Calibration/cal18`).
    Dtu,
    /// MVSNet (`cams/`, `images/`, `pair.txt`).
    MvsNet,
    /// Middlebury `*_par.txt`.
    Middlebury(PathBuf),
    /// Bundler v0.3 / 1DSfM (`list.txt` + `bundle.out`).
    Bundler,
    /// Strecha et al.'s benchmark (`images/`, `gt_dense_cameras/*.camera`).
    Strecha,
    /// A COLMAP sparse model (`cameras`, `images`, `points3D` as `.txt` or `.bin`): the model
    /// folder found in the path given.
    Colmap(PathBuf),
}

/// Detects the layout of a folder (or a Middlebury `*_par.txt` file).
pub fn detect(path: &Path) -> Result<Layout, DatasetError> {
    if path.is_file() {
        if path.to_string_lossy().ends_with("_par.txt") {
            return Ok(Layout::Middlebury(path.to_path_buf()));
        }
        return Err(DatasetError::Missing {
            message: format!("{} is a file but not a Middlebury *_par.txt", path.display()),
        });
    }
    if !path.is_dir() {
        return Err(DatasetError::Missing {
            message: format!("{} does not exist", path.display()),
        });
    }
    if let Some(model) = colmap::find_model(path) {
        return Ok(Layout::Colmap(model));
    }
    if path.join("cams").is_dir() {
        return Ok(Layout::MvsNet);
    }
    if path.join("list.txt").is_file() {
        return Ok(Layout::Bundler);
    }
    if strecha::looks_like_scene(path) {
        return Ok(Layout::Strecha);
    }
    if let Some(par) = middlebury::find_par_file(path) {
        return Ok(Layout::Middlebury(par));
    }
    if dtu::looks_like_scan(path) {
        return Ok(Layout::Dtu);
    }
    Err(DatasetError::Missing {
        message: format!(
            "{} holds no dataset: looked for cameras + images .bin/.txt (COLMAP, also in \
             sparse/0), cams/ (MVSNet), list.txt (Bundler/1DSfM), \
             gt_dense_cameras/ (Strecha), a *_par.txt (Middlebury) and rect_XXX_*.png images \
             (DTU)",
            path.display()
        ),
    })
}

/// Loads a scene with the detected layout and each reader's defaults, in the upright frame of
/// its images ([`orientation::upright`]).
pub fn load(path: &Path) -> Result<Scene, DatasetError> {
    orientation::upright(load_stored(path)?)
}

/// [`load`] without the orientation pass: cameras for the images as stored (for a caller that
/// applies [`orientation::upright`] itself, once, to whichever reader it ran).
pub fn load_stored(path: &Path) -> Result<Scene, DatasetError> {
    match detect(path)? {
        Layout::Dtu => dtu::load_scan(path, None, None),
        Layout::MvsNet => mvsnet::load(path),
        Layout::Middlebury(par) => middlebury::load(&par),
        Layout::Bundler => bundler::load(path),
        Layout::Strecha => strecha::load(path),
        Layout::Colmap(model) => colmap::load(&model),
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use std::path::PathBuf;

    /// The real data the tests run on: copies of the small real sets (DTU calibration, the
    /// dino sparse ring, DTU scan 24 at 384x384) in the repository's `tests/fixtures/data`.
    pub fn test_data() -> PathBuf {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/data");
        assert!(p.is_dir(), "the test fixtures are missing: expected {}", p.display());
        p
    }

    /// The larger real data beside the repository (`../shared/data`, or where
    /// `RELPOSE_SHARED_DATA` says), if `sub` exists there; tests skip without it.
    pub fn shared_data(sub: &str) -> Option<PathBuf> {
        let root = std::env::var_os("RELPOSE_SHARED_DATA").map_or_else(
            || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
            PathBuf::from,
        );
        let p = root.join(sub);
        if p.exists() {
            Some(p)
        } else {
            eprintln!("skipped: {} is absent (set RELPOSE_SHARED_DATA)", p.display());
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_files_are_read_bounded_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("pos_001.txt");
        std::fs::write(&good, "1 0 0 0\n").unwrap();
        assert_eq!(read_camera_text(&good).unwrap(), "1 0 0 0\n");
        let big = dir.path().join("big.txt");
        std::fs::File::create(&big).unwrap().set_len(MAX_CAMERA_FILE_BYTES + 1).unwrap();
        let msg = read_camera_text(&big).unwrap_err().to_string();
        assert!(
            msg.contains("big.txt") && msg.contains(&MAX_CAMERA_FILE_BYTES.to_string()),
            "{msg}"
        );
        let nul = dir.path().join("nul.txt");
        std::fs::write(&nul, b"1 2\0 3").unwrap();
        let msg = read_text(&nul).unwrap_err().to_string();
        assert!(msg.contains("nul.txt") && msg.contains("NUL"), "{msg}");
        assert!(matches!(read_text(dir.path()), Err(DatasetError::Io { .. })));
        let missing = read_text(&dir.path().join("missing.txt")).unwrap_err();
        assert!(
            matches!(&missing, DatasetError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
        );
    }
}
