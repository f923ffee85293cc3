//! Candidate pairs without poses: image retrieval by a global descriptor from the Siamese
//! model's encoder (`relpose pairs --images DIR --retrieval K`).
//!
//! Each image is encoded once ([`Model::encode`]); its descriptor is the encoder's embedding
//! (for the default model a 64 x 15 x 15 feature map), flattened and L2-normalised, so that
//! the similarity of two images is the cosine of their embeddings; it needs no knowledge of the
//! embedding's shape, and on the shared real sets it recalls as many overlapping pairs as mean
//! or GeM pooling of the map (within a few points either way: benches/README.md
//! "Retrieval"). For every image the `K` most
//! similar others are found, exactly (all pairs, parallel) up to
//! [`RetrievalOptions::exact_max`] images and otherwise with an HNSW index (the
//! `instant-distance` crate) over a seeded random projection of the descriptors, whose
//! candidates are re-ranked by the exact similarity. The candidate pairs are the union of the
//! images' lists, each unordered pair once.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::model::{Model, ModelError};
use crate::preprocess::PreprocessError;
use crate::records::PairRecord;
use crate::rng::Rng;

/// Why candidate pairs could not be found.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RetrievalError {
    /// The model failed on an image batch.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An image could not be read or prepared.
    #[error(transparent)]
    Image(#[from] PreprocessError),
    /// The images folder could not be listed.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Fewer than two images.
    #[error("{what}: {count} images, retrieval needs at least 2")]
    TooFewImages {
        /// The folder or list.
        what: String,
        /// How many there are.
        count: usize,
    },
    /// A dataset view has no image to describe.
    #[error("{scene}: view {view} has no image")]
    NoImage {
        /// The scene.
        scene: String,
        /// The view id.
        view: String,
    },
    /// `K` is zero.
    #[error("K must be at least 1")]
    ZeroK,
    /// An image path is not UTF-8, which a pair list (text) cannot name exactly.
    #[error(
        "{}: the path is not UTF-8, and a pair list stores paths as text (rename the file)",
        .path.display()
    )]
    NotUtf8 {
        /// The path.
        path: PathBuf,
    },
    /// The same image is named twice.
    #[error("{}: the image is named twice", .path.display())]
    Duplicate {
        /// The path.
        path: PathBuf,
    },
    /// An image's embedding is all zeros or not finite, so it has no direction to compare.
    #[error("{}: the encoder's embedding is {what}, no descriptor", .image.display())]
    NoDescriptor {
        /// The image.
        image: PathBuf,
        /// `all zeros`, `not finite` or `missing` (the model gave fewer embeddings than images).
        what: &'static str,
    },
    /// Two images gave descriptors of different lengths (a `dynamic` model on images of
    /// different sizes).
    #[error("{}: descriptor of {got} values, the first image's has {expected}", .image.display())]
    DescriptorLength {
        /// The image.
        image: PathBuf,
        /// The first image's length.
        expected: usize,
        /// This image's.
        got: usize,
    },
}

/// The image file extensions [`list_images`] takes.
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// The image files directly in `dir` (by extension, case-insensitive), sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, RetrievalError> {
    let io = |source| RetrievalError::Io { path: dir.to_path_buf(), source };
    let mut images = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if path.is_file() && ext.is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.as_str())) {
            images.push(path);
        }
    }
    images.sort();
    Ok(images)
}

/// A global image descriptor: unit length.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor(pub Vec<f32>);

