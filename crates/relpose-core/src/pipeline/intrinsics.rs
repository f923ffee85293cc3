//! The intrinsics of a pair's images, resolved in one place for `relpose infer`, `relpose
//! eval` and the Python `Estimator`. Per image, the first of:
//!
//! 1. the pair list's `k_a` / `k_b` ([`IntrinsicsSource::PairList`]);
//! 2. K given for that image (`--intrinsics-a` / `--intrinsics-b`, Python `K_a` / `K_b`;
//!    [`IntrinsicsSource::Given`]);
//! 3. the intrinsics file's entry for it ([`IntrinsicsTable`], `--intrinsics-file`;
//!    [`IntrinsicsSource::File`]);
//! 4. `--intrinsics fx,fy,cx,cy`, for every image ([`IntrinsicsSource::Given`]);
//! 5. the focal length in the image's EXIF, principal point at the image centre
//!    ([`exif_intrinsics`], [`IntrinsicsSource::Exif`]).
//!
//! A pair whose two images both resolve gets the calibrated solver; the record names the
//! later of the two sources in the order `pair_list`, `given`, `file`, `exif`. Otherwise the shared-focal solver runs,
//! and where it fails the CNN alone ([`IntrinsicsSource::SharedFocal`],
//! [`IntrinsicsSource::None`]).
//!
//! Images are taken upright, their EXIF orientation applied ([`crate::orientation`]): every K
//! (given, from a file or a pair list, from EXIF) is for the image in that frame, and the sizes
//! below are its upright size.
//!
//! K stated for another image size (the pair list's `size_a` / `size_b`, the intrinsics
//! file's `width` / `height`) is rescaled when the stored image is a resize of it (the same
//! aspect ratio up to a pixel of rounding); any other size (a crop) is rejected with
//! [`IntrinsicsError::SizeMismatch`], since no K for the stored image follows from it.

mod from_exif;
mod table;

pub use from_exif::exif_intrinsics;
pub use table::IntrinsicsTable;

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use crate::camera::{
    CameraError, ImageSize, check_intrinsics, check_plausible_intrinsics, resized_intrinsics,
};
use crate::records::PairRecord;

/// Which intrinsics an estimate used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum IntrinsicsSource {
    /// The pair list's `k_a` / `k_b`.
    PairList,
    /// Given: for one image (`--intrinsics-a/-b`, Python `K_a`/`K_b`) or every image
    /// (`--intrinsics fx,fy,cx,cy`).
    Given,
    /// The intrinsics file (`--intrinsics-file`).
    File,
    /// The focal length in the image's EXIF (principal point at the image centre).
    Exif,
    /// Unknown: the shared-focal solver estimated the focal length (principal points at the
    /// image centres).
    SharedFocal,
    /// Unknown, and the shared focal length not determined by the matches (the optical axes
    /// nearly meet or are parallel): an assumed focal length
    /// ([`super::config::TwoStageOptions::prior_focal`] times the long side), principal
    /// points at the image centres.
    PriorFocal,
    /// Unknown and not determined by the matches: of the focal lengths
    /// [`super::config::FOCAL_HYPOTHESES`], the one whose pose's rotation is nearest the
    /// CNN's (two-stage).
    CnnFocal,
    /// None: the CNN alone.
    None,
}

impl IntrinsicsSource {
    /// `pair_list`, `given`, `file`, `exif`, `shared_focal`, `prior_focal`, `cnn_focal` or `none`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PairList => "pair_list",
            Self::Given => "given",
            Self::File => "file",
            Self::Exif => "exif",
            Self::SharedFocal => "shared_focal",
            Self::PriorFocal => "prior_focal",
            Self::CnnFocal => "cnn_focal",
            Self::None => "none",
        }
    }

    /// Every value, in [`Self::name`] order.
    pub const ALL: [Self; 8] = [
        Self::PairList,
        Self::Given,
        Self::File,
        Self::Exif,
        Self::SharedFocal,
        Self::PriorFocal,
        Self::CnnFocal,
        Self::None,
    ];

    /// The source a record names (its `intrinsics` field), if it names one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Whether the pose was solved without intrinsics: the focal length estimated from the
    /// matches, chosen by the CNN's rotation or assumed.
    pub fn is_focal_estimated(&self) -> bool {
        matches!(self, Self::SharedFocal | Self::PriorFocal | Self::CnnFocal)
    }
}

/// The pixel intrinsics of both images of a pair, if known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairIntrinsics {
    /// K of the first image.
    pub k_a: Matrix3<f64>,
    /// K of the second image.
    pub k_b: Matrix3<f64>,
    /// Where they came from (of the two images' sources, the later in [`IntrinsicsSource`]'s
    /// order).
    pub source: IntrinsicsSource,
}

/// Why intrinsics could not be resolved or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IntrinsicsError {
    /// K was stated for an image size that the stored image is not a resize of.
    #[error(
        "{image}: its intrinsics are for a {given} image but the image is {stored}, which is \
         not a resize of it (another aspect ratio: a crop, or K for the image as stored while \
         its EXIF orientation turns it?); give K for the image upright, as displayed"
    )]
    SizeMismatch {
        /// The image.
        image: String,
        /// The size K was stated for.
        given: ImageSize,
        /// The stored image's size.
        stored: ImageSize,
    },
    /// K is not a valid intrinsic matrix.
    #[error("{image}: {source}")]
    Invalid {
        /// The image (and where its K came from).
        image: String,
        /// What is wrong.
        #[source]
        source: CameraError,
    },
    /// The intrinsics file could not be read.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The intrinsics file names none of the run's images.
    #[error(
        "{}: none of its {entries} entries names an image of this run (its first is {entry:?}, \
         the run's first image {image:?}); an entry's image must be the path as the pair list \
         or command line writes it, or the file name alone",
        .path.display()
    )]
    Unused {
        /// The file.
        path: PathBuf,
        /// How many entries it has.
        entries: usize,
        /// Its first entry (in name order).
        entry: String,
        /// The run's first image.
        image: String,
    },
    /// An entry of the intrinsics file is malformed.
    #[error("{}: {location}: {message}", .path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// `line N` (CSV) or `entry N` (JSON), 1-based.
        location: String,
        /// What is wrong.
        message: String,
    },
}

