//! COLMAP sparse models: `cameras`, `images` and `points3D`, as text (`.txt`) or binary
//! (`.bin`, read when `cameras.bin` is there, as COLMAP itself does).
//!
//! COLMAP's `images` hold `QW QX QY QZ TX TY TZ`: the world-to-camera rotation as a Hamilton
//! quaternion and the translation, `x_cam = R x_world + t`, with OpenCV axes: the project's
//! convention already. Pixel coordinates differ by half a pixel: COLMAP puts the centre of the
//! first pixel at (0.5, 0.5), relpose at (0, 0), so `cx = cx_colmap - 0.5` (and `cy`).
//!
//! Every camera model of COLMAP is read (the table [`MODELS`]); K is its pinhole part (`f` or
//! `fx fy`, `cx cy`). The rest (radial, tangential, fisheye, ... coefficients) is not modelled by
//! relpose and not dropped either: a view whose camera projects otherwise than its pinhole part
//! (a nonzero coefficient, or a fisheye model) carries it in [`View::distortion`], and
//! [`Reconstruction::distortion_note`] says which views have it.
//!
//! Images are looked for at `images/NAME` in the model folder and up to two folders above (so
//! `project/sparse/0` finds `project/images`); a view whose image is not found keeps its camera
//! without an image ([`Reconstruction::missing_images`] counts them). Each camera's depth range
//! comes from the 3D points it sees, as for Bundler. When `points3D` is present, its tracks give
//! the co-visibility of every two views ([`Covisibility`]), an overlap measure that needs no
//! depth range: shared points over the smaller of the two views' point counts.
//!
//! Counts read from a file size nothing by themselves: binary counts are checked against the
//! bytes left before any loop, files are read with the bounded readers of [`crate::io`].
//!
//! The files: this one holds the types and the entry points ([`read`], [`load`], [`find_model`]);
//! `text` and `binary` read the two forms of the model files, `build` makes the scene of what
//! they read, `covisibility` the overlap of the tracks. Writing relative poses for COLMAP is
//! [`crate::export::colmap`]'s, not a reader's.

mod binary;
mod build;
mod covisibility;
mod text;

pub use covisibility::Covisibility;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::{DatasetError, Scene, View, parse_count, read_text};
use crate::camera::ImageSize;

/// One of COLMAP's camera models: its id (binary files), name (text files), parameter names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraModel {
    /// The model's id in `cameras.bin`.
    pub id: i32,
    /// The model's name in `cameras.txt`.
    pub name: &'static str,
    /// The parameters, in COLMAP's order: `f cx cy ...` or `fx fy cx cy ...`.
    pub params: &'static [&'static str],
    /// Whether the model projects otherwise than a pinhole even with every coefficient zero.
    pub fisheye: bool,
}

const fn model(
    id: i32,
    name: &'static str,
    params: &'static [&'static str],
    fisheye: bool,
) -> CameraModel {
    CameraModel { id, name, params, fisheye }
}

