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

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{
    DatasetError, Distortion, Scene, View, bundler::depth_range_of, fit_to_image, image_size_of,
    parse_count, read_text, strecha::check_aspect,
};
use crate::camera::{Camera, ImageSize};
use crate::pairs::{PairSet, PairsError, pair_record};
use crate::pose::{Pose, RelativePose, unit_quaternion_from_wxyz};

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

/// Which views see points in common, from the tracks of `points3D`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Covisibility {
    /// The number of 3D points each view (by index in the scene) sees.
    pub points_seen: Vec<usize>,
    /// `(a, b) -> n`, `a < b`: the number of 3D points views a and b both see (pairs that see
    /// none are absent).
    pub shared: BTreeMap<(usize, usize), usize>,
}

impl Covisibility {
    /// The co-visibility overlap of views a and b: shared points over the smaller of their point
    /// counts, in [0, 1].
    pub fn overlap(&self, a: usize, b: usize) -> f64 {
        let key = if a < b { (a, b) } else { (b, a) };
        let shared = self.shared.get(&key).copied().unwrap_or(0);
        let fewer = self.points_seen[a].min(self.points_seen[b]);
        if fewer == 0 { 0.0 } else { shared as f64 / fewer as f64 }
    }

    /// The pairs of `scene` (the scene these counts are for) whose co-visibility overlap is at
    /// least `min_overlap` (and above 0), in index order, with the overlap in the record's
    /// `overlap` field. As [`crate::pairs::generate`], pairs of views that share a camera centre
    /// are left out and listed in [`PairSet::no_baseline`].
    pub fn pairs(&self, scene: &Scene, min_overlap: f64) -> Result<PairSet, PairsError> {
        if !(0.0..=1.0).contains(&min_overlap) {
            return Err(PairsError::InvalidMinOverlap(min_overlap));
        }
        if scene.views.len() < 2 {
            return Err(PairsError::TooFewViews(scene.name.clone()));
        }
        let mut set = PairSet { pairs: Vec::new(), no_baseline: Vec::new() };
        for &(a, b) in self.shared.keys() {
            let overlap = self.overlap(a, b);
            if overlap <= 0.0 || overlap < min_overlap {
                continue;
            }
            match pair_record(scene, a, b, overlap) {
                Ok(p) => set.pairs.push(p),
                Err(PairsError::Degenerate { .. }) => set.no_baseline.push((a, b)),
                Err(e) => return Err(e),
            }
        }
        Ok(set)
    }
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
    build(&model_dir, files.binary, &cameras, images, tracks, keep_going)
}

/// The 3D points: positions and the image ids of their tracks (each id once).
type Tracks = Vec<(Vector3<f64>, Vec<u32>)>;

fn build(
    model_dir: &Path,
    binary: bool,
    cameras: &HashMap<u32, ColmapCamera>,
    images: BTreeMap<u32, ColmapImage>,
    tracks: Option<Tracks>,
    keep_going: bool,
) -> Result<Reconstruction, DatasetError> {
    if images.is_empty() {
        return Err(DatasetError::Missing {
            message: format!("the COLMAP model {} has no registered image", model_dir.display()),
        });
    }
    let index: HashMap<u32, usize> = images.keys().enumerate().map(|(i, id)| (*id, i)).collect();
    let mut views = Vec::with_capacity(images.len());
    let mut missing_images = Vec::new();
    let mut unreadable_images = Vec::new();
    let mut names: HashMap<&str, u32> = HashMap::with_capacity(images.len());
    for image in images.values() {
        let (file, line) = (&image.at.0, image.at.1);
        let cam = cameras.get(&image.camera_id).ok_or_else(|| {
            DatasetError::parse(
                file,
                line,
                format!(
                    "image {} ({}) names camera {}, which the cameras file does not have",
                    image.id, image.name, image.camera_id
                ),
            )
        })?;
        check_name(file, line, image)?;
        if let Some(first) = names.insert(&image.name, image.id) {
            return Err(DatasetError::parse(
                file,
                line,
                format!(
                    "images {first} and {} have the same name {} (one file cannot be two views)",
                    image.id, image.name
                ),
            ));
        }
        let rotation = unit_quaternion_from_wxyz(image.q).map_err(|e| {
            if line == 0 {
                DatasetError::parse(file, 0, format!("image {} ({}): {e}", image.id, image.name))
            } else {
                DatasetError::camera(file, line, e)
            }
        })?;
        let pose = Pose::new(rotation, Vector3::from(image.t));
        let (k, distortion) = intrinsics(cam)?;
        let camera = Camera::new(k, pose).map_err(|e| {
            if cam.at.1 == 0 {
                DatasetError::parse(
                    &cam.at.0,
                    0,
                    format!("camera {} (of image {}): {e}", image.camera_id, image.id),
                )
            } else {
                DatasetError::camera(&cam.at.0, cam.at.1, e)
            }
        })?;
        let found = image_for(model_dir, &image.name);
        let mut actual = None;
        if let Some(p) = &found {
            match image_size_of(p) {
                Ok(size) => actual = Some(size),
                Err(e) if keep_going => unreadable_images.push((image.name.clone(), e.to_string())),
                Err(e) => return Err(e),
            }
        }
        let (camera, image_size, found) = match (found, actual) {
            (Some(p), Some(actual)) => {
                check_aspect(&cam.at.0, cam.size, actual, &p)?;
                (fit_to_image(camera, cam.size, actual), actual, Some(p))
            }
            (None, _) => {
                missing_images.push(image.name.clone());
                (camera, cam.size, None)
            }
            // Unreadable, listed above.
            (Some(_), None) => (camera, cam.size, None),
        };
        views.push(View {
            id: String::new(),
            image: found,
            camera,
            image_size,
            depth_range: None,
            distortion,
        });
    }
    for (view, id) in views.iter_mut().zip(view_ids(images.values().map(|i| i.name.as_str()))) {
        view.id = id;
    }
    let covisibility = tracks.map(|tracks| {
        let mut depths: Vec<Vec<f64>> = vec![Vec::new(); views.len()];
        let mut cov = Covisibility { points_seen: vec![0; views.len()], ..Default::default() };
        for (x, ids) in &tracks {
            let seen: Vec<usize> = ids.iter().filter_map(|id| index.get(id).copied()).collect();
            for (j, &a) in seen.iter().enumerate() {
                cov.points_seen[a] += 1;
                let z = views[a].camera.pose.apply(x).z;
                if z > 0.0 {
                    depths[a].push(z);
                }
                for &b in &seen[j + 1..] {
                    *cov.shared.entry((a.min(b), a.max(b))).or_insert(0) += 1;
                }
            }
        }
        for (v, d) in views.iter_mut().zip(depths.iter_mut()) {
            v.depth_range = depth_range_of(d);
        }
        cov
    });
    Ok(Reconstruction {
        scene: Scene { name: scene_name(model_dir), views },
        model_dir: model_dir.to_path_buf(),
        binary,
        image_ids: images.keys().copied().collect(),
        missing_images,
        unreadable_images,
        covisibility,
    })
}

