//! The DTU Robot Image (MVS) dataset in its native layout.
//!
//! `Calibration/cal18/pos_XXX.txt` holds one 3x4 projection matrix per robot position (world
//! -> pixel, millimetres, for 1600x1200 images); images are
//! `Rectified/scanN/rect_XXX_{light}_r5000.png` (light 0-6) or `rect_XXX_max.png`.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3x4;

use super::{
    DatasetError, Scene, View, fit_to_image, image_size_of, numbered_lines, parse_numbers,
    read_text,
};
use crate::camera::{Camera, ImageSize};
use crate::frustum::DepthRange;

/// The image size the DTU calibration is made for.
pub const CALIBRATION_SIZE: ImageSize = ImageSize::new(1600, 1200);

/// A file of a calibration folder naming the image size its projection matrices are for
/// (`W H` on its first line that is not a `#` comment); without it, [`CALIBRATION_SIZE`].
/// Real DTU has none; `relpose synth` writes one, as its matrices are for the images it
/// writes, so that other tools can use them with those images as they are.
pub const IMAGE_SIZE_FILE: &str = "image_size.txt";

/// The image size a calibration folder's matrices are for: [`IMAGE_SIZE_FILE`] when present,
/// else [`CALIBRATION_SIZE`].
pub fn calibration_size(calibration_dir: &Path) -> Result<ImageSize, DatasetError> {
    let path = calibration_dir.join(IMAGE_SIZE_FILE);
    if !path.is_file() {
        return Ok(CALIBRATION_SIZE);
    }
    let text = read_text(&path)?;
    let (line_no, line) = numbered_lines(&text)
        .find(|(_, l)| !l.starts_with('#'))
        .ok_or_else(|| DatasetError::parse(&path, 1, "has no `WIDTH HEIGHT` line".to_string()))?;
    match parse_numbers(&path, line_no, line)?.as_slice() {
        &[w, h]
            if w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0 && w.max(h) < 1e6 =>
        {
            Ok(ImageSize::new(w as u32, h as u32))
        }
        _ => Err(DatasetError::parse(
            &path,
            line_no,
            "expected two positive integers `WIDTH HEIGHT`".to_string(),
        )),
    }
}

/// The depth range of the DTU rig in millimetres: the object lies about 425-935 mm in front
/// of every camera (the range MVSNet's DTU cameras use).
pub const DEPTH_RANGE: DepthRange = DepthRange { near: 425.0, far: 935.0 };

/// Which lighting of a DTU scan to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Light {
    /// One of the seven light positions, 0-6 (`rect_XXX_{i}_r5000.png`).
    Index(u8),
    /// The all-lights-on image (`rect_XXX_max.png`), the default.
    #[default]
    Max,
}

impl std::str::FromStr for Light {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "max" => Ok(Light::Max),
            _ => match s.parse::<u8>() {
                Ok(i) if i <= 6 => Ok(Light::Index(i)),
                _ => Err(format!("light must be 0-6 or 'max', got '{s}'")),
            },
        }
    }
}

impl Light {
    /// The image file name for a 1-based position.
    pub fn file_name(self, position: usize) -> String {
        match self {
            Light::Index(i) => format!("rect_{position:03}_{i}_r5000.png"),
            Light::Max => format!("rect_{position:03}_max.png"),
        }
    }
}

/// Reads one `pos_XXX.txt` projection matrix (12 numbers in 3 rows).
pub fn read_projection(path: &Path) -> Result<Matrix3x4<f64>, DatasetError> {
    parse_projection(path, &super::read_camera_text(path)?)
}

/// Parses the text of a `pos_XXX.txt` file; `path` names it in errors.
pub fn parse_projection(path: &Path, text: &str) -> Result<Matrix3x4<f64>, DatasetError> {
    let mut values = Vec::with_capacity(12);
    let mut last_line = 0;
    for (line_no, line) in numbered_lines(text) {
        let numbers = parse_numbers(path, line_no, line)?;
        if numbers.len() != 4 {
            return Err(DatasetError::parse(
                path,
                line_no,
                format!("has {} numbers, expected 4", numbers.len()),
            ));
        }
        values.extend(numbers);
        last_line = line_no;
    }
    if values.len() != 12 {
        return Err(DatasetError::parse(
            path,
            last_line,
            format!("has {} numbers in all, expected 12 (a 3x4 projection matrix)", values.len()),
        ));
    }
    Ok(Matrix3x4::from_row_slice(&values))
}

/// The camera of one position file, for [`CALIBRATION_SIZE`] images.
pub fn read_camera(path: &Path) -> Result<Camera, DatasetError> {
    let p = read_projection(path)?;
    Camera::from_projection(&p).map_err(|e| DatasetError::camera(path, 1, e))
}