/// COLMAP's camera models (`colmap/sensor/models.h`, COLMAP 3.x and 4.x).
pub const MODELS: &[CameraModel] = &[
    model(0, "SIMPLE_PINHOLE", &["f", "cx", "cy"], false),
    model(1, "PINHOLE", &["fx", "fy", "cx", "cy"], false),
    model(2, "SIMPLE_RADIAL", &["f", "cx", "cy", "k"], false),
    model(3, "RADIAL", &["f", "cx", "cy", "k1", "k2"], false),
    model(4, "OPENCV", &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"], false),
    model(5, "OPENCV_FISHEYE", &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"], true),
    model(
        6,
        "FULL_OPENCV",
        &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
        false,
    ),
    model(7, "FOV", &["fx", "fy", "cx", "cy", "omega"], false),
    model(8, "SIMPLE_RADIAL_FISHEYE", &["f", "cx", "cy", "k"], true),
    model(9, "RADIAL_FISHEYE", &["f", "cx", "cy", "k1", "k2"], true),
    model(
        10,
        "THIN_PRISM_FISHEYE",
        &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "sx1", "sy1"],
        true,
    ),
    model(
        11,
        "RAD_TAN_THIN_PRISM_FISHEYE",
        &[
            "fx", "fy", "cx", "cy", "k0", "k1", "k2", "k3", "k4", "k5", "p0", "p1", "s0", "s1",
            "s2", "s3",
        ],
        true,
    ),
    model(12, "SIMPLE_DIVISION", &["f", "cx", "cy", "k"], false),
    model(13, "DIVISION", &["fx", "fy", "cx", "cy", "k"], false),
    model(14, "SIMPLE_FISHEYE", &["f", "cx", "cy"], true),
    model(15, "FISHEYE", &["fx", "fy", "cx", "cy"], true),
    model(16, "EUCM", &["fx", "fy", "cx", "cy", "alpha", "beta"], false),
];

impl CameraModel {
    /// The model with this id.
    pub fn from_id(id: i32) -> Option<Self> {
        MODELS.iter().copied().find(|m| m.id == id)
    }

    /// The model with this name.
    pub fn from_name(name: &str) -> Option<Self> {
        MODELS.iter().copied().find(|m| m.name == name)
    }

    /// How many parameters of the model are the pinhole part (3 for `f cx cy`, 4 for
    /// `fx fy cx cy`).
    pub fn pinhole_params(&self) -> usize {
        if self.params[0] == "f" { 3 } else { 4 }
    }

    fn names() -> String {
        MODELS.iter().map(|m| m.name).collect::<Vec<_>>().join(", ")
    }
}

/// The names of the files of a model in one form.
struct Files {
    cameras: PathBuf,
    images: PathBuf,
    points: PathBuf,
    binary: bool,
}

impl Files {
    fn of(dir: &Path) -> Option<Self> {
        for (ext, binary) in [("bin", true), ("txt", false)] {
            let cameras = dir.join(format!("cameras.{ext}"));
            let images = dir.join(format!("images.{ext}"));
            if cameras.is_file() && images.is_file() {
                let points = dir.join(format!("points3D.{ext}"));
                return Some(Self { cameras, images, points, binary });
            }
        }
        None
    }
}

/// The model folder of `path`: `path` itself when it holds `cameras` and `images` files, else
/// `path/sparse/0` or `path/sparse` (a COLMAP project folder).
pub fn find_model(path: &Path) -> Option<PathBuf> {
    [path.to_path_buf(), path.join("sparse/0"), path.join("sparse")]
        .into_iter()
        .find(|d| Files::of(d).is_some())
}

/// A camera of `cameras.txt`/`.bin`.
#[derive(Debug, Clone, PartialEq)]
struct ColmapCamera {
    model: CameraModel,
    size: ImageSize,
    params: Vec<f64>,
    /// Where it was read: (file, line or 0).
    at: (PathBuf, usize),
}

/// An image of `images.txt`/`.bin`.
#[derive(Debug, Clone)]
struct ColmapImage {
    id: u32,
    name: String,
    camera_id: u32,
    q: [f64; 4],
    t: [f64; 3],
    at: (PathBuf, usize),
}

/// A COLMAP model read as a [`Scene`], with what the scene alone does not say.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    /// The registered images as views, in image-id order.
    pub scene: Scene,
    /// The model folder.
    pub model_dir: PathBuf,
    /// Whether the binary form was read.
    pub binary: bool,
    /// The COLMAP image id of each view.
    pub image_ids: Vec<u32>,
    /// Names (as in the model) of the images that were not found; their views have no image.
    pub missing_images: Vec<String>,
    /// Names and errors of the images that were found but could not be read (only with
    /// [`read_with`]'s `keep_going`); their views have no image.
    pub unreadable_images: Vec<(String, String)>,
    /// The co-visibility of the views, when the model has a `points3D` file.
    pub covisibility: Option<Covisibility>,
}

impl Reconstruction {
    /// One sentence on the views whose cameras have lens distortion (naming the first few and
    /// their models), or `None` when every camera is a plain pinhole.
    pub fn distortion_note(&self) -> Option<String> {
        distortion_note(&self.scene)
    }