/// The view id of each image name: the name without its extension, or the whole name where
/// two names share a stem (`a.png` and `a.jpg`), so that ids are unique as the names are.
fn view_ids<'a>(names: impl Iterator<Item = &'a str> + Clone) -> Vec<String> {
    let stem = |name: &'a str| match name.rfind('.') {
        Some(dot) if dot > 0 && !name[dot..].contains('/') => &name[..dot],
        _ => name,
    };
    let mut count: HashMap<&str, usize> = HashMap::new();
    for name in names.clone() {
        *count.entry(stem(name)).or_insert(0) += 1;
    }
    names.map(|name| if count[stem(name)] > 1 { name } else { stem(name) }.to_string()).collect()
}

/// An image name must be a relative path that stays inside the image folder: no root, no
/// drive, no `..` (COLMAP writes names relative to its image path).
fn check_name(file: &Path, line: usize, image: &ColmapImage) -> Result<(), DatasetError> {
    use std::path::Component;
    let inside = Path::new(&image.name).components().all(|c| matches!(c, Component::Normal(_)))
        && !image.name.contains('\\');
    if inside {
        Ok(())
    } else {
        Err(DatasetError::parse(
            file,
            line,
            format!(
                "image {}'s name {:?} is not a relative path inside the image folder (no leading \
                 /, no .., no backslash)",
                image.id, image.name
            ),
        ))
    }
}

/// K (the pinhole part, in relpose's pixel convention) and the distortion of a camera.
fn intrinsics(cam: &ColmapCamera) -> Result<(Matrix3<f64>, Option<Distortion>), DatasetError> {
    let p = &cam.params;
    let n = cam.model.pinhole_params();
    let (fx, fy, cx, cy) = if n == 3 { (p[0], p[0], p[1], p[2]) } else { (p[0], p[1], p[2], p[3]) };
    let k = Matrix3::new(fx, 0.0, cx - 0.5, 0.0, fy, cy - 0.5, 0.0, 0.0, 1.0);
    let coefficients = p[n..].to_vec();
    let distortion =
        (cam.model.fisheye || coefficients.iter().any(|c| *c != 0.0)).then(|| Distortion {
            model: cam.model.name.to_string(),
            names: cam.model.params[n..].iter().map(|s| (*s).to_string()).collect(),
            coefficients,
        });
    Ok((k, distortion))
}

/// The image `name` of a model in `dir`: `images/NAME` in it or up to two folders above.
fn image_for(dir: &Path, name: &str) -> Option<PathBuf> {
    dir.ancestors().take(3).map(|d| d.join("images").join(name)).find(|p| p.is_file())
}

/// The scene's name: the model folder's, or the project's for `project/sparse[/N]`.
fn scene_name(dir: &Path) -> String {
    let generic =
        |s: &str| s == "sparse" || (!s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()));
    let names: Vec<String> = dir
        .ancestors()
        .filter_map(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    names
        .iter()
        .find(|n| !generic(n))
        .or(names.first())
        .cloned()
        .unwrap_or_else(|| "colmap".to_string())
}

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

mod text {
    use super::*;
    use crate::datasets::parse_numbers;