impl Descriptor {
    /// The descriptor of an embedding: flattened and L2-normalised. `None` for an all-zero or
    /// non-finite embedding.
    pub fn from_embedding(embedding: &[f32]) -> Result<Self, &'static str> {
        if embedding.iter().any(|v| !v.is_finite()) {
            return Err("not finite");
        }
        let norm = embedding.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>().sqrt();
        if !(norm > 0.0) {
            return Err("all zeros");
        }
        Ok(Self(embedding.iter().map(|&v| (f64::from(v) / norm) as f32).collect()))
    }

    /// The cosine similarity of two descriptors (their dot product).
    pub fn similarity(&self, other: &Self) -> f32 {
        dot(&self.0, &other.0)
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums, so that the loop vectorises.
    let mut acc = [0.0f32; 8];
    let chunks = a.len() / 8 * 8;
    for (ca, cb) in a[..chunks].chunks_exact(8).zip(b[..chunks].chunks_exact(8)) {
        for ((s, x), y) in acc.iter_mut().zip(ca).zip(cb) {
            *s += x * y;
        }
    }
    let tail: f32 = a[chunks..].iter().zip(&b[chunks..]).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// One image described: its descriptor and size.
#[derive(Debug, Clone)]
pub struct Described {
    /// The descriptor.
    pub descriptor: Descriptor,
    /// The image's size [w, h].
    pub size: [u32; 2],
}

/// Describes images with `model`'s encoder, each once, in batches of the model's batch size
/// (images decoded and prepared in parallel). The first image that cannot be read or described
/// is an error.
pub fn describe(model: &Model, images: &[PathBuf]) -> Result<Vec<Described>, RetrievalError> {
    describe_each(model, images)?.into_iter().collect()
}

/// [`describe`], with an image that cannot be read, prepared or described as its own error in
/// its place (the model failing on a batch, or descriptors of different lengths, end it all).
pub fn describe_each(
    model: &Model,
    images: &[PathBuf],
) -> Result<Vec<Result<Described, RetrievalError>>, RetrievalError> {
    let mut out: Vec<Result<Described, RetrievalError>> = Vec::with_capacity(images.len());
    let mut length = None;
    for chunk in images.chunks(model.batch_size().max(1)) {
        let prepared: Vec<Result<_, PreprocessError>> = chunk
            .par_iter()
            .map(|path| {
                let image = crate::preprocess::load_rgb(path)?;
                let size = [image.width(), image.height()];
                Ok((model.prepare(&image)?, size))
            })
            .collect();
        let refs: Vec<_> =
            prepared.iter().filter_map(|p| p.as_ref().ok()).map(|(p, _)| p).collect();
        let mut embeddings = model.encode(&refs)?.into_iter();
        for (prepared, path) in prepared.into_iter().zip(chunk) {
            let (_, size) = match prepared {
                Ok(p) => p,
                Err(e) => {
                    out.push(Err(e.into()));
                    continue;
                }
            };
            let Some(embedding) = embeddings.next() else {
                return Err(RetrievalError::NoDescriptor { image: path.clone(), what: "missing" });
            };
            let described = Descriptor::from_embedding(embedding.values())
                .map_err(|what| RetrievalError::NoDescriptor { image: path.clone(), what })
                .map(|descriptor| Described { descriptor, size });
            if let Ok(d) = &described {
                let expected = *length.get_or_insert(d.descriptor.0.len());
                if expected != d.descriptor.0.len() {
                    return Err(RetrievalError::DescriptorLength {
                        image: path.clone(),
                        expected,
                        got: d.descriptor.0.len(),
                    });
                }
            }
            out.push(described);
        }
    }
    Ok(out)
}

/// How the neighbours are searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetrievalOptions {
    /// Neighbours per image.
    pub k: usize,
    /// Up to this many images the search is exact (all pairs); above, approximate (HNSW).
    pub exact_max: usize,
    /// Dimensions of the random projection the HNSW index is built on.
    pub index_dims: usize,
    /// Seed of the projection and the index.
    pub seed: u64,
    /// An image that cannot be read or described is left out (and listed) instead of ending
    /// the search.
    pub keep_going: bool,
}

/// The default [`RetrievalOptions::exact_max`].
pub const DEFAULT_EXACT_MAX: usize = 2000;