macro_rules! bundled {
    ($($n:literal),*) => { [$(include_str!(concat!("../../assets/dtu_cal18/pos_", $n, ".txt"))),*] };
}

/// The DTU robot's 64 calibration files (`cal18`), shipped with relpose.
const BUNDLED: [&str; 64] = bundled!(
    "001", "002", "003", "004", "005", "006", "007", "008", "009", "010", "011", "012", "013",
    "014", "015", "016", "017", "018", "019", "020", "021", "022", "023", "024", "025", "026",
    "027", "028", "029", "030", "031", "032", "033", "034", "035", "036", "037", "038", "039",
    "040", "041", "042", "043", "044", "045", "046", "047", "048", "049", "050", "051", "052",
    "053", "054", "055", "056", "057", "058", "059", "060", "061", "062", "063", "064"
);

/// The real DTU rig (positions `1..=positions`, at most 64) from the calibration shipped
/// with relpose, for 1600x1200 images.
pub fn bundled_rig(positions: usize) -> Result<Scene, DatasetError> {
    if positions == 0 || positions > BUNDLED.len() {
        return Err(DatasetError::Missing {
            message: format!("the DTU rig has 1 to 64 positions, not {positions}"),
        });
    }
    let views = BUNDLED[..positions]
        .iter()
        .enumerate()
        .map(|(i, text)| {
            let label = PathBuf::from(format!("<bundled>/cal18/pos_{:03}.txt", i + 1));
            let p = parse_projection(&label, text)?;
            Ok(View {
                id: format!("{:03}", i + 1),
                image: None,
                camera: Camera::from_projection(&p)
                    .map_err(|e| DatasetError::camera(&label, 1, e))?,
                image_size: CALIBRATION_SIZE,
                depth_range: Some(DEPTH_RANGE),
                distortion: None,
            })
        })
        .collect::<Result<Vec<_>, DatasetError>>()?;
    Ok(Scene { name: format!("dtu-rig-{positions}"), views })
}

/// Path of a position file.
pub fn position_file(calibration_dir: &Path, position: usize) -> PathBuf {
    calibration_dir.join(format!("pos_{position:03}.txt"))
}

/// Loads the rig alone (no images): positions `1..=positions` from a `cal18` folder.
pub fn load_rig(calibration_dir: &Path, positions: usize) -> Result<Scene, DatasetError> {
    if positions == 0 {
        return Err(DatasetError::Missing {
            message: "the rig needs at least one position".into(),
        });
    }
    let size = calibration_size(calibration_dir)?;
    let views = (1..=positions)
        .map(|pos| {
            Ok(View {
                id: format!("{pos:03}"),
                image: None,
                camera: read_camera(&position_file(calibration_dir, pos))?,
                image_size: size,
                depth_range: Some(DEPTH_RANGE),
                distortion: None,
            })
        })
        .collect::<Result<Vec<_>, DatasetError>>()?;
    Ok(Scene { name: format!("dtu-rig-{positions}"), views })
}

/// The lights tried, in order, when none is given: all lights on, then light 3 (the one
/// most DTU-based work uses), then the others.
const LIGHT_PREFERENCE: [Light; 8] = [
    Light::Max,
    Light::Index(3),
    Light::Index(0),
    Light::Index(1),
    Light::Index(2),
    Light::Index(4),
    Light::Index(5),
    Light::Index(6),
];

/// The first lighting (in [`LIGHT_PREFERENCE`] order) that a scan folder has images for.
pub fn detect_light(dir: &Path) -> Option<Light> {
    LIGHT_PREFERENCE.into_iter().find(|l| (1..=64).any(|pos| dir.join(l.file_name(pos)).is_file()))
}

/// Whether a folder looks like a DTU `Rectified/scanN` folder.
pub fn looks_like_scan(dir: &Path) -> bool {
    detect_light(dir).is_some()
}

/// The default calibration folder of a scan: `scan/../../Calibration/cal18`.
pub fn default_calibration_dir(scan_dir: &Path) -> PathBuf {
    scan_dir.join("..").join("..").join("Calibration").join("cal18")
}

