//! Estimated pairs as a COLMAP database (docs/FORMATS.md, "COLMAP database"): the cameras,
//! images, keypoints, matches and two-view geometries that COLMAP's mapper reads, so that
//! `relpose export-colmap --out database.db` followed by `colmap mapper` (or
//! `pycolmap.incremental_mapping`) reconstructs the images from relpose's matches.
//!
//! The schema is COLMAP's since 3.12 (rigs and frames; each image its own camera, rig and
//! frame, as COLMAP's feature extractor writes them). COLMAP's pixels have the first pixel's
//! centre at (0.5, 0.5), relpose's at (0, 0): keypoints and principal points are moved half a
//! pixel here, and nowhere else.
//!
//! Keypoints are not a second detection: an image's keypoints are the distinct points its
//! pairs were matched on (the same detection gives the same point, bit for bit, in every pair
//! of the image), so COLMAP's tracks join across pairs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use crate::camera::ImageSize;
use crate::pipeline::correspondences::Correspondences;
use crate::pose::RelativePose;
use crate::records::EstimateRecord;

mod export;
mod sqlite;

pub use export::{ExportError, Exported, export_pairs};

/// COLMAP's `TwoViewGeometry` configuration of a pair with both intrinsics known (E).
const CALIBRATED: i64 = super::colmap::CALIBRATED as i64;
/// The configuration of a pair whose intrinsics were estimated (F only).
const UNCALIBRATED: i64 = 3;
/// COLMAP's camera models used here.
const PINHOLE: i64 = 1;
/// `f, cx, cy, k`: COLMAP's default model for images of unknown intrinsics.
const SIMPLE_RADIAL: i64 = 2;
/// COLMAP's sensor type of a camera (rigs, frames).
const SENSOR_CAMERA: i64 = 0;
/// COLMAP's pair ids: `image_id1 * MAX_IMAGE_ID + image_id2` with `image_id1 < image_id2`.
const MAX_IMAGE_ID: i64 = 2_147_483_647;

/// The largest shift, pixels, that dropping K's skew may make anywhere in the image (COLMAP's
/// cameras have none; calibrations often carry a negligible one).
const SKEW_PIXELS: f64 = 0.01;

/// Why a database could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    /// SQLite failed (the file, the disk).
    #[error("{path}: {source}")]
    Sqlite {
        /// The database.
        path: PathBuf,
        /// SQLite's error.
        #[source]
        source: rusqlite::Error,
    },
    /// Creating, syncing or renaming the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The database.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// One image name with two sizes.
    #[error("image {name} is {first} in one pair and {second} in another")]
    SizeConflict {
        /// The image.
        name: String,
        /// Its first size, `WxH`.
        first: String,
        /// The other, `WxH`.
        second: String,
    },
    /// One image with two different known intrinsics.
    #[error(
        "image {name} has two different intrinsics: {first} in one pair and {second} in \
         another (COLMAP keeps one camera per image)"
    )]
    IntrinsicsConflict {
        /// The image.
        name: String,
        /// `fx,fy,cx,cy` of one pair.
        first: String,
        /// `fx,fy,cx,cy` of another.
        second: String,
    },
    /// Intrinsics COLMAP's pinhole model cannot hold.
    #[error(
        "image {name}: K {k:?} has a skew (more than {SKEW_PIXELS} px over the image) or is not \
         upper triangular; COLMAP's cameras have none"
    )]
    Skewed {
        /// The image.
        name: String,
        /// K, row-major.
        k: [f64; 9],
    },
    /// A match that indexes no point, or points that lie outside their image.
    #[error("pair {name_a} {name_b}: {why}")]
    BadMatches {
        /// Image a.
        name_a: String,
        /// Image b.
        name_b: String,
        /// What is wrong.
        why: String,
    },
}