impl RetrievalOptions {
    /// `k` neighbours per image, exact up to [`DEFAULT_EXACT_MAX`] images, a 512-dimensional
    /// index above, seed 0.
    pub fn new(k: usize) -> Self {
        Self { k, exact_max: DEFAULT_EXACT_MAX, index_dims: 512, seed: 0, keep_going: false }
    }

    /// With another exact/approximate threshold.
    pub fn with_exact_max(self, exact_max: usize) -> Self {
        Self { exact_max, ..self }
    }

    /// With another seed.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }

    /// Leaving out images that cannot be read or described.
    pub fn with_keep_going(self, keep_going: bool) -> Self {
        Self { keep_going, ..self }
    }
}

/// A neighbour of an image: its index and similarity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the other image.
    pub index: usize,
    /// Cosine similarity of the descriptors.
    pub similarity: f32,
}

/// Best first, ties by index (so that the order is deterministic).
fn sort_neighbours(n: &mut [Neighbour]) {
    n.sort_by(|a, b| b.similarity.total_cmp(&a.similarity).then(a.index.cmp(&b.index)));
}

/// For every descriptor, its `k` most similar others, best first: exact up to
/// `options.exact_max` descriptors, else approximate.
pub fn neighbours(
    descriptors: &[Descriptor],
    options: &RetrievalOptions,
) -> Result<Vec<Vec<Neighbour>>, RetrievalError> {
    if options.k == 0 {
        return Err(RetrievalError::ZeroK);
    }
    if descriptors.len() <= options.exact_max {
        Ok(exact_neighbours(descriptors, options.k))
    } else {
        Ok(approximate_neighbours(descriptors, options))
    }
}

/// Exact top-k by all pairs.
pub fn exact_neighbours(descriptors: &[Descriptor], k: usize) -> Vec<Vec<Neighbour>> {
    (0..descriptors.len())
        .into_par_iter()
        .map(|i| {
            let mut all: Vec<Neighbour> = descriptors
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(j, d)| Neighbour { index: j, similarity: descriptors[i].similarity(d) })
                .collect();
            sort_neighbours(&mut all);
            all.truncate(k);
            all
        })
        .collect()
}

/// A projected descriptor in the HNSW index (distance 1 - cosine).
#[derive(Clone)]
struct Projected(Vec<f32>);

impl instant_distance::Point for Projected {
    fn distance(&self, other: &Self) -> f32 {
        (1.0 - dot(&self.0, &other.0)).max(0.0)
    }
}

/// A seeded random +-1 projection to `dims` dimensions, re-normalised (cosines are kept in
/// expectation).
fn project(descriptors: &[Descriptor], dims: usize, seed: u64) -> Vec<Projected> {
    let d = descriptors.first().map_or(0, |x| x.0.len());
    let dims = dims.clamp(1, d.max(1));
    let mut rng = Rng::new(seed, 0x7265_7472);
    // Row r of the projection: `dims` signs packed per input dimension.
    let signs: Vec<f32> =
        (0..d * dims).map(|_| if rng.next_u64() & 1 == 0 { 1.0 } else { -1.0 }).collect();
    descriptors
        .par_iter()
        .map(|x| {
            let mut y = vec![0.0f32; dims];
            for (xi, row) in x.0.iter().zip(signs.chunks_exact(dims)) {
                for (yj, s) in y.iter_mut().zip(row) {
                    *yj += xi * s;
                }
            }
            let norm = y.iter().map(|v| v * v).sum::<f32>().sqrt();
            if norm > 0.0 {
                y.iter_mut().for_each(|v| *v /= norm);
            }
            Projected(y)
        })
        .collect()
}