    /// Non-comment lines with their 1-based numbers (empty lines kept: an image's point line
    /// may be empty).
    fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
        text.lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.starts_with('#'))
    }

    fn id(path: &Path, line: usize, tok: &str, what: &str) -> Result<u32, DatasetError> {
        let v = parse_count(path, line, tok)?;
        u32::try_from(v).map_err(|_| {
            DatasetError::parse(path, line, format!("{what} id {v} is larger than {}", u32::MAX))
        })
    }

    pub(super) fn cameras(path: &Path) -> Result<HashMap<u32, ColmapCamera>, DatasetError> {
        let text = read_text(path)?;
        let mut out = HashMap::new();
        for (no, line) in lines(&text).filter(|(_, l)| !l.is_empty()) {
            let toks: Vec<&str> = line.split_whitespace().collect();
            if toks.len() < 4 {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!(
                        "has {} fields, expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]",
                        toks.len()
                    ),
                ));
            }
            let cam_id = id(path, no, toks[0], "camera")?;
            let model = CameraModel::from_name(toks[1]).ok_or_else(|| {
                DatasetError::parse(
                    path,
                    no,
                    format!("unknown camera model '{}' (known: {})", toks[1], CameraModel::names()),
                )
            })?;
            let w = parse_count(path, no, toks[2])? as u64;
            let h = parse_count(path, no, toks[3])? as u64;
            let params = parse_numbers(path, no, &toks[4..].join(" "))?;
            if out.insert(cam_id, camera(path, no, model, w, h, params)?).is_some() {
                return Err(duplicate(path, no, "camera", cam_id));
            }
        }
        Ok(out)
    }

    pub(super) fn images(path: &Path) -> Result<BTreeMap<u32, ColmapImage>, DatasetError> {
        let text = read_text(path)?;
        let mut out = BTreeMap::new();
        let mut rows = lines(&text);
        while let Some((no, line)) = rows.next() {
            if line.is_empty() {
                continue;
            }
            let toks: Vec<&str> = line.split_whitespace().collect();
            if toks.len() != 10 {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!(
                        "has {} fields, expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME \
                         (a name without spaces)",
                        toks.len()
                    ),
                ));
            }
            let image_id = id(path, no, toks[0], "image")?;
            let v = parse_numbers(path, no, &toks[1..8].join(" "))?;
            let camera_id = id(path, no, toks[8], "camera")?;
            // The points line follows, possibly empty: X Y POINT3D_ID triples.
            if let Some((pno, points)) = rows.next() {
                let n = points.split_whitespace().count();
                if !n.is_multiple_of(3) {
                    return Err(DatasetError::parse(
                        path,
                        pno,
                        format!(
                            "image {image_id}'s point line has {n} fields, not X Y POINT3D_ID \
                             triples"
                        ),
                    ));
                }
            }
            let image = ColmapImage {
                id: image_id,
                name: toks[9].to_string(),
                camera_id,
                q: [v[0], v[1], v[2], v[3]],
                t: [v[4], v[5], v[6]],
                at: (path.to_path_buf(), no),
            };
            if out.insert(image_id, image).is_some() {
                return Err(duplicate(path, no, "image", image_id));
            }
        }
        Ok(out)
    }

    pub(super) fn points(
        path: &Path,
        images: &BTreeMap<u32, ColmapImage>,
    ) -> Result<Tracks, DatasetError> {
        let text = read_text(path)?;
        let mut out = Vec::new();
        let mut point_ids = std::collections::HashSet::new();
        for (no, line) in lines(&text).filter(|(_, l)| !l.is_empty()) {
            let toks: Vec<&str> = line.split_whitespace().collect();
            if toks.len() < 8 || !(toks.len() - 8).is_multiple_of(2) {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!(
                        "has {} fields, expected POINT3D_ID X Y Z R G B ERROR and (IMAGE_ID \
                         POINT2D_IDX) pairs",
                        toks.len()
                    ),
                ));
            }
            let point_id = parse_count(path, no, toks[0])?;
            if !point_ids.insert(point_id) {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!("point3D id {point_id} appears twice"),
                ));
            }
            let v = parse_numbers(path, no, &toks[1..8].join(" "))?;
            let mut ids = Vec::with_capacity((toks.len() - 8) / 2);
            for pair in toks[8..].chunks(2) {
                let image = id(path, no, pair[0], "image")?;
                parse_count(path, no, pair[1])?;
                if !images.contains_key(&image) {
                    return Err(unknown_image(path, no, image));
                }
                if !ids.contains(&image) {
                    ids.push(image);
                }
            }
            out.push((Vector3::new(v[0], v[1], v[2]), ids));
        }
        Ok(out)
    }
}

mod binary {
    use super::*;