/// One image of the database: its name (relative to COLMAP's image folder), its size, and
/// the intrinsics its poses were solved with when they were known rather than estimated.
#[derive(Debug, Clone, PartialEq)]
pub struct DatabaseImage {
    /// The name COLMAP finds it by, relative to its image folder.
    pub name: String,
    /// The size of the image as decoded (upright).
    pub size: ImageSize,
    /// Known K, relpose's pixel convention.
    pub k: Option<Matrix3<f64>>,
    /// Focal lengths the solver settled on without known K (their median starts COLMAP's
    /// SIMPLE_RADIAL camera; COLMAP refines it).
    pub focal_guesses: Vec<f64>,
}

/// One pair of the database: two images (positions in the image list), the pose and the
/// matches it was solved on.
#[derive(Debug, Clone, Copy)]
pub struct DatabasePair<'a> {
    /// Image a's position.
    pub a: usize,
    /// Image b's position.
    pub b: usize,
    /// `x_b = R x_a + t`.
    pub pose: RelativePose,
    /// The matches, the inlier mask and the K used.
    pub correspondences: &'a Correspondences,
    /// Whether both K were known (E is written; otherwise only F).
    pub calibrated: bool,
}

/// What a written database holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct DatabaseSummary {
    /// Images (each its own camera).
    pub images: usize,
    /// Images with known intrinsics (PINHOLE, `prior_focal_length` 1).
    pub calibrated_images: usize,
    /// Pairs with matches and a two-view geometry.
    pub pairs: usize,
    /// Matches over all pairs.
    pub matches: usize,
    /// Inlier matches over all pairs.
    pub inliers: usize,
    /// Pairs left out because they repeat an earlier pair (either order).
    pub repeated_pairs: usize,
    /// Pairs left out because both sides are the same image.
    pub same_image_pairs: usize,
}

/// One estimated pair as the database sees it: its images' names (relative to COLMAP's image
/// folder) and sizes, its record and, for a pose from matches, its matches.
#[derive(Debug, Clone, Copy)]
pub struct EstimatedPair<'a> {
    /// The names of images a and b.
    pub names: [&'a str; 2],
    /// Their sizes as decoded.
    pub sizes: [ImageSize; 2],
    /// The estimate record (its `intrinsics` and `k_a`/`k_b` say which K were known).
    pub record: &'a EstimateRecord,
    /// The matches of a pose from matches (`None` otherwise: the pair has no rows).
    pub correspondences: Option<&'a Correspondences>,
}

/// The `intrinsics` of a record whose K were known rather than estimated.
const KNOWN_INTRINSICS: [&str; 4] = ["pair_list", "given", "file", "exif"];

/// `fx,fy,cx,cy` of K, for messages.
fn params_text(k: &Matrix3<f64>) -> String {
    format!("{},{},{},{}", k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)])
}

/// The images (in order of first use) and pairs of `estimated`: each image once, with the K
/// its pairs were solved with where it was known (the same in every pair, else an error) or
/// the focal lengths the solver settled on. Pairs without matches or pose contribute their
/// images only.
pub fn from_estimates<'a>(
    estimated: &[EstimatedPair<'a>],
) -> Result<(Vec<DatabaseImage>, Vec<DatabasePair<'a>>), DatabaseError> {
    let mut images: Vec<DatabaseImage> = Vec::new();
    let mut position: HashMap<&str, usize> = HashMap::new();
    let mut pairs = Vec::new();
    for e in estimated {
        let mut at = [0; 2];
        for (slot, (name, size)) in at.iter_mut().zip(e.names.into_iter().zip(e.sizes)) {
            let i = *position.entry(name).or_insert_with(|| {
                images.push(DatabaseImage {
                    name: name.to_owned(),
                    size,
                    k: None,
                    focal_guesses: Vec::new(),
                });
                images.len() - 1
            });
            if images[i].size != size {
                let wh = |s: ImageSize| format!("{}x{}", s.width, s.height);
                return Err(DatabaseError::SizeConflict {
                    name: name.to_owned(),
                    first: wh(images[i].size),
                    second: wh(size),
                });
            }
            *slot = i;
        }
        let (Some(c), Some(q), Some(t)) = (e.correspondences, e.record.q, e.record.t) else {
            continue;
        };
        let Ok(pose) = RelativePose::from_raw(q, t) else { continue };
        let known = e.record.intrinsics.as_deref().is_some_and(|s| KNOWN_INTRINSICS.contains(&s));
        for (&i, k) in at.iter().zip(c.k) {
            let image = &mut images[i];
            if !known {
                image.focal_guesses.push(k[(0, 0)]);
                continue;
            }
            match image.k {
                None => image.k = Some(k),
                Some(first) if (first - k).abs().max() > 1e-9 * first.abs().max().max(1.0) => {
                    return Err(DatabaseError::IntrinsicsConflict {
                        name: image.name.clone(),
                        first: params_text(&first),
                        second: params_text(&k),
                    });
                }
                Some(_) => {}
            }
        }
        pairs.push(DatabasePair {
            a: at[0],
            b: at[1],
            pose,
            correspondences: c,
            calibrated: known,
        });
    }
    // An image known in one pair and estimated in another keeps its known K.
    for image in &mut images {
        if image.k.is_some() {
            image.focal_guesses.clear();
        }
    }
    Ok((images, pairs))
}