/// Approximate top-k: HNSW over the projected descriptors, `4 k` (at least 32) candidates per
/// image re-ranked by the exact similarity.
pub fn approximate_neighbours(
    descriptors: &[Descriptor],
    options: &RetrievalOptions,
) -> Vec<Vec<Neighbour>> {
    let points = project(descriptors, options.index_dims, options.seed);
    let candidates = (4 * options.k).max(32);
    let map = instant_distance::Builder::default()
        .ef_search(candidates + 1)
        .seed(options.seed)
        .build(points.clone(), (0..descriptors.len()).collect::<Vec<usize>>());
    points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let mut search = instant_distance::Search::default();
            let mut found: Vec<Neighbour> = map
                .search(p, &mut search)
                .map(|item| *item.value)
                .filter(|&j| j != i)
                .take(candidates)
                .map(|j| Neighbour {
                    index: j,
                    similarity: descriptors[i].similarity(&descriptors[j]),
                })
                .collect();
            sort_neighbours(&mut found);
            found.truncate(options.k);
            found
        })
        .collect()
}

/// The candidate pairs of neighbour lists: each unordered pair `(a, b)`, `a < b`, once, with
/// the similarity; sorted by `a`, then `b`.
pub fn candidate_pairs(neighbours: &[Vec<Neighbour>]) -> Vec<(usize, usize, f32)> {
    let mut pairs: Vec<(usize, usize, f32)> = neighbours
        .iter()
        .enumerate()
        .flat_map(|(i, list)| {
            list.iter().map(move |n| (i.min(n.index), i.max(n.index), n.similarity))
        })
        .filter(|(a, b, _)| a != b)
        .collect();
    pairs.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.cmp(&y.1)));
    pairs.dedup_by(|x, y| x.0 == y.0 && x.1 == y.1);
    pairs
}

/// An image of a retrieval set: what the pair list says about it.
#[derive(Debug, Clone, PartialEq)]
pub struct RetrievalImage {
    /// The image file.
    pub path: PathBuf,
    /// Its id in the list (the file stem for a folder, the view id for a dataset).
    pub id: String,
    /// Intrinsics (row-major) for an image of `size`, where known.
    pub k: Option<[f64; 9]>,
    /// The size `k` is for, where known (else the image's size).
    pub size: Option<[u32; 2]>,
}

impl RetrievalImage {
    /// The images of a folder or a list of paths, without intrinsics. The id is the file stem,
    /// or the file name where two images share a stem (`a.png`, `a.jpg`), or the whole path
    /// where they share a name. A path that is not UTF-8 (a pair list could not name it
    /// exactly) or is given twice is an error.
    pub fn from_paths(paths: Vec<PathBuf>) -> Result<Vec<Self>, RetrievalError> {
        let mut seen = std::collections::HashSet::with_capacity(paths.len());
        for path in &paths {
            if path.to_str().is_none() {
                return Err(RetrievalError::NotUtf8 { path: path.clone() });
            }
            if !seen.insert(path.as_path()) {
                return Err(RetrievalError::Duplicate { path: path.clone() });
            }
        }
        let part = |p: &Path, stem: bool| {
            let part = if stem { p.file_stem() } else { p.file_name() };
            part.and_then(|s| s.to_str()).unwrap_or_default().to_owned()
        };
        let mut stems: std::collections::HashMap<String, usize> = Default::default();
        let mut names: std::collections::HashMap<String, usize> = Default::default();
        for p in &paths {
            *stems.entry(part(p, true)).or_default() += 1;
            *names.entry(part(p, false)).or_default() += 1;
        }
        Ok(paths
            .into_iter()
            .map(|path| {
                let id = if stems[&part(&path, true)] == 1 {
                    part(&path, true)
                } else if names[&part(&path, false)] == 1 {
                    part(&path, false)
                } else {
                    path.to_str().unwrap_or_default().to_owned()
                };
                Self { path, id, k: None, size: None }
            })
            .collect())
    }
}