    /// A little-endian reader over a whole file; errors name the byte offset.
    struct Reader<'a> {
        path: &'a Path,
        bytes: Vec<u8>,
        pos: usize,
    }

    impl<'a> Reader<'a> {
        fn open(path: &'a Path) -> Result<Self, DatasetError> {
            let bytes = crate::io::read_bounded(path).map_err(|e| DatasetError::io(path, e))?;
            Ok(Self { path, bytes, pos: 0 })
        }

        fn error(&self, message: String) -> DatasetError {
            DatasetError::parse(self.path, 0, format!("at byte {}: {message}", self.pos))
        }

        fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], DatasetError> {
            let end = self.pos.checked_add(N).filter(|e| *e <= self.bytes.len());
            let Some(end) = end else {
                return Err(self.error(format!("the file ends early, expected {what}")));
            };
            let mut out = [0u8; N];
            out.copy_from_slice(&self.bytes[self.pos..end]);
            self.pos = end;
            Ok(out)
        }

        fn u64(&mut self, what: &str) -> Result<u64, DatasetError> {
            self.take::<8>(what).map(u64::from_le_bytes)
        }

        fn i32(&mut self, what: &str) -> Result<i32, DatasetError> {
            self.take::<4>(what).map(i32::from_le_bytes)
        }

        fn u32(&mut self, what: &str) -> Result<u32, DatasetError> {
            self.take::<4>(what).map(u32::from_le_bytes)
        }

        fn f64(&mut self, what: &str) -> Result<f64, DatasetError> {
            let v = self.take::<8>(what).map(f64::from_le_bytes)?;
            if v.is_finite() { Ok(v) } else { Err(self.error(format!("{what} is {v}"))) }
        }

        fn skip(&mut self, n: usize, what: &str) -> Result<(), DatasetError> {
            match self.pos.checked_add(n).filter(|e| *e <= self.bytes.len()) {
                Some(end) => {
                    self.pos = end;
                    Ok(())
                }
                None => Err(self.error(format!("the file ends early, expected {what}"))),
            }
        }

        /// A count of records of at least `min_bytes` each, checked against the bytes left.
        fn count(&mut self, min_bytes: usize, what: &str) -> Result<usize, DatasetError> {
            let n = self.u64(what)?;
            let left = (self.bytes.len() - self.pos) as u64;
            if n.checked_mul(min_bytes as u64).is_none_or(|need| need > left) {
                return Err(self.error(format!(
                    "{what} {n} needs at least {min_bytes} bytes each, {left} bytes are left"
                )));
            }
            Ok(n as usize)
        }

        fn name(&mut self) -> Result<String, DatasetError> {
            let rest = &self.bytes[self.pos..];
            let Some(len) = rest.iter().position(|b| *b == 0) else {
                return Err(self.error("an image name has no terminating NUL".into()));
            };
            let name = std::str::from_utf8(&rest[..len])
                .map_err(|_| self.error("an image name is not UTF-8".into()))?
                .to_string();
            if name.is_empty() {
                return Err(self.error("an image name is empty".into()));
            }
            self.pos += len + 1;
            Ok(name)
        }

        fn finish(&self) -> Result<(), DatasetError> {
            if self.pos == self.bytes.len() {
                Ok(())
            } else {
                Err(self
                    .error(format!("{} bytes follow the last record", self.bytes.len() - self.pos)))
            }
        }
    }

    pub(super) fn cameras(path: &Path) -> Result<HashMap<u32, ColmapCamera>, DatasetError> {
        let mut r = Reader::open(path)?;
        let n = r.count(24, "camera count")?;
        let mut out = HashMap::new();
        for _ in 0..n {
            let cam_id = r.u32("a camera id")?;
            let model_id = r.i32("a camera model id")?;
            let model = CameraModel::from_id(model_id)
                .ok_or_else(|| r.error(format!("unknown camera model id {model_id}")))?;
            let w = r.u64("a width")?;
            let h = r.u64("a height")?;
            let params = (0..model.params.len())
                .map(|_| r.f64("a camera parameter"))
                .collect::<Result<_, _>>()?;
            let cam = camera(path, 0, model, w, h, params).map_err(|e| match e {
                DatasetError::Parse { message, .. } => {
                    r.error(format!("camera {cam_id}: {message}"))
                }
                e => e,
            })?;
            if out.insert(cam_id, cam).is_some() {
                return Err(r.error(format!("camera id {cam_id} appears twice")));
            }
        }
        r.finish()?;
        Ok(out)
    }

    pub(super) fn images(path: &Path) -> Result<BTreeMap<u32, ColmapImage>, DatasetError> {
        let mut r = Reader::open(path)?;
        // id, 7 doubles, camera id, a name of at least one byte and its NUL, a point count.
        let n = r.count(4 + 56 + 4 + 2 + 8, "image count")?;
        let mut out = BTreeMap::new();
        for _ in 0..n {
            let image_id = r.u32("an image id")?;
            let mut v = [0.0; 7];
            for x in &mut v {
                *x = r.f64("a pose number")?;
            }
            let camera_id = r.u32("a camera id")?;
            let name = r.name()?;
            let points = r.count(24, "2D point count")?;
            r.skip(points * 24, "the 2D points")?;
            let image = ColmapImage {
                id: image_id,
                name,
                camera_id,
                q: [v[0], v[1], v[2], v[3]],
                t: [v[4], v[5], v[6]],
                at: (path.to_path_buf(), 0),
            };
            if out.insert(image_id, image).is_some() {
                return Err(r.error(format!("image id {image_id} appears twice")));
            }
        }
        r.finish()?;
        Ok(out)
    }

    pub(super) fn points(
        path: &Path,
        images: &BTreeMap<u32, ColmapImage>,
    ) -> Result<Tracks, DatasetError> {
        let mut r = Reader::open(path)?;
        // id, xyz, rgb, error, track length.
        let n = r.count(8 + 24 + 3 + 8 + 8, "point count")?;
        let mut out = Vec::new();
        let mut point_ids = std::collections::HashSet::with_capacity(n);
        for _ in 0..n {
            let point_id = r.u64("a point id")?;
            if !point_ids.insert(point_id) {
                return Err(r.error(format!("point3D id {point_id} appears twice")));
            }
            let x = Vector3::new(r.f64("x")?, r.f64("y")?, r.f64("z")?);
            r.skip(3, "a colour")?;
            r.f64("an error")?;
            let len = r.count(8, "track length")?;
            let mut ids = Vec::new();
            for _ in 0..len {
                let image = r.u32("a track's image id")?;
                r.u32("a track's point index")?;
                if !images.contains_key(&image) {
                    return Err(r.error(format!(
                        "a track names image {image}, which the model does not have"
                    )));
                }
                if !ids.contains(&image) {
                    ids.push(image);
                }
            }
            out.push((x, ids));
        }
        r.finish()?;
        Ok(out)
    }
}

/// COLMAP's `TwoViewGeometry` configuration for a calibrated pair (E known).
pub const CALIBRATED: u32 = 2;

/// A relative pose in the form of COLMAP's two-view geometries (docs/FORMATS.md, "COLMAP
/// two-view geometries"): `cam2_from_cam1` as (qw qx qy qz, tx ty tz), E, and F where both
/// images' intrinsics are known, F in COLMAP's pixel convention (first pixel centre at
/// (0.5, 0.5)).
#[derive(Debug, Clone, PartialEq)]
pub struct TwoViewGeometry {
    /// Image a's name.
    pub name_a: String,
    /// Image b's name.
    pub name_b: String,
    /// The relative pose a -> b (`x_b = R x_a + t`, |t| = 1).
    pub pose: RelativePose,
    /// The essential matrix `[t]x R`.
    pub e: Matrix3<f64>,
    /// The fundamental matrix `K_b^-T E K_a^-1` in COLMAP pixels, when both K are known.
    pub f: Option<Matrix3<f64>>,
    /// The number of inlier matches (feature methods), when known.
    pub inliers: Option<usize>,
}

/// K in COLMAP's pixel convention: the principal point half a pixel further.
fn colmap_k(k: &Matrix3<f64>) -> Matrix3<f64> {
    let mut k = *k;
    k[(0, 2)] += 0.5;
    k[(1, 2)] += 0.5;
    k
}