/// The camera row of an image: model, parameters (COLMAP pixels) and `prior_focal_length`.
fn camera_of(image: &DatabaseImage) -> Result<(i64, Vec<f64>, i64), DatabaseError> {
    let (w, h) = (f64::from(image.size.width), f64::from(image.size.height));
    if let Some(k) = image.k {
        // COLMAP has no skew: one that moves no pixel of the image by SKEW_PIXELS is dropped
        let skew_shift = k[(0, 1)].abs() * h / k[(1, 1)].abs();
        let skewed = !(skew_shift <= SKEW_PIXELS)
            || k[(1, 0)] != 0.0
            || k[(2, 0)] != 0.0
            || k[(2, 1)] != 0.0;
        if skewed || k[(2, 2)] != 1.0 {
            let k = std::array::from_fn(|i| k[(i / 3, i % 3)]);
            return Err(DatabaseError::Skewed { name: image.name.clone(), k });
        }
        return Ok((PINHOLE, vec![k[(0, 0)], k[(1, 1)], k[(0, 2)] + 0.5, k[(1, 2)] + 0.5], 1));
    }
    let mut guesses: Vec<f64> =
        image.focal_guesses.iter().copied().filter(|f| f.is_finite() && *f > 0.0).collect();
    guesses.sort_by(f64::total_cmp);
    // COLMAP's own starting value without a prior: 1.2 times the long side.
    let f = guesses.get(guesses.len() / 2).copied().unwrap_or(1.2 * w.max(h));
    Ok((SIMPLE_RADIAL, vec![f, w / 2.0, h / 2.0, 0.0], 0))
}

/// The keypoints of each image: the distinct points of its pairs, in order of first use.
#[derive(Default)]
struct Keypoints {
    points: Vec<[f32; 2]>,
    index: HashMap<[u64; 2], u32>,
}

impl Keypoints {
    /// The index of `(x, y)` (relpose pixels), added at its first use.
    fn index_of(&mut self, x: f64, y: f64) -> u32 {
        let next = self.points.len() as u32;
        *self.index.entry([x.to_bits(), y.to_bits()]).or_insert_with(|| {
            self.points.push([(x + 0.5) as f32, (y + 0.5) as f32]);
            next
        })
    }
}

/// One pair's rows for the database: its pair id, the matches as keypoint indices in id
/// order, and the inlier matches.
struct PairRows {
    pair_id: i64,
    matches: Vec<[u32; 2]>,
    inliers: Vec<[u32; 2]>,
    config: i64,
    f: Matrix3<f64>,
    e: Matrix3<f64>,
    q: [f64; 4],
    t: [f64; 3],
}

