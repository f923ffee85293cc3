//! A pair list to a COLMAP database in one call (`relpose export-colmap --out database.db`,
//! Python's `Estimator.export_colmap`): the images located and named under COLMAP's image
//! folder, the list estimated by the [`Estimator`] keeping every pair's matches, each image's
//! upright size read, then [`super::from_estimates`] and [`super::write_database`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{DatabaseSummary, EstimatedPair, from_estimates, write_database};
use crate::orientation::Orientation;
use crate::pipeline::estimator::Estimator;
use crate::pipeline::{EstimateError, PairListOptions, PairListRun, resolve_image};
use crate::preprocess::read_header;
use crate::records::{PairRecord, hloc};
use crate::source::Progress;

/// Why a pair list could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A pair of the list names no image.
    #[error("pair {pair} of the list has no image path")]
    NoImagePath {
        /// 1-based position in the list.
        pair: usize,
    },
    /// An image path could not be made absolute.
    #[error("resolving {path}: {source}")]
    Resolve {
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// No image root was given and the images share no folder.
    #[error("the images have no common folder; give the image root (--image-root)")]
    NoCommonFolder,
    /// An image lies outside the image root.
    #[error("image {image} is not under the image folder {root} (--image-root)")]
    NotUnderRoot {
        /// The image.
        image: PathBuf,
        /// The root.
        root: PathBuf,
    },
    /// An image's header could not be read (without `keep_going`).
    #[error(transparent)]
    Image(#[from] crate::preprocess::PreprocessError),
    /// The estimation failed.
    #[error(transparent)]
    Estimate(#[from] Box<EstimateError>),
    /// The database could not be written.
    #[error(transparent)]
    Database(#[from] super::DatabaseError),
}

/// What [`export_pairs`] did.
#[derive(Debug)]
pub struct Exported {
    /// What the database holds.
    pub summary: DatabaseSummary,
    /// The estimation of the list (its records, failures and timings).
    pub run: PairListRun,
    /// The folder the images are named relative to.
    pub image_root: PathBuf,
    /// Images stored with an EXIF orientation: the database holds their upright frame.
    pub turned: Vec<PathBuf>,
}

/// The name of `image` (an absolute path) under `root`, as spelt or, failing that, with the
/// links of both resolved.
fn name_under(image: &Path, root: &Path) -> Result<String, ExportError> {
    let under = |image: &Path, root: &Path| {
        image
            .strip_prefix(root)
            .ok()
            .filter(|rel| !rel.as_os_str().is_empty())
            .map(|rel| rel.to_string_lossy().into_owned())
    };
    let resolved = || under(&image.canonicalize().ok()?, &root.canonicalize().ok()?);
    under(image, root).or_else(resolved).ok_or_else(|| ExportError::NotUnderRoot {
        image: image.to_path_buf(),
        root: root.to_path_buf(),
    })
}

fn absolute(path: &Path) -> Result<PathBuf, ExportError> {
    std::path::absolute(path).map_err(|source| ExportError::Resolve { path: path.into(), source })
}

/// Estimates `pairs` with `estimator` (relative image paths under `options.images_dir`;
/// `options.keep_going` as for any pair list) and writes the COLMAP database `out`, its
/// images named relative to `image_root` (default: the deepest folder holding them all).
/// Everything that can be checked is checked before the estimation.
pub fn export_pairs(
    estimator: &Estimator,
    pairs: &[PairRecord],
    options: &PairListOptions,
    image_root: Option<&Path>,
    out: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Exported, ExportError> {
    let mut located = Vec::with_capacity(pairs.len());
    for (i, p) in pairs.iter().enumerate() {
        let (Some(a), Some(b)) = (&p.image_a, &p.image_b) else {
            return Err(ExportError::NoImagePath { pair: i + 1 });
        };
        let at = |name: &str| absolute(&resolve_image(&options.images_dir, name));
        located.push([at(a)?, at(b)?]);
    }
    let image_root = match image_root {
        Some(r) => absolute(r)?,
        None => {
            let listed: Vec<PairRecord> = located
                .iter()
                .map(|[a, b]| PairRecord {
                    image_a: Some(a.display().to_string()),
                    image_b: Some(b.display().to_string()),
                    ..PairRecord::default()
                })
                .collect();
            hloc::common_folder(&listed).ok_or(ExportError::NoCommonFolder)?
        }
    };
    let names: Vec<[String; 2]> = located
        .iter()
        .map(|[a, b]| Ok([name_under(a, &image_root)?, name_under(b, &image_root)?]))
        .collect::<Result<_, ExportError>>()?;

    // the upright size of every image (an unreadable one is an error before any estimation,
    // or under keep_going leaves its pairs out)
    let mut sizes = HashMap::new();
    let mut turned = Vec::new();
    for path in located.iter().flatten() {
        if sizes.contains_key(path) {
            continue;
        }
        let size = match read_header(path) {
            Ok(h) => {
                if h.orientation != Orientation::NoTransforms {
                    turned.push(path.clone());
                }
                Some(h.upright_size())
            }
            Err(_) if options.control.keep_going => None,
            Err(e) => return Err(e.into()),
        };
        sizes.insert(path.clone(), size);
    }

    let run = estimator.run_pair_list_with_matches(pairs, options, progress).map_err(Box::new)?;
    let mut estimated = Vec::with_capacity(pairs.len());
    for (i, (paths, record)) in located.iter().zip(&run.records).enumerate() {
        let size = |p: &PathBuf| sizes.get(p).copied().flatten();
        let (Some(sa), Some(sb)) = (size(&paths[0]), size(&paths[1])) else { continue };
        estimated.push(EstimatedPair {
            names: [names[i][0].as_str(), names[i][1].as_str()],
            sizes: [sa, sb],
            record,
            correspondences: run.correspondences.get(i).and_then(Option::as_ref),
        });
    }
    let (images, db_pairs) = from_estimates(&estimated)?;
    let summary = write_database(out, &images, &db_pairs)?;
    Ok(Exported { summary, run, image_root, turned })
}