    /// One sentence on the images that were found but could not be read, or `None`.
    pub fn unreadable_images_note(&self) -> Option<String> {
        let (name, error) = self.unreadable_images.first()?;
        Some(format!(
            "{}: {} of {} images could not be read and were left out (first: {name}: {error})",
            self.scene.name,
            self.unreadable_images.len(),
            self.scene.views.len()
        ))
    }

    /// One sentence on the images that were not found, or `None`.
    pub fn missing_images_note(&self) -> Option<String> {
        if self.missing_images.is_empty() {
            return None;
        }
        Some(format!(
            "{}: {} of {} images were not found under images/ in or above {} (first: {}); \
             their views have cameras but no image",
            self.scene.name,
            self.missing_images.len(),
            self.scene.views.len(),
            self.model_dir.display(),
            self.missing_images[0]
        ))
    }
}

/// One sentence on the views of `scene` with lens distortion, or `None`.
pub fn distortion_note(scene: &Scene) -> Option<String> {
    const SHOWN: usize = 5;
    let distorted: Vec<&View> = scene.views.iter().filter(|v| v.distortion.is_some()).collect();
    if distorted.is_empty() {
        return None;
    }
    let names: Vec<String> = distorted
        .iter()
        .take(SHOWN)
        .filter_map(|v| v.distortion.as_ref().map(|d| format!("{} ({})", v.id, d.model)))
        .collect();
    let more = distorted.len().saturating_sub(SHOWN);
    Some(format!(
        "{}: {} of {} views have lens distortion, which relpose does not model (their K is the \
         pinhole part; undistort the images, e.g. with colmap image_undistorter, for exact \
         geometry): {}{}",
        scene.name,
        distorted.len(),
        scene.views.len(),
        names.join(", "),
        if more > 0 { format!(" and {more} more") } else { String::new() }
    ))
}

/// Reads `path` as a COLMAP model when [`super::detect`] finds one there (`None` for any other
/// layout, or no dataset: the caller then uses [`super::load`]).
pub fn read_if_model(path: &Path) -> Result<Option<Reconstruction>, DatasetError> {
    read_if_model_with(path, false)
}

/// [`read_if_model`] with [`read_with`]'s `keep_going`.
pub fn read_if_model_with(
    path: &Path,
    keep_going: bool,
) -> Result<Option<Reconstruction>, DatasetError> {
    match super::detect(path) {
        Ok(super::Layout::Colmap(model)) => read_with(&model, keep_going).map(Some),
        _ => Ok(None),
    }
}

/// Loads a COLMAP model folder (or a project folder with `sparse/0`) as a scene.
pub fn load(path: &Path) -> Result<Scene, DatasetError> {
    read(path).map(|r| r.scene)
}

/// Reads a COLMAP model folder (or a project folder with `sparse/0` or `sparse`); an image that
/// is found but cannot be read is an error (see [`read_with`]).
pub fn read(path: &Path) -> Result<Reconstruction, DatasetError> {
    read_with(path, false)
}

/// [`read`], where `keep_going` makes an image that is found but cannot be read (its size
/// unreadable) a view without an image, listed in [`Reconstruction::unreadable_images`],
/// instead of an error.
pub fn read_with(path: &Path, keep_going: bool) -> Result<Reconstruction, DatasetError> {
    let model_dir = find_model(path).ok_or_else(|| DatasetError::Missing {
        message: format!(
            "{} holds no COLMAP model: looked for cameras.bin + images.bin or cameras.txt + \
             images.txt in it, in sparse/0 and in sparse",
            path.display()
        ),
    })?;
    let files = Files::of(&model_dir).ok_or_else(|| DatasetError::Missing {
        message: format!("{} holds no COLMAP model", model_dir.display()),
    })?;
    let (cameras, images, tracks) = if files.binary {
        let cameras = binary::cameras(&files.cameras)?;
        let images = binary::images(&files.images)?;
        let tracks = if files.points.is_file() {
            Some(binary::points(&files.points, &images)?)
        } else {
            None
        };
        (cameras, images, tracks)
    } else {
        let cameras = text::cameras(&files.cameras)?;
        let images = text::images(&files.images)?;
        let tracks =
            if files.points.is_file() { Some(text::points(&files.points, &images)?) } else { None };
        (cameras, images, tracks)
    };
    build::build(&model_dir, files.binary, &cameras, images, tracks, keep_going)
}