/// Checks that every point of `c` lies in its image (to half a pixel) and that its lists agree.
fn check_matches(
    c: &Correspondences,
    (ia, ib): (&DatabaseImage, &DatabaseImage),
) -> Result<(), DatabaseError> {
    let bad = |why: String| DatabaseError::BadMatches {
        name_a: ia.name.clone(),
        name_b: ib.name.clone(),
        why,
    };
    if c.inliers.len() != c.len() {
        return Err(bad(format!("{} matches but {} inlier flags", c.len(), c.inliers.len())));
    }
    for (image, at) in [(ia, 0), (ib, 2)] {
        let (w, h) = (f64::from(image.size.width), f64::from(image.size.height));
        let inside =
            |x: f64, y: f64| (-0.5..=w + 0.5).contains(&x) && (-0.5..=h + 0.5).contains(&y);
        if let Some(p) = c.points.iter().find(|p| !inside(p[at], p[at + 1])) {
            return Err(bad(format!(
                "a match at ({}, {}) lies outside {} ({}x{})",
                p[at],
                p[at + 1],
                image.name,
                image.size.width,
                image.size.height
            )));
        }
    }
    Ok(())
}

/// The rows of `pair` (images `ids` 1-based, keypoints `kps`), in COLMAP's order: the image of
/// the smaller id first, the geometry inverted when that is image b.
fn pair_rows(pair: &DatabasePair<'_>, (id_a, id_b): (i64, i64), kps: &mut [Keypoints]) -> PairRows {
    let c = pair.correspondences;
    let swap = id_a > id_b;
    let mut matches = Vec::with_capacity(c.len());
    let mut inliers = Vec::new();
    for (p, &inlier) in c.points.iter().zip(&c.inliers) {
        let ka = kps[pair.a].index_of(p[0], p[1]);
        let kb = kps[pair.b].index_of(p[2], p[3]);
        let m = if swap { [kb, ka] } else { [ka, kb] };
        matches.push(m);
        if inlier {
            inliers.push(m);
        }
    }
    let (pose, (k1, k2)) =
        if swap { (pair.pose.inverse(), (c.k[1], c.k[0])) } else { (pair.pose, (c.k[0], c.k[1])) };
    let (e, f) = super::colmap::essential_and_fundamental(&pose, Some((&k1, &k2)));
    let f = f.unwrap_or_else(Matrix3::zeros);
    let (lo, hi) = (id_a.min(id_b), id_a.max(id_b));
    PairRows {
        pair_id: lo * MAX_IMAGE_ID + hi,
        matches,
        inliers,
        config: if pair.calibrated { CALIBRATED } else { UNCALIBRATED },
        f,
        e,
        q: pose.q_wxyz(),
        t: pose.t(),
    }
}