/// `fx, fy, cx, cy` as a 3x3 K.
pub fn k_from_params([fx, fy, cx, cy]: [f64; 4]) -> Matrix3<f64> {
    Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
}

/// How intrinsics are resolved for a run (beyond the pair list).
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicsOptions {
    /// `fx, fy, cx, cy` of every image (`--intrinsics`).
    pub every: Option<[f64; 4]>,
    /// Per-image intrinsics (`--intrinsics-file`).
    pub table: IntrinsicsTable,
    /// Whether to read the EXIF focal length of images without other intrinsics.
    pub exif: bool,
}

impl Default for IntrinsicsOptions {
    fn default() -> Self {
        Self { every: None, table: IntrinsicsTable::default(), exif: true }
    }
}

/// One image of a pair, as the resolution sees it.
#[derive(Debug, Clone, Copy)]
pub struct ImageRef<'a> {
    /// Its path as the pair list writes it (the key of the intrinsics file).
    pub name: &'a str,
    /// The file, for its EXIF (`None` for an image in memory).
    pub path: Option<&'a Path>,
    /// The stored image's size.
    pub size: ImageSize,
    /// K given for this image (`--intrinsics-a/-b`, Python `K_a`/`K_b`), for the stored size.
    pub k: Option<Matrix3<f64>>,
}

/// Whether `to` is `from` resized: the same aspect ratio up to a pixel of rounding.
fn is_resize(from: ImageSize, to: ImageSize) -> bool {
    let (fw, fh, tw, th) =
        (f64::from(from.width), f64::from(from.height), f64::from(to.width), f64::from(to.height));
    (fw * th / fh - tw).abs() <= 1.0 || (fh * tw / fw - th).abs() <= 1.0
}

/// `k`, stated for an image of `given` size, for the stored image of `stored` size.
fn for_stored(
    k: &Matrix3<f64>,
    given: Option<ImageSize>,
    stored: ImageSize,
    image: &str,
) -> Result<Matrix3<f64>, IntrinsicsError> {
    match given {
        None => Ok(*k),
        Some(g) if g == stored => Ok(*k),
        Some(g) if is_resize(g, stored) => Ok(resized_intrinsics(k, g, stored)),
        Some(g) => Err(IntrinsicsError::SizeMismatch { image: image.to_owned(), given: g, stored }),
    }
}

/// The intrinsics of one image and where they came from; `pair_k`/`pair_size` are the pair
/// list's for this side. Whatever the source, K must be plausible for the stored image
/// ([`check_plausible_intrinsics`]): a K that is not is an error naming its source, never
/// dropped.
fn resolve_image(
    image: &ImageRef<'_>,
    pair_k: Option<[f64; 9]>,
    pair_size: Option<[u32; 2]>,
    options: &IntrinsicsOptions,
) -> Result<Option<(Matrix3<f64>, IntrinsicsSource)>, IntrinsicsError> {
    let invalid = |what: &str, source| IntrinsicsError::Invalid {
        image: format!("{} ({what})", image.name),
        source,
    };
    let (k, source, what) = if let Some(k) = pair_k {
        let k = Matrix3::from_row_slice(&k);
        check_intrinsics(&k).map_err(|e| invalid("the pair list's K", e))?;
        let size = pair_size.map(|[w, h]| ImageSize::new(w, h));
        (
            for_stored(&k, size, image.size, image.name)?,
            IntrinsicsSource::PairList,
            "the pair list's K",
        )
    } else if let Some(k) = image.k {
        (k, IntrinsicsSource::Given, "given K")
    } else if let Some((k, size)) = options.table.get(image.name) {
        check_intrinsics(k).map_err(|e| invalid("the intrinsics file", e))?;
        (
            for_stored(k, *size, image.size, image.name)?,
            IntrinsicsSource::File,
            "the intrinsics file",
        )
    } else if let Some(p) = options.every {
        (k_from_params(p), IntrinsicsSource::Given, "--intrinsics")
    } else if options.exif
        && let Some(k) = image.path.and_then(|p| exif_intrinsics(p, image.size))
    {
        (k, IntrinsicsSource::Exif, "its EXIF focal length; --no-exif or exif=False ignores EXIF")
    } else {
        return Ok(None);
    };
    check_plausible_intrinsics(&k, image.size).map_err(|e| invalid(what, e))?;
    Ok(Some((k, source)))
}

/// The intrinsics of `pair`'s images `a` and `b` (module docs: the order), or `None` when
/// either image has none (the shared-focal solver's case).
pub fn resolve_pair_intrinsics(
    pair: &PairRecord,
    a: &ImageRef<'_>,
    b: &ImageRef<'_>,
    options: &IntrinsicsOptions,
) -> Result<Option<PairIntrinsics>, IntrinsicsError> {
    let ka = resolve_image(a, pair.k_a, pair.size_a, options)?;
    let kb = resolve_image(b, pair.k_b, pair.size_b, options)?;
    Ok(match (ka, kb) {
        (Some((k_a, sa)), Some((k_b, sb))) => Some(PairIntrinsics { k_a, k_b, source: sa.max(sb) }),
        _ => None,
    })
}

#[cfg(test)]
mod tests;