impl RetrievalImage {
    /// The images of a dataset's views, with the views' ids and intrinsics. A view without an
    /// image is an error.
    pub fn from_scene(scene: &crate::datasets::Scene) -> Result<Vec<Self>, RetrievalError> {
        scene
            .views
            .iter()
            .map(|v| match &v.image {
                Some(path) => Ok(Self {
                    path: path.clone(),
                    id: v.id.clone(),
                    k: Some(crate::pairs::row_major(&v.camera.k)),
                    size: Some([v.image_size.width, v.image_size.height]),
                }),
                None => {
                    Err(RetrievalError::NoImage { scene: scene.name.clone(), view: v.id.clone() })
                }
            })
            .collect()
    }
}

/// Candidate pairs of a set of images, and the images left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Retrieved {
    /// The pair list (indices into the images given).
    pub pairs: Vec<PairRecord>,
    /// The images that could not be read or described, with why (only with
    /// [`RetrievalOptions::keep_going`]).
    pub skipped: Vec<(PathBuf, String)>,
}

impl Retrieved {
    /// One sentence on the images left out, or `None`.
    pub fn skipped_note(&self, total: usize) -> Option<String> {
        let (_, why) = self.skipped.first()?;
        Some(format!(
            "{} of {total} images could not be read or described and were left out (first: {why})",
            self.skipped.len(),
        ))
    }
}