/// The 3D points: positions and the image ids of their tracks (each id once).
type Tracks = Vec<(Vector3<f64>, Vec<u32>)>;

/// Checks a camera's size and parameters (count, finite values).
fn camera(
    path: &Path,
    line: usize,
    model: CameraModel,
    width: u64,
    height: u64,
    params: Vec<f64>,
) -> Result<ColmapCamera, DatasetError> {
    let side = |v: u64, what: &str| -> Result<u32, DatasetError> {
        u32::try_from(v).ok().filter(|v| *v > 0).ok_or_else(|| {
            DatasetError::parse(path, line, format!("{what} {v} is not in 1..={}", u32::MAX))
        })
    };
    let size = ImageSize::new(side(width, "width")?, side(height, "height")?);
    if params.len() != model.params.len() {
        return Err(DatasetError::parse(
            path,
            line,
            format!(
                "camera model {} has {} parameters ({}), got {}",
                model.name,
                model.params.len(),
                model.params.join(" "),
                params.len()
            ),
        ));
    }
    if let Some(v) = params.iter().find(|v| !v.is_finite()) {
        return Err(DatasetError::parse(path, line, format!("parameter {v} is not finite")));
    }
    Ok(ColmapCamera { model, size, params, at: (path.to_path_buf(), line) })
}

fn duplicate(path: &Path, line: usize, what: &str, id: u32) -> DatasetError {
    DatasetError::parse(path, line, format!("{what} id {id} appears twice"))
}