impl TwoViewGeometry {
    /// The geometry of a relative pose between images `name_a` and `name_b` with intrinsics
    /// `k_a`, `k_b` in relpose's pixel convention (None when unknown: no F).
    pub fn new(
        name_a: String,
        name_b: String,
        pose: RelativePose,
        ks: Option<(&Matrix3<f64>, &Matrix3<f64>)>,
        inliers: Option<usize>,
    ) -> Self {
        let t = Vector3::from(pose.t());
        let e = t.cross_matrix() * pose.rotation_matrix();
        let f = ks.and_then(|(ka, kb)| {
            let ia = colmap_k(ka).try_inverse()?;
            let ib = colmap_k(kb).try_inverse()?;
            Some(ib.transpose() * e * ia)
        });
        Self { name_a, name_b, pose, e, f, inliers }
    }

    /// The line of the text export: names, config, inliers (-1 when unknown), q, t, E, F
    /// (row-major; nine `nan` when unknown).
    pub fn line(&self) -> String {
        let row_major = |m: &Matrix3<f64>| {
            (0..3)
                .flat_map(|r| (0..3).map(move |c| (r, c)))
                .map(|(r, c)| format!("{:e}", m[(r, c)]))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let nums = |v: &[f64]| v.iter().map(|x| format!("{x:e}")).collect::<Vec<_>>().join(" ");
        format!(
            "{} {} {CALIBRATED} {} {} {} {} {}",
            self.name_a,
            self.name_b,
            self.inliers.map_or(-1, |n| n as i64),
            nums(&self.pose.q_wxyz()),
            nums(&self.pose.t()),
            row_major(&self.e),
            self.f.as_ref().map_or_else(|| ["nan"; 9].join(" "), row_major)
        )
    }
}

/// The header of the text export.
pub const TWO_VIEW_HEADER: &str = "# relpose two-view geometries in COLMAP's conventions \
(docs/FORMATS.md): x2 = R x1 + t, F for pixels whose first centre is (0.5, 0.5)\n\
# IMAGE_NAME1 IMAGE_NAME2 CONFIG NUM_INLIERS QW QX QY QZ TX TY TZ E[9] F[9] (row-major)\n";

/// Writes two-view geometries as text (one line each, after [`TWO_VIEW_HEADER`]), atomically.
/// Names with whitespace are an error: the format splits on it, as COLMAP's own text files do.
pub fn write_two_view_geometries(path: &Path, rows: &[TwoViewGeometry]) -> Result<(), ExportError> {
    write_text(path, rows).map_err(|source| ExportError::Io { path: path.to_path_buf(), source })
}

fn write_text(path: &Path, rows: &[TwoViewGeometry]) -> std::io::Result<()> {
    use std::io::Write as _;
    if let Some(bad) = rows
        .iter()
        .flat_map(|r| [&r.name_a, &r.name_b])
        .find(|n| n.is_empty() || n.chars().any(char::is_whitespace))
    {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("image name {bad:?} is empty or holds whitespace"),
        ));
    }
    let mut file = crate::atomic::AtomicFile::create(path)?;
    file.write_all(TWO_VIEW_HEADER.as_bytes())?;
    for r in rows {
        writeln!(file, "{}", r.line())?;
    }
    file.commit()
}

/// Why estimates could not be exported as two-view geometries.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// An estimate record has no image path to name its images by.
    #[error("estimate {entry} has no image_a/image_b to name its images by")]
    NoImageName {
        /// 1-based entry of the estimates.
        entry: usize,
    },
    /// An estimate's pose is not a valid relative pose.
    #[error("estimate {entry}: {source}")]
    Pose {
        /// 1-based entry of the estimates.
        entry: usize,
        /// Why.
        #[source]
        source: crate::pose::GeometryError,
    },
    /// A pair of the pair list has a K that is not a valid intrinsic matrix.
    #[error("pair {entry} of the pair list: {side}: {source}")]
    Intrinsics {
        /// 1-based entry of the pair list.
        entry: usize,
        /// `k_a` or `k_b`.
        side: &'static str,
        /// What is wrong.
        #[source]
        source: crate::camera::CameraError,
    },
    /// An image name COLMAP's text readers would misread (empty, a leading `#`, a space at
    /// either end, a line break).
    #[error(
        "estimate {entry}: the image name {name:?} cannot stand in a COLMAP text file (empty, a \
         leading '#', a space at either end or a line break); rename the file or pass \
         --image-root"
    )]
    BadName {
        /// 1-based entry of the estimates.
        entry: usize,
        /// The name.
        name: String,
    },
    /// Two image paths get one COLMAP name (the same file name in two folders).
    #[error(
        "estimate {entry}: {path_a} and {path_b} would both be named {name:?} in COLMAP; pass \
         --image-root (COLMAP's image folder) so that names keep their folders"
    )]
    NameClash {
        /// 1-based entry of the estimates.
        entry: usize,
        /// The name.
        name: String,
        /// The first path given that name.
        path_a: String,
        /// The other path.
        path_b: String,
    },
    /// The file could not be written.
    #[error("cannot write {}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// A name for an image path: relative to `image_root` when it lies under it (COLMAP names
/// images relative to its image folder), else the file name.
fn image_name(path: &str, image_root: Option<&Path>) -> String {
    let p = Path::new(path);
    image_root
        .and_then(|root| p.strip_prefix(root).ok())
        .map(|rel| rel.to_string_lossy().into_owned())
        .or_else(|| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| path.to_string())
}