/// Loads a scan: every position whose image exists for `light` (49 or 64 of them); with no
/// light given, the first one the folder has images for (max, then 3, then the others).
///
/// The calibration is `calibration_dir` or, by default, two levels up. Cameras are rescaled
/// when an image is not of the calibration's size ([`calibration_size`]: 1600x1200 for DTU).
pub fn load_scan(
    scan_dir: &Path,
    calibration_dir: Option<&Path>,
    light: Option<Light>,
) -> Result<Scene, DatasetError> {
    let light = light.or_else(|| detect_light(scan_dir)).unwrap_or_default();
    let calib =
        calibration_dir.map_or_else(|| default_calibration_dir(scan_dir), Path::to_path_buf);
    if !calib.is_dir() {
        return Err(DatasetError::NoCalibration { path: calib });
    }
    let calibrated = calibration_size(&calib)?;
    let mut views = Vec::new();
    for pos in 1..=64 {
        let image = scan_dir.join(light.file_name(pos));
        if !image.is_file() {
            continue;
        }
        let size = image_size_of(&image)?;
        let camera = fit_to_image(read_camera(&position_file(&calib, pos))?, calibrated, size);
        views.push(View {
            id: format!("{pos:03}"),
            image: Some(image),
            camera,
            image_size: size,
            depth_range: Some(DEPTH_RANGE),
            distortion: None,
        });
    }
    if views.is_empty() {
        return Err(DatasetError::Missing {
            message: format!(
                "{} has no DTU images named like {}",
                scan_dir.display(),
                light.file_name(1)
            ),
        });
    }
    let name = scan_dir
        .file_name()
        .map_or_else(|| "dtu".to_string(), |n| n.to_string_lossy().into_owned());
    Ok(Scene { name, views })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::test_util::test_data;
    use approx::assert_relative_eq;

    #[test]
    fn pos_001_decomposes_to_known_intrinsics() {
        let cam = read_camera(&test_data().join("dtu_calibration/cal18/pos_001.txt")).unwrap();
        assert_relative_eq!(cam.k[(0, 0)], 2892.33, epsilon = 0.01);
        assert_relative_eq!(cam.k[(1, 1)], 2883.18, epsilon = 0.01);
        assert_relative_eq!(cam.k[(0, 2)], 823.205, epsilon = 0.001);
        assert_relative_eq!(cam.k[(1, 2)], 619.071, epsilon = 0.001);
        let c = cam.center();
        assert!((c - nalgebra::Vector3::new(190.8, -1.2, 24.3)).norm() < 0.5, "centre {c}");
        assert_relative_eq!(cam.pose.rotation_matrix().determinant(), 1.0, epsilon = 1e-9);
    }

    #[test]
    fn rig_has_64_positions_about_120_mm_apart() {
        let rig = load_rig(&test_data().join("dtu_calibration/cal18"), 64).unwrap();
        assert_eq!(rig.views.len(), 64);
        let d = (rig.views[0].camera.center() - rig.views[1].camera.center()).norm();
        assert!((80.0..160.0).contains(&d), "neighbour distance {d}");
        assert!(load_rig(&test_data().join("dtu_calibration/cal18"), 65).is_err());
    }

    #[test]
    fn bad_position_files_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pos_001.txt");
        std::fs::write(&p, "1 2 3 4\n5 6 7 8\n9 10 11\n").unwrap();
        let msg = read_camera(&p).unwrap_err().to_string();
        assert!(msg.contains("pos_001.txt:3") && msg.contains("3 numbers, expected 4"), "{msg}");
        std::fs::write(&p, "1 2 3 4\n5 six 7 8\n9 10 11 12\n").unwrap();
        let msg = read_camera(&p).unwrap_err().to_string();
        assert!(msg.contains(":2") && msg.contains("'six'"), "{msg}");
        std::fs::write(&p, "1 2 3 4\n5 nan 7 8\n9 10 11 12\n").unwrap();
        assert!(read_camera(&p).unwrap_err().to_string().contains("not a finite number"));
        std::fs::write(&p, "1 2 3 4\n2 4 6 8\n9 10 11 12\n").unwrap();
        let msg = read_camera(&p).unwrap_err().to_string();
        assert!(msg.contains("rank-deficient"), "{msg}");
        let missing = read_camera(&dir.path().join("pos_002.txt")).unwrap_err().to_string();
        assert!(missing.contains("pos_002.txt"), "{missing}");
    }

    #[test]
    fn empty_scan_folder_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let msg = load_scan(dir.path(), Some(&test_data().join("dtu_calibration/cal18")), None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("no DTU images"), "{msg}");
        // The core says what is missing; the CLI and the binding say how to give it.
        let err = load_scan(dir.path(), None, Some(Light::Max)).unwrap_err();
        assert!(matches!(err, DatasetError::NoCalibration { .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("no DTU calibration folder at") && !msg.contains("--"), "{msg}");
    }

    #[test]
    fn bundled_rig_equals_the_shared_calibration() {
        let shipped = bundled_rig(64).unwrap();
        let read = load_rig(&test_data().join("dtu_calibration/cal18"), 64).unwrap();
        assert_eq!(shipped.views, read.views);
        assert!(bundled_rig(65).is_err() && bundled_rig(0).is_err());
    }

    #[test]
    fn light_parses() {
        assert_eq!("max".parse::<Light>(), Ok(Light::Max));
        assert_eq!("3".parse::<Light>(), Ok(Light::Index(3)));
        assert!("7".parse::<Light>().is_err());
        assert_eq!(Light::Index(3).file_name(7), "rect_007_3_r5000.png");
    }
}
