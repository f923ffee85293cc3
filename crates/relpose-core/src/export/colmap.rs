//! Estimated relative poses as COLMAP two-view geometries (docs/FORMATS.md, "COLMAP two-view
//! geometries"): the writer of `relpose export-colmap`. The model reader is
//! [`crate::datasets::colmap`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use crate::pose::RelativePose;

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

/// E = `[t]x R` of `pose` and, with both K (relpose's pixels), F = `K_b^-T E K_a^-1` in
/// COLMAP's pixels (`None` without K or for a singular one): what both COLMAP writers store.
pub(crate) fn essential_and_fundamental(
    pose: &RelativePose,
    ks: Option<(&Matrix3<f64>, &Matrix3<f64>)>,
) -> (Matrix3<f64>, Option<Matrix3<f64>>) {
    let e = Vector3::from(pose.t()).cross_matrix() * pose.rotation_matrix();
    let f = ks.and_then(|(ka, kb)| {
        let ia = colmap_k(ka).try_inverse()?;
        let ib = colmap_k(kb).try_inverse()?;
        Some(ib.transpose() * e * ia)
    });
    (e, f)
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
        let (e, f) = essential_and_fundamental(&pose, ks);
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
    use crate::datasets::colmap::read;
    use crate::datasets::colmap::tests::{fixture, fixture_tracks};

    #[test]
    fn two_view_geometries_satisfy_the_epipolar_constraint_in_colmap_pixels() {
        // The model's own relative poses and the points it triangulated: every point both
        // views see must lie on its epipolar line in COLMAP's pixel coordinates.
        let rec = read(&fixture("0")).unwrap();
        let scene = &rec.scene;
        let d = tempfile::tempdir().unwrap();
        let tracks = fixture_tracks();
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
}
