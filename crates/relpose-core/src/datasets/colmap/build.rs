//! The scene of a COLMAP model from what the text or binary reader read: views, their images,
//! ids and depth ranges, and the co-visibility of the tracks.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{ColmapCamera, ColmapImage, Covisibility, Reconstruction, Tracks};
use crate::camera::Camera;
use crate::datasets::{
    DatasetError, Distortion, Scene, View, bundler::depth_range_of, fit_to_image, image_size_of,
    strecha::check_aspect,
};
use crate::pose::{Pose, unit_quaternion_from_wxyz};

pub(super) fn build(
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

#[cfg(test)]
mod tests {
    use crate::datasets::colmap::tests::write_model;
    use crate::datasets::colmap::{read, read_with};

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
}