/// Writes `images` and `pairs` as a new COLMAP database at `path`, atomically (a temporary
/// file beside it, renamed over it once complete). A pair that repeats an earlier one (in
/// either order) or whose two sides are one image is left out and counted.
pub fn write_database(
    path: &Path,
    images: &[DatabaseImage],
    pairs: &[DatabasePair<'_>],
) -> Result<DatabaseSummary, DatabaseError> {
    let mut summary = DatabaseSummary { images: images.len(), ..DatabaseSummary::default() };
    let mut cameras = Vec::with_capacity(images.len());
    for image in images {
        let camera = camera_of(image)?;
        summary.calibrated_images += usize::from(camera.0 == PINHOLE);
        cameras.push(camera);
    }
    // image ids 1.. in list order
    let id = |i: usize| i as i64 + 1;
    let mut kps: Vec<Keypoints> = images.iter().map(|_| Keypoints::default()).collect();
    let mut seen = std::collections::HashSet::new();
    let mut rows = Vec::with_capacity(pairs.len());
    for pair in pairs {
        if pair.a == pair.b {
            summary.same_image_pairs += 1;
            continue;
        }
        let (Some(ia), Some(ib)) = (images.get(pair.a), images.get(pair.b)) else {
            return Err(DatabaseError::BadMatches {
                name_a: pair.a.to_string(),
                name_b: pair.b.to_string(),
                why: format!("an image position beyond the {} images", images.len()),
            });
        };
        if !seen.insert((pair.a.min(pair.b), pair.a.max(pair.b))) {
            summary.repeated_pairs += 1;
            continue;
        }
        check_matches(pair.correspondences, (ia, ib))?;
        let r = pair_rows(pair, (id(pair.a), id(pair.b)), &mut kps);
        summary.pairs += 1;
        summary.matches += r.matches.len();
        summary.inliers += r.inliers.len();
        rows.push(r);
    }

    crate::atomic::write_atomic_at(path, |temp| sqlite::fill(temp, images, &cameras, &kps, &rows))
        .map_err(|e| match e {
            sqlite::Fill::Io(source) => DatabaseError::Io { path: path.to_path_buf(), source },
            sqlite::Fill::Sql(source) => DatabaseError::Sqlite { path: path.to_path_buf(), source },
        })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rusqlite::Connection;

    fn image(name: &str, k: Option<Matrix3<f64>>) -> DatabaseImage {
        DatabaseImage {
            name: name.to_owned(),
            size: ImageSize { width: 640, height: 480 },
            k,
            focal_guesses: Vec::new(),
        }
    }

    fn k() -> Matrix3<f64> {
        Matrix3::new(500.0, 0.0, 319.5, 0.0, 510.0, 239.5, 0.0, 0.0, 1.0)
    }

    fn read_u32(blob: &[u8]) -> Vec<u32> {
        blob.chunks(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }

    fn read_f32(blob: &[u8]) -> Vec<f32> {
        blob.chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }

    fn read_f64(blob: &[u8]) -> Vec<f64> {
        blob.chunks(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
    }

    #[test]
    fn shared_points_are_one_keypoint_and_pairs_are_in_id_order() {
        let r = nalgebra::Rotation3::from_euler_angles(0.01, 0.2, -0.03);
        let pose = RelativePose::from_rt(r.matrix(), &Vector3::new(1.0, 0.1, 0.05)).unwrap();
        let images = [image("a.png", Some(k())), image("b.png", Some(k())), image("c.png", None)];
        // (b, a): stored as (a, b) with the geometry inverted
        let ba = Correspondences {
            points: vec![[10.0, 20.0, 30.0, 40.0], [11.0, 21.0, 31.0, 41.0]],
            scores: vec![0.9, 0.1],
            inliers: vec![true, false],
            k: [k(), k()],
        };
        // (a, c) shares a's point (30, 40)
        let ac = Correspondences {
            points: vec![[30.0, 40.0, 1.0, 2.0]],
            scores: vec![0.8],
            inliers: vec![true],
            k: [k(), Matrix3::new(700.0, 0.0, 320.0, 0.0, 700.0, 240.0, 0.0, 0.0, 1.0)],
        };
        let pairs = [
            DatabasePair { a: 1, b: 0, pose, correspondences: &ba, calibrated: true },
            DatabasePair { a: 0, b: 2, pose, correspondences: &ac, calibrated: false },
            DatabasePair { a: 0, b: 1, pose, correspondences: &ba, calibrated: true },
            DatabasePair { a: 2, b: 2, pose, correspondences: &ac, calibrated: false },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("database.db");
        let s = write_database(&path, &images, &pairs).unwrap();
        assert_eq!(
            s,
            DatabaseSummary {
                images: 3,
                calibrated_images: 2,
                pairs: 2,
                matches: 3,
                inliers: 2,
                repeated_pairs: 1,
                same_image_pairs: 1
            }
        );
        // only the database, no temporary file left
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let db = Connection::open(&path).unwrap();
        let kp: Vec<u8> = db
            .query_row("SELECT data FROM keypoints WHERE image_id = 1", [], |r| r.get(0))
            .unwrap();
        // a's keypoints: (30, 40), (31, 41) from (b, a), in COLMAP pixels; (a, c) reuses the first
        assert_eq!(read_f32(&kp), vec![30.5, 40.5, 31.5, 41.5]);
        let (pair_id, data): (i64, Vec<u8>) = db
            .query_row("SELECT pair_id, data FROM matches ORDER BY pair_id", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert_eq!(pair_id, MAX_IMAGE_ID + 2);
        // a's keypoint first: (a 0, b 0), (a 1, b 1)
        assert_eq!(read_u32(&data), vec![0, 0, 1, 1]);
        let ac_matches: Vec<u8> = db
            .query_row("SELECT data FROM matches WHERE pair_id = ?1", [MAX_IMAGE_ID + 3], |r| {
                r.get(0)
            })
            .unwrap();
        assert_eq!(read_u32(&ac_matches), vec![0, 0]);
        let (rows, config, q, t, e): (i64, i64, Vec<u8>, Vec<u8>, Vec<u8>) = db
            .query_row(
                "SELECT rows, config, qvec, tvec, E FROM two_view_geometries WHERE pair_id = ?1",
                [MAX_IMAGE_ID + 2],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)),
            )
            .unwrap();
        assert_eq!((rows, config), (1, CALIBRATED));
        // the stored pose is a -> b: the inverse of the given b -> a
        let inv = pose.inverse();
        let (q, t) = (read_f64(&q), read_f64(&t));
        for (x, y) in q.iter().zip(inv.q_wxyz()).chain(t.iter().zip(inv.t())) {
            assert!((x - y).abs() < 1e-12, "{q:?} {t:?} vs {inv:?}");
        }
        // E row-major = [t]x R of a -> b
        let e = read_f64(&e);
        let want = Vector3::from(inv.t()).cross_matrix() * inv.rotation_matrix();
        for r in 0..3 {
            for c in 0..3 {
                assert!((e[3 * r + c] - want[(r, c)]).abs() < 1e-12);
            }
        }
        let (model, params, prior): (i64, Vec<u8>, i64) = db
            .query_row(
                "SELECT model, params, prior_focal_length FROM cameras WHERE camera_id = 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!(
            (model, read_f64(&params), prior),
            (PINHOLE, vec![500.0, 510.0, 320.0, 240.0], 1)
        );
        let (model, params, prior): (i64, Vec<u8>, i64) = db
            .query_row(
                "SELECT model, params, prior_focal_length FROM cameras WHERE camera_id = 3",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!(
            (model, read_f64(&params), prior),
            (SIMPLE_RADIAL, vec![768.0, 320.0, 240.0, 0.0], 0)
        );
        let config: i64 = db
            .query_row(
                "SELECT config FROM two_view_geometries WHERE pair_id = ?1",
                [MAX_IMAGE_ID + 3],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(config, UNCALIBRATED);
        let frames: i64 =
            db.query_row("SELECT count(*) FROM frame_data", [], |r| r.get(0)).unwrap();
        assert_eq!(frames, 3);
    }

    #[test]
    fn refusals_name_the_image() {
        let pose = RelativePose::from_rt(&Matrix3::identity(), &Vector3::x()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.db");
        let mut skewed = k();
        skewed[(0, 1)] = 2.0;
        let err = write_database(&path, &[image("s.png", Some(skewed))], &[]).unwrap_err();
        assert!(err.to_string().contains("s.png"), "{err}");
        // a skew that moves no pixel by 0.01 px is dropped (DTU's calibrations have one)
        skewed[(0, 1)] = 0.0002;
        write_database(&path, &[image("s.png", Some(skewed))], &[]).unwrap();
        std::fs::remove_file(&path).unwrap();
        let outside = Correspondences {
            points: vec![[700.0, 20.0, 30.0, 40.0]],
            scores: vec![0.9],
            inliers: vec![true],
            k: [k(), k()],
        };
        let images = [image("a.png", None), image("b.png", None)];
        let pairs =
            [DatabasePair { a: 0, b: 1, pose, correspondences: &outside, calibrated: false }];
        let err = write_database(&path, &images, &pairs).unwrap_err();
        assert!(err.to_string().contains("outside a.png (640x480)"), "{err}");
        // nothing written
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