/// The candidate pairs of a set of images, as a pair list without ground truth: for every
/// image its `options.k` most similar others by [`describe`], each unordered pair once
/// (sorted by the first image, then the second); intrinsics only where `images` give them.
/// Paths must be UTF-8 (as [`RetrievalImage::from_paths`] makes them).
pub fn retrieve_pairs(
    model: &Model,
    scene: &str,
    images: &[RetrievalImage],
    options: &RetrievalOptions,
) -> Result<Retrieved, RetrievalError> {
    if options.k == 0 {
        return Err(RetrievalError::ZeroK);
    }
    if images.len() < 2 {
        return Err(RetrievalError::TooFewImages { what: scene.to_owned(), count: images.len() });
    }
    let text = |p: &Path| {
        p.to_str()
            .map(str::to_owned)
            .ok_or_else(|| RetrievalError::NotUtf8 { path: p.to_path_buf() })
    };
    let paths: Vec<PathBuf> = images.iter().map(|i| i.path.clone()).collect();
    let mut skipped = Vec::new();
    let mut kept = Vec::with_capacity(images.len());
    for (i, described) in describe_each(model, &paths)?.into_iter().enumerate() {
        match described {
            Ok(d) => kept.push((i, d)),
            Err(e) if options.keep_going => skipped.push((paths[i].clone(), e.to_string())),
            Err(e) => return Err(e),
        }
    }
    if kept.len() < 2 {
        return Err(RetrievalError::TooFewImages {
            what: format!("{scene} (readable images)"),
            count: kept.len(),
        });
    }
    let descriptors: Vec<Descriptor> = kept.iter().map(|(_, d)| d.descriptor.clone()).collect();
    let lists = neighbours(&descriptors, options)?;
    let pairs = candidate_pairs(&lists)
        .into_iter()
        .map(|(a, b, _)| {
            let ((a, da), (b, db)) = (&kept[a], &kept[b]);
            let (ia, ib) = (&images[*a], &images[*b]);
            Ok(PairRecord {
                scene: Some(scene.to_owned()),
                index_a: Some(*a),
                index_b: Some(*b),
                id_a: Some(ia.id.clone()),
                id_b: Some(ib.id.clone()),
                image_a: Some(text(&ia.path)?),
                image_b: Some(text(&ib.path)?),
                size_a: Some(ia.size.unwrap_or(da.size)),
                size_b: Some(ib.size.unwrap_or(db.size)),
                k_a: ia.k,
                k_b: ib.k,
                ..PairRecord::default()
            })
        })
        .collect::<Result<_, RetrievalError>>()?;
    Ok(Retrieved { pairs, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(v: &[f32]) -> Descriptor {
        Descriptor::from_embedding(v).unwrap()
    }

    #[test]
    fn descriptor_is_unit_and_refuses_zero_and_nan() {
        let x = d(&[3.0, 4.0]);
        assert!((x.0[0] - 0.6).abs() < 1e-6 && (x.0[1] - 0.8).abs() < 1e-6);
        assert_eq!(Descriptor::from_embedding(&[0.0, 0.0]), Err("all zeros"));
        assert_eq!(Descriptor::from_embedding(&[1.0, f32::NAN]), Err("not finite"));
    }

    #[test]
    fn ids_are_unique_and_paths_text() {
        let paths = ["/x/a.png", "/x/a.jpg", "/x/b.png", "/y/b.png", "/x/c.ppm"].map(PathBuf::from);
        let ids: Vec<String> =
            RetrievalImage::from_paths(paths.to_vec()).unwrap().into_iter().map(|i| i.id).collect();
        assert_eq!(ids, ["a.png", "a.jpg", "/x/b.png", "/y/b.png", "c"]);
        let twice = vec![PathBuf::from("/x/a.png"), PathBuf::from("/x/a.png")];
        let msg = RetrievalImage::from_paths(twice).unwrap_err().to_string();
        assert!(msg.contains("named twice"), "{msg}");
        #[cfg(unix)]
        {
            use std::os::unix::ffi::OsStrExt;
            let bad = |b: &[u8]| PathBuf::from(std::ffi::OsStr::from_bytes(b));
            let msg = RetrievalImage::from_paths(vec![bad(b"/x/\xff.png"), bad(b"/x/\xfe.png")])
                .unwrap_err()
                .to_string();
            assert!(msg.contains("not UTF-8"), "{msg}");
        }
    }

    #[test]
    fn exact_neighbours_rank_by_cosine_and_skip_self() {
        let ds = [d(&[1.0, 0.0]), d(&[0.9, 0.1]), d(&[0.0, 1.0]), d(&[0.5, 0.5])];
        let n = exact_neighbours(&ds, 2);
        assert_eq!(n[0].iter().map(|x| x.index).collect::<Vec<_>>(), vec![1, 3]);
        assert_eq!(n[2].iter().map(|x| x.index).collect::<Vec<_>>(), vec![3, 1]);
        assert!(n.iter().enumerate().all(|(i, l)| l.iter().all(|x| x.index != i)));
        let pairs = candidate_pairs(&n);
        let ab: Vec<(usize, usize)> = pairs.iter().map(|p| (p.0, p.1)).collect();
        assert_eq!(ab, vec![(0, 1), (0, 3), (1, 2), (1, 3), (2, 3)]);
        assert!(matches!(neighbours(&ds, &RetrievalOptions::new(0)), Err(RetrievalError::ZeroK)));
    }

    #[test]
    fn approximate_index_agrees_with_exact_on_clustered_points() {
        // 300 points in 30 tight clusters of 10 in 64 dimensions: every point's 5 nearest are
        // in its cluster, which the index must find.
        let mut rng = Rng::new(7, 1);
        let centres: Vec<Vec<f32>> =
            (0..30).map(|_| (0..64).map(|_| rng.range(-1.0, 1.0) as f32).collect()).collect();
        let ds: Vec<Descriptor> = (0..300)
            .map(|i| {
                let c = &centres[i / 10];
                d(&c.iter().map(|v| v + 0.05 * rng.range(-1.0, 1.0) as f32).collect::<Vec<_>>())
            })
            .collect();
        let options =
            RetrievalOptions { k: 5, exact_max: 0, index_dims: 32, seed: 3, keep_going: false };
        let approx = neighbours(&ds, &options).unwrap();
        let exact = exact_neighbours(&ds, 5);
        let mut same = 0;
        for (a, e) in approx.iter().zip(&exact) {
            assert_eq!(a.len(), 5);
            same += a.iter().filter(|x| e.iter().any(|y| y.index == x.index)).count();
        }
        assert!(same as f64 / 1500.0 > 0.95, "approximate recall {}", same as f64 / 1500.0);
    }
}