fn unknown_image(path: &Path, line: usize, id: u32) -> DatasetError {
    DatasetError::parse(
        path,
        line,
        format!("a track names image {id}, which the model does not have"),
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::datasets::test_util::test_data;
    use crate::metrics::rotation_error_deg;

    /// The COLMAP model of the fixtures: `0` in text form, `1` in binary form.
    pub(crate) fn fixture(form: &str) -> PathBuf {
        test_data().join("colmap_strecha/sparse").join(form)
    }

    /// The 3D points of the text fixture, as the reader reads them.
    pub(crate) fn fixture_tracks() -> Vec<(Vector3<f64>, Vec<u32>)> {
        text::points(
            &fixture("0").join("points3D.txt"),
            &text::images(&fixture("0").join("images.txt")).unwrap(),
        )
        .unwrap()
    }

    /// A one-camera, two-image text model with `camera` as the cameras.txt line.
    pub(crate) fn write_model(dir: &Path, camera_line: &str) {
        std::fs::write(dir.join("cameras.txt"), format!("# c\n{camera_line}\n")).unwrap();
        std::fs::write(
            dir.join("images.txt"),
            "# i\n1 1 0 0 0 0 0 0 1 a.png\n10 20 -1\n2 0.9950042 0 0.0998334 0 -1 0 0 1 b.png\n\n",
        )
        .unwrap();
    }

    #[test]
    fn text_and_binary_forms_read_the_same_model() {
        let text = read(&fixture("0")).unwrap();
        let bin = read(&fixture("1")).unwrap();
        assert!(!text.binary && bin.binary);
        assert_eq!(text.scene, bin.scene);
        assert_eq!(text.covisibility, bin.covisibility);
        assert_eq!(text.scene.name, "colmap_strecha");
        let ids: Vec<&str> = text.scene.views.iter().map(|v| v.id.as_str()).collect();
        assert_eq!(ids, ["0000", "0001", "0002"]);
        assert!(text.missing_images.is_empty());
        // SIMPLE_RADIAL with k != 0: reported, with its coefficient.
        let d = text.scene.views[0].distortion.as_ref().unwrap();
        assert_eq!(
            (d.model.as_str(), d.names.as_slice()),
            ("SIMPLE_RADIAL", &["k".to_string()][..])
        );
        assert!(d.coefficients[0] != 0.0);
        let note = text.distortion_note().unwrap();
        assert!(note.contains("3 of 3 views") && note.contains("0000 (SIMPLE_RADIAL)"), "{note}");
        // COLMAP's principal point (192, 128) of a 384x256 image is relpose's (191.5, 127.5).
        let k = text.scene.views[0].camera.k;
        assert_eq!((k[(0, 2)], k[(1, 2)]), (191.5, 127.5));
        assert!(text.scene.views.iter().all(|v| v.depth_range.is_some()));
    }

    #[test]
    fn relative_poses_agree_with_the_strecha_ground_truth() {
        // COLMAP reconstructed the three fountain-P11 views from SIFT matches alone; its relative
        // poses must match the benchmark's cameras (measured: ROE at most 1.5 deg, for 0-2, RTE at
        // most 3.6 deg, for 1-2; a wrong convention or a transposed rotation is tens of degrees off).
        let colmap = load(&fixture("0")).unwrap();
        let gt = crate::datasets::strecha::load(&test_data().join("strecha_mini")).unwrap();
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            let rel = |s: &Scene| {
                crate::pose::RelativePose::between(&s.views[a].camera.pose, &s.views[b].camera.pose)
                    .unwrap()
            };
            let (c, g) = (rel(&colmap), rel(&gt));
            let roe = rotation_error_deg(c.q_wxyz(), g.q_wxyz()).unwrap();
            let rte = crate::metrics::translation_angle_error_deg(c.t(), g.t()).unwrap();
            assert!(roe < 2.0 && rte < 5.0, "{a}-{b}: ROE {roe} RTE {rte}");
        }
    }

    #[test]
    fn every_camera_model_is_read_with_its_distortion() {
        let d = tempfile::tempdir().unwrap();
        for m in MODELS {
            let n = m.params.len();
            let pinhole = m.pinhole_params();
            let mut params: Vec<String> = vec!["100".into(); n];
            params[pinhole - 2] = "50".into();
            params[pinhole - 1] = "40".into();
            write_model(d.path(), &format!("1 {} 100 80 {}", m.name, params.join(" ")));
            let rec = read(d.path()).unwrap();
            let v = &rec.scene.views[0];
            assert_eq!(v.camera.k[(0, 0)], 100.0, "{}", m.name);
            assert_eq!((v.camera.k[(0, 2)], v.camera.k[(1, 2)]), (49.5, 39.5), "{}", m.name);
            assert_eq!(v.image_size, ImageSize::new(100, 80));
            assert!(v.image.is_none() && rec.missing_images.len() == 2);
            assert!(rec.covisibility.is_none() && v.depth_range.is_none());
            match &v.distortion {
                Some(dist) => {
                    assert_eq!(dist.model, m.name);
                    assert_eq!(dist.coefficients.len(), n - pinhole);
                }
                None => assert!(n == pinhole && !m.fisheye, "{}", m.name),
            }
            // The same with zero coefficients: only fisheye models report a distortion.
            let mut zeros = params.clone();
            for z in &mut zeros[pinhole..] {
                *z = "0".into();
            }
            write_model(d.path(), &format!("1 {} 100 80 {}", m.name, zeros.join(" ")));
            let v = read(d.path()).unwrap().scene.views.remove(0);
            assert_eq!(v.distortion.is_some(), m.fisheye, "{}", m.name);
        }
    }

    #[test]
    fn detected_from_the_project_folder() {
        let root = test_data().join("colmap_strecha");
        assert_eq!(find_model(&root), Some(root.join("sparse/0")));
        assert!(matches!(
            crate::datasets::detect(&root).unwrap(),
            crate::datasets::Layout::Colmap(_)
        ));
        assert_eq!(crate::datasets::load(&root).unwrap(), load(&fixture("0")).unwrap());
    }
}