/// The two-view geometries of estimate records (failures, with or without a pose, left out:
/// the count is returned beside them). With the pair list the estimates are for, each pair's
/// intrinsics give F; they must be valid intrinsic matrices. Image names must be ones COLMAP's
/// text readers take, and one name must not stand for two paths.
pub fn two_view_geometries(
    estimates: &[crate::records::EstimateRecord],
    pairs: Option<&[crate::records::PairRecord]>,
    image_root: Option<&Path>,
) -> Result<(Vec<TwoViewGeometry>, usize), ExportError> {
    use crate::compare::PairKey;
    let mut ks: HashMap<PairKey, (Matrix3<f64>, Matrix3<f64>)> = HashMap::new();
    for (i, p) in pairs.unwrap_or_default().iter().enumerate() {
        let (Some(a), Some(b)) = (p.k_a, p.k_b) else { continue };
        let (a, b) = (Matrix3::from_row_slice(&a), Matrix3::from_row_slice(&b));
        for (side, k) in [("k_a", &a), ("k_b", &b)] {
            crate::camera::check_intrinsics(k).map_err(|source| ExportError::Intrinsics {
                entry: i + 1,
                side,
                source,
            })?;
        }
        ks.insert(PairKey::of_pair(p), (a, b));
    }
    let mut names: HashMap<String, String> = HashMap::new();
    let mut name_of = |entry: usize, path: &str| -> Result<String, ExportError> {
        let name = image_name(path, image_root);
        let readable = !name.is_empty()
            && !name.starts_with('#')
            && name.trim() == name
            && !name.contains(['\n', '\r']);
        if !readable {
            return Err(ExportError::BadName { entry, name });
        }
        match names.get(&name) {
            Some(first) if first != path => Err(ExportError::NameClash {
                entry,
                name,
                path_a: first.clone(),
                path_b: path.to_owned(),
            }),
            Some(_) => Ok(name),
            None => {
                names.insert(name.clone(), path.to_owned());
                Ok(name)
            }
        }
    };
    let mut out = Vec::new();
    let mut failed = 0;
    for (i, r) in estimates.iter().enumerate() {
        let (Some(q), Some(t), false) = (r.q, r.t, r.failed) else {
            failed += 1;
            continue;
        };
        let (Some(a), Some(b)) = (&r.image_a, &r.image_b) else {
            return Err(ExportError::NoImageName { entry: i + 1 });
        };
        let pose = RelativePose::from_raw(q, t)
            .map_err(|source| ExportError::Pose { entry: i + 1, source })?;
        let k = ks.get(&PairKey::of_record(r)).map(|(a, b)| (a, b));
        out.push(TwoViewGeometry::new(
            name_of(i + 1, a)?,
            name_of(i + 1, b)?,
            pose,
            k,
            r.inliers.map(|n| n as usize),
        ));
    }
    Ok((out, failed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::test_util::test_data;
    use crate::metrics::rotation_error_deg;

    fn fixture(form: &str) -> PathBuf {
        test_data().join("colmap_strecha/sparse").join(form)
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
    fn covisibility_pairs() {
        let rec = read(&fixture("1")).unwrap();
        let cov = rec.covisibility.as_ref().unwrap();
        assert_eq!(cov.points_seen.len(), 3);
        let all = cov.pairs(&rec.scene, 0.0).unwrap();
        assert_eq!(
            all.pairs.iter().map(|p| (p.index_a, p.index_b)).collect::<Vec<_>>(),
            [(0, 1), (0, 2), (1, 2)]
        );
        for p in &all.pairs {
            let expected = cov.shared[&(p.index_a, p.index_b)] as f64
                / cov.points_seen[p.index_a].min(cov.points_seen[p.index_b]) as f64;
            assert_eq!(p.overlap, expected);
            assert!(p.overlap > 0.0 && p.overlap <= 1.0);
        }
        let most = all.pairs.iter().map(|p| p.overlap).fold(0.0, f64::max);
        let strict = cov.pairs(&rec.scene, most).unwrap();
        assert!(strict.pairs.iter().all(|p| p.overlap == most) && !strict.pairs.is_empty());
        assert!(matches!(cov.pairs(&rec.scene, 1.5), Err(PairsError::InvalidMinOverlap(_))));
    }

    /// A one-camera, two-image text model with `camera` as the cameras.txt line.
    fn write_model(dir: &Path, camera_line: &str) {
        std::fs::write(dir.join("cameras.txt"), format!("# c\n{camera_line}\n")).unwrap();
        std::fs::write(
            dir.join("images.txt"),
            "# i\n1 1 0 0 0 0 0 0 1 a.png\n10 20 -1\n2 0.9950042 0 0.0998334 0 -1 0 0 1 b.png\n\n",
        )
        .unwrap();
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
    fn bad_text_input_names_file_line_and_value() {
        let d = tempfile::tempdir().unwrap();
        let err = |camera: &str| {
            write_model(d.path(), camera);
            read(d.path()).unwrap_err().to_string()
        };
        let msg = err("1 PINHOLE 100 80 100 100 50");
        assert!(
            msg.contains("cameras.txt:2") && msg.contains("4 parameters") && msg.contains("got 3"),
            "{msg}"
        );
        let msg = err("1 KANNALA 100 80 1 2 3");
        assert!(msg.contains("cameras.txt:2") && msg.contains("'KANNALA'"), "{msg}");
        let msg = err("1 PINHOLE 0 80 100 100 50 40");
        assert!(msg.contains("width 0"), "{msg}");
        let msg = err("1 PINHOLE 100 80 -100 100 50 40");
        assert!(msg.contains("cameras.txt:2") && msg.contains("focal"), "{msg}");
        let msg = err("1 PINHOLE 100 80 nan 100 50 40");
        assert!(msg.contains("'nan'"), "{msg}");
        let msg = err("2 PINHOLE 100 80 100 100 50 40");
        assert!(msg.contains("images.txt:2") && msg.contains("camera 1"), "{msg}");
        write_model(d.path(), "1 PINHOLE 100 80 100 100 50 40");
        let images = d.path().join("images.txt");
        let good = std::fs::read_to_string(&images).unwrap();
        std::fs::write(&images, good.replace("1 1 0 0 0", "1 0 0 0 0")).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.txt:2") && msg.contains("quaternion"), "{msg}");
        std::fs::write(&images, good.replace("10 20 -1", "10 20")).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.txt:3") && msg.contains("2 fields"), "{msg}");
        std::fs::write(&images, good.replace("2 0.99", "1 0.99")).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("image id 1 appears twice"));
        std::fs::write(&images, &good).unwrap();
        std::fs::write(d.path().join("points3D.txt"), "1 0 0 5 1 2 3 0.5 1 0 3 0\n").unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("points3D.txt:1") && msg.contains("image 3"), "{msg}");
        std::fs::write(d.path().join("points3D.txt"), "1 0 0 5 1 2 3 0.5 1 0 2\n").unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("points3D.txt:1"));
    }

    #[test]
    fn names_must_be_unique_and_inside_the_image_folder() {
        let d = tempfile::tempdir().unwrap();
        write_model(d.path(), "1 PINHOLE 100 80 100 100 50 40");
        let images = d.path().join("images.txt");
        let good = std::fs::read_to_string(&images).unwrap();
        let with_b = |name: &str| good.replace(" b.png", &format!(" {name}"));
        for (b, says) in [
            ("a.png", "images 1 and 2 have the same name a.png"),
            ("/etc/passwd", "not a relative path"),
            ("../outside.png", "not a relative path"),
            ("sub/../../x.png", "not a relative path"),
            ("c:\\x.png", "not a relative path"),
        ] {
            std::fs::write(&images, with_b(b)).unwrap();
            let msg = read(d.path()).unwrap_err().to_string();
            assert!(msg.contains("images.txt:4") && msg.contains(says), "{b}: {msg}");
        }
        // a.png and a.jpg: both ids keep their extension; a lone stem loses it.
        std::fs::write(&images, with_b("a.jpg")).unwrap();
        let ids: Vec<String> =
            read(d.path()).unwrap().scene.views.into_iter().map(|v| v.id).collect();
        assert_eq!(ids, ["a.png", "a.jpg"]);
        std::fs::write(&images, with_b("sub/b.png")).unwrap();
        let ids: Vec<String> =
            read(d.path()).unwrap().scene.views.into_iter().map(|v| v.id).collect();
        assert_eq!(ids, ["a", "sub/b"]);
        // Duplicate point ids.
        std::fs::write(&images, &good).unwrap();
        std::fs::write(
            d.path().join("points3D.txt"),
            "7 0 0 5 1 2 3 0.5 1 0 2 0\n7 0 1 5 1 2 3 0.5 1 1 2 1\n",
        )
        .unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(
            msg.contains("points3D.txt:2") && msg.contains("point3D id 7 appears twice"),
            "{msg}"
        );
    }

    #[test]
    fn covisible_views_that_share_a_centre_are_listed_not_dropped() {
        let d = tempfile::tempdir().unwrap();
        write_model(d.path(), "1 PINHOLE 100 80 100 100 50 40");
        let images = d.path().join("images.txt");
        let good = std::fs::read_to_string(&images).unwrap();
        // b rotated about a's centre: no baseline.
        std::fs::write(&images, good.replace("0 -1 0 0 1 b.png", "0 0 0 0 1 b.png")).unwrap();
        std::fs::write(d.path().join("points3D.txt"), "7 0 0 5 1 2 3 0.5 1 0 2 0\n").unwrap();
        let rec = read(d.path()).unwrap();
        let set = rec.covisibility.as_ref().unwrap().pairs(&rec.scene, 0.0).unwrap();
        assert!(set.pairs.is_empty());
        assert_eq!(set.no_baseline, [(0, 1)]);
        assert!(set.no_baseline_note(&rec.scene).unwrap().contains("a-b"));
    }

    #[test]
    fn an_unreadable_image_is_an_error_or_with_keep_going_a_view_without_image() {
        let d = tempfile::tempdir().unwrap();
        let model = d.path().join("sparse");
        std::fs::create_dir_all(&model).unwrap();
        std::fs::create_dir_all(d.path().join("images")).unwrap();
        write_model(&model, "1 PINHOLE 100 80 100 100 50 40");
        image::RgbImage::new(100, 80).save(d.path().join("images/a.png")).unwrap();
        std::fs::write(d.path().join("images/b.png"), b"not a png").unwrap();
        let msg = read(&model).unwrap_err().to_string();
        assert!(msg.contains("b.png"), "{msg}");
        let rec = read_with(&model, true).unwrap();
        assert!(rec.scene.views[0].image.is_some() && rec.scene.views[1].image.is_none());
        assert_eq!(rec.unreadable_images.len(), 1);
        assert!(rec.missing_images.is_empty());
        let note = rec.unreadable_images_note().unwrap();
        assert!(
            note.contains("1 of 2 images could not be read") && note.contains("b.png"),
            "{note}"
        );
    }

    #[test]
    fn a_binary_models_bad_pose_names_the_image_not_line_0() {
        let d = tempfile::tempdir().unwrap();
        let src = fixture("1");
        for f in ["cameras.bin", "images.bin"] {
            std::fs::copy(src.join(f), d.path().join(f)).unwrap();
        }
        let images = d.path().join("images.bin");
        let mut bytes = std::fs::read(&images).unwrap();
        // The first image's quaternion (after the count and its id): 1e-300 in every part.
        for i in 0..4 {
            let at = 8 + 4 + 8 * i;
            bytes[at..at + 8].copy_from_slice(&1e-300f64.to_le_bytes());
        }
        std::fs::write(&images, &bytes).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.bin: image ") && !msg.contains(":0"), "{msg}");
    }

    #[test]
    fn bad_binary_input_names_the_byte() {
        let d = tempfile::tempdir().unwrap();
        let src = fixture("1");
        for f in ["cameras.bin", "images.bin", "points3D.bin"] {
            std::fs::copy(src.join(f), d.path().join(f)).unwrap();
        }
        let images = d.path().join("images.bin");
        let good = std::fs::read(&images).unwrap();
        // A huge image count is refused before any loop.
        let mut bad = good.clone();
        bad[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(&images, &bad).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(
            msg.contains("images.bin") && msg.contains("at byte 8") && msg.contains("image count"),
            "{msg}"
        );
        // Truncated, and trailing bytes.
        std::fs::write(&images, &good[..good.len() - 5]).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("images.bin"));
        let mut longer = good.clone();
        longer.push(0);
        std::fs::write(&images, &longer).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("1 bytes follow"));
        // An unknown camera model id.
        std::fs::write(&images, &good).unwrap();
        let cameras = d.path().join("cameras.bin");
        let mut cams = std::fs::read(&cameras).unwrap();
        cams[12..16].copy_from_slice(&99i32.to_le_bytes());
        std::fs::write(&cameras, &cams).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("cameras.bin") && msg.contains("model id 99"), "{msg}");
    }

    #[test]
    fn two_view_geometries_satisfy_the_epipolar_constraint_in_colmap_pixels() {
        // The model's own relative poses and the points it triangulated: every point both
        // views see must lie on its epipolar line in COLMAP's pixel coordinates.
        let rec = read(&fixture("0")).unwrap();
        let scene = &rec.scene;
        let d = tempfile::tempdir().unwrap();
        let tracks = text::points(
            &fixture("0").join("points3D.txt"),
            &text::images(&fixture("0").join("images.txt")).unwrap(),
        )
        .unwrap();
        let mut rows = Vec::new();
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            let (va, vb) = (&scene.views[a], &scene.views[b]);
            let pose = RelativePose::between(&va.camera.pose, &vb.camera.pose).unwrap();
            let g = TwoViewGeometry::new(
                format!("{}.jpg", va.id),
                format!("{}.jpg", vb.id),
                pose,
                Some((&va.camera.k, &vb.camera.k)),
                Some(7),
            );
            let f = g.f.unwrap();
            let (ia, ib) = (rec.image_ids[a], rec.image_ids[b]);
            let mut n = 0;
            for (x, _) in tracks.iter().filter(|(_, ids)| ids.contains(&ia) && ids.contains(&ib)) {
                let pa = va.camera.project(x).unwrap().add_scalar(0.5).push(1.0);
                let pb = vb.camera.project(x).unwrap().add_scalar(0.5).push(1.0);
                let line = f * pa;
                let dist = pb.dot(&line).abs() / line.fixed_rows::<2>(0).norm();
                assert!(dist < 1e-6, "{a}-{b}: {dist} px");
                n += 1;
            }
            assert!(n > 100, "{n}");
            rows.push(g);
        }
        let path = d.path().join("two_view_geometries.txt");
        write_two_view_geometries(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(lines.len(), 3);
        let toks: Vec<&str> = lines[0].split(' ').collect();
        assert_eq!(toks.len(), 4 + 7 + 9 + 9);
        assert_eq!(&toks[..4], ["0000.jpg", "0001.jpg", "2", "7"]);
        let q: Vec<f64> = toks[4..8].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(q, rows[0].pose.q_wxyz());
        let e: Vec<f64> = toks[11..20].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(e[1], rows[0].e[(0, 1)]);
        rows[0].name_a = "a b.jpg".into();
        assert!(
            write_two_view_geometries(&path, &rows)
                .unwrap_err()
                .to_string()
                .contains("\"a b.jpg\"")
        );
    }

    #[test]
    fn export_leaves_out_failures_and_refuses_what_colmap_would_misread() {
        use crate::records::{EstimateRecord, PairRecord};
        let pair = |a: &str, b: &str| PairRecord {
            image_a: Some(a.into()),
            image_b: Some(b.into()),
            ..PairRecord::default()
        };
        let est = |p: &PairRecord| {
            EstimateRecord::from_q_t("m", p, Some(([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0])), 1.0)
        };
        let (p1, p2) = (pair("x/a.png", "x/b.png"), pair("x/a.png", "x/c.png"));
        let mut marked = est(&p2);
        marked.failed = true;
        let (rows, failed) = two_view_geometries(&[est(&p1), marked], None, None).unwrap();
        assert_eq!((rows.len(), failed), (1, 1));
        assert_eq!((rows[0].name_a.as_str(), rows[0].name_b.as_str()), ("a.png", "b.png"));
        // one file name in two folders, a name COLMAP reads as a comment
        let clash = est(&pair("y/a.png", "x/b.png"));
        let e = two_view_geometries(&[est(&p1), clash], None, None).unwrap_err().to_string();
        assert!(e.contains("x/a.png and y/a.png would both be named \"a.png\""), "{e}");
        let e = two_view_geometries(&[est(&pair("#a.png", "b.png"))], None, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("leading '#'"), "{e}");
        // pair-list K: a negative focal, K[2][2] = 7 and a lower-triangular K are refused
        for k in [
            [-500.0, 0.0, 10.0, 0.0, 500.0, 10.0, 0.0, 0.0, 1.0],
            [500.0, 0.0, 10.0, 0.0, 500.0, 10.0, 0.0, 0.0, 7.0],
            [500.0, 0.0, 0.0, 0.0, 500.0, 0.0, 10.0, 10.0, 1.0],
        ] {
            let with_k = PairRecord { k_a: Some(k), k_b: Some(k), ..p1.clone() };
            let e =
                two_view_geometries(&[est(&p1)], Some(&[with_k]), None).unwrap_err().to_string();
            assert!(e.contains("pair 1 of the pair list: k_a: intrinsic matrix is invalid"), "{e}");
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
