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

use std::collections::HashMap;
use std::io::Read as _;
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use serde::Deserialize;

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
    /// ([`super::method::TwoStageOptions::prior_focal`] times the long side), principal
    /// points at the image centres.
    PriorFocal,
    /// Unknown and not determined by the matches: of the focal lengths
    /// [`super::method::FOCAL_HYPOTHESES`], the one whose pose's rotation is nearest the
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

/// One entry of an intrinsics file (docs/FORMATS.md).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    image: String,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    width: Option<u32>,
    #[serde(default)]
    height: Option<u32>,
}

/// Per-image intrinsics (an intrinsics file): image -> K, with the image size K is for.
/// An entry applies to the pair-list image path written exactly as its `image`, or, when
/// `image` is a bare file name, to every image of that file name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IntrinsicsTable {
    entries: HashMap<String, (Matrix3<f64>, Option<ImageSize>)>,
    /// The file it was read from.
    path: PathBuf,
}

impl IntrinsicsTable {
    /// Reads an intrinsics file: CSV with the header `image,fx,fy,cx,cy[,width,height]`
    /// (`.csv`), else a JSON array of objects with those fields.
    pub fn read(path: &Path) -> Result<Self, IntrinsicsError> {
        let io = |source| IntrinsicsError::Io { path: path.to_path_buf(), source };
        let text = crate::io::read_text_bounded(path).map_err(io)?;
        let bad = |location: String, message: String| IntrinsicsError::File {
            path: path.to_path_buf(),
            location,
            message,
        };
        let mut entries: Vec<(String, Entry)> = Vec::new();
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
            let mut reader =
                csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
            let line_of = |e: &csv::Error| e.position().map_or(1, csv::Position::line);
            let headers = reader
                .headers()
                .map_err(|e| bad(format!("line {}", line_of(&e)), e.to_string()))?
                .clone();
            for row in reader.records() {
                let row = row.map_err(|e| bad(format!("line {}", line_of(&e)), e.to_string()))?;
                let line = format!("line {}", row.position().map_or(0, csv::Position::line));
                let entry: Entry = row
                    .deserialize(Some(&headers))
                    .map_err(|e| bad(line.clone(), e.to_string()))?;
                entries.push((line, entry));
            }
        } else {
            let list: Vec<Entry> = serde_json::from_str(&text)
                .map_err(|e| bad(format!("line {}", e.line()), e.to_string()))?;
            entries
                .extend(list.into_iter().enumerate().map(|(i, e)| (format!("entry {}", i + 1), e)));
        }
        if entries.is_empty() {
            return Err(bad("file".into(), "no entries".into()));
        }
        let mut table = Self { path: path.to_path_buf(), ..Self::default() };
        for (location, e) in entries {
            let k = k_from_params([e.fx, e.fy, e.cx, e.cy]);
            check_intrinsics(&k)
                .map_err(|err| bad(location.clone(), format!("{}: {err}", e.image)))?;
            if ![e.cx, e.cy].iter().all(|v| v.is_finite()) {
                return Err(bad(location, format!("{}: principal point is not finite", e.image)));
            }
            let size = match (e.width, e.height) {
                (Some(w), Some(h)) if w > 0 && h > 0 => Some(ImageSize::new(w, h)),
                (None, None) => None,
                _ => {
                    return Err(bad(
                        location,
                        format!("{}: width and height must both be given and positive", e.image),
                    ));
                }
            };
            if table.entries.insert(e.image.clone(), (k, size)).is_some() {
                return Err(bad(location, format!("{} is listed twice", e.image)));
            }
        }
        Ok(table)
    }

    /// Whether the table has no entries.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Checks that the table names at least one of `images` (pair-list image paths as
    /// written), so that an intrinsics file keyed by other names is an error, not silently
    /// ignored. A run without images, or an empty table, passes.
    pub fn check_names_any<'a>(
        &self,
        images: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), IntrinsicsError> {
        let mut images = images.into_iter().peekable();
        let Some(&first) = images.peek() else { return Ok(()) };
        if self.entries.is_empty() || images.any(|i| self.get(i).is_some()) {
            return Ok(());
        }
        let mut names: Vec<&str> = self.entries.keys().map(String::as_str).collect();
        names.sort_unstable();
        Err(IntrinsicsError::Unused {
            path: self.path.clone(),
            entries: names.len(),
            entry: names[0].to_owned(),
            image: first.to_owned(),
        })
    }

    /// The entry for the pair-list image `image`: by the path as written, else by file name.
    fn get(&self, image: &str) -> Option<&(Matrix3<f64>, Option<ImageSize>)> {
        self.entries.get(image).or_else(|| {
            let name = Path::new(image).file_name()?.to_str()?;
            self.entries.get(name).filter(|_| !name.contains(['/', '\\']))
        })
    }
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

/// The most of an image file read for its EXIF: a JPEG's EXIF segment precedes its image
/// data and is at most 64 KiB.
const EXIF_READ_BYTES: u64 = 1 << 20;

/// The diagonal of a 35 mm frame (36 x 24 mm), mm: `FocalLengthIn35mmFilm` is the focal
/// length giving the same field of view over the diagonal.
const FRAME_35MM_DIAGONAL_MM: f64 = 43.266_615_305_567_87;

/// K of an image of `size` from the EXIF of the file at `path`: the focal length from
/// `FocalLength` and `FocalPlaneX/YResolution` (scaled to the stored width when
/// `PixelX/YDimension` says the image was resized), else from `FocalLengthIn35mmFilm` (over
/// the diagonal); the principal point at the image centre. `None` when the file has no
/// EXIF, unreadable EXIF, or no finite, positive focal length.
///
/// `size` is the image as relpose decodes it, upright ([`crate::orientation`]); the EXIF
/// focal-plane resolutions are of the stored image's axes, so for an orientation that swaps
/// the sides (EXIF 5 to 8) they are computed for the stored size and fx and fy swapped.
pub fn exif_intrinsics(path: &Path, size: ImageSize) -> Option<Matrix3<f64>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path).ok()?.take(EXIF_READ_BYTES).read_to_end(&mut bytes).ok()?;
    let exif = exif::Reader::new().read_from_container(&mut std::io::Cursor::new(bytes)).ok()?;
    let (fx, fy) = if swaps_sides(&exif) {
        let (fx, fy) = exif_focal_px(&exif, ImageSize::new(size.height, size.width))?;
        (fy, fx)
    } else {
        exif_focal_px(&exif, size)?
    };
    let centre = |side: u32| (f64::from(side) - 1.0) / 2.0;
    Some(k_from_params([fx, fy, centre(size.width), centre(size.height)]))
}

/// Whether IFD0's `Orientation` swaps the image's sides (5 to 8), read as the decoder reads
/// it ([`crate::orientation`]: one SHORT; anything else is no orientation).
fn swaps_sides(exif: &exif::Exif) -> bool {
    let field = exif.get_field(exif::Tag::Orientation, exif::In::PRIMARY);
    matches!(field.map(|f| &f.value), Some(exif::Value::Short(v)) if v.len() == 1 && (5..=8).contains(&v[0]))
}

fn rational(exif: &exif::Exif, tag: exif::Tag) -> Option<f64> {
    let field = exif.get_field(tag, exif::In::PRIMARY)?;
    let v = match &field.value {
        exif::Value::Rational(v) => v.first()?.to_f64(),
        exif::Value::SRational(v) => v.first()?.to_f64(),
        other => f64::from(other.get_uint(0)?),
    };
    (v.is_finite() && v > 0.0).then_some(v)
}

fn uint(exif: &exif::Exif, tag: exif::Tag) -> Option<u32> {
    exif.get_field(tag, exif::In::PRIMARY)?.value.get_uint(0).filter(|&v| v > 0)
}

/// The focal lengths (fx, fy) in pixels of an image of `size` that `exif` describes.
fn exif_focal_px(exif: &exif::Exif, size: ImageSize) -> Option<(f64, f64)> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    // finite and positive only: whether it is plausible is checked where K is resolved, which
    // says so instead of dropping it
    let plausible = |f: f64| f.is_finite() && f > 0.0;
    let from_plane = || -> Option<(f64, f64)> {
        let f_mm = rational(exif, exif::Tag::FocalLength)?;
        let unit_mm = match uint(exif, exif::Tag::FocalPlaneResolutionUnit).unwrap_or(2) {
            2 => 25.4,
            3 => 10.0,
            4 => 1.0,
            5 => 1e-3,
            _ => return None,
        };
        let xres = rational(exif, exif::Tag::FocalPlaneXResolution)?;
        let yres = rational(exif, exif::Tag::FocalPlaneYResolution).unwrap_or(xres);
        // the resolutions are of the sensor's full image, PixelX/YDimension wide and high
        let sx = uint(exif, exif::Tag::PixelXDimension).map_or(1.0, |d| w / f64::from(d));
        let sy = uint(exif, exif::Tag::PixelYDimension).map_or(sx, |d| h / f64::from(d));
        let (fx, fy) = (f_mm * xres / unit_mm * sx, f_mm * yres / unit_mm * sy);
        (plausible(fx) && plausible(fy)).then_some((fx, fy))
    };
    let from_35mm = || -> Option<(f64, f64)> {
        let f35 = f64::from(uint(exif, exif::Tag::FocalLengthIn35mmFilm)?);
        let f = f35 * w.hypot(h) / FRAME_35MM_DIAGONAL_MM;
        plausible(f).then_some((f, f))
    };
    from_plane().or_else(from_35mm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/exif").join(name)
    }

    fn image<'a>(name: &'a str, size: ImageSize) -> ImageRef<'a> {
        ImageRef { name, path: None, size, k: None }
    }

    const S: ImageSize = ImageSize::new(640, 480);

    #[test]
    fn the_order_is_pair_list_given_file_every_exif() {
        let pair = PairRecord {
            k_a: Some([500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0]),
            ..PairRecord::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("k.csv");
        std::fs::write(&file, "image,fx,fy,cx,cy,width,height\nb.jpg,800,800,319.5,239.5,,\n")
            .unwrap();
        let mut options = IntrinsicsOptions {
            every: Some([700.0, 700.0, 300.0, 200.0]),
            table: IntrinsicsTable::read(&file).unwrap(),
            exif: true,
        };
        let (a, b) = (image("a.jpg", S), image("dir/b.jpg", S));
        let k = resolve_pair_intrinsics(&pair, &a, &b, &options).unwrap().unwrap();
        // a from the pair list, b from the file (by file name): the record says file
        assert_eq!((k.k_a[(1, 1)], k.k_b[(0, 0)]), (510.0, 800.0));
        assert_eq!(k.source, IntrinsicsSource::File);
        // K given for b beats the file
        let given = ImageRef { k: Some(k_from_params([900.0, 900.0, 1.0, 2.0])), ..b };
        let k = resolve_pair_intrinsics(&pair, &a, &given, &options).unwrap().unwrap();
        assert_eq!((k.k_b[(0, 0)], k.source), (900.0, IntrinsicsSource::Given));
        // without the pair list's K, a falls to --intrinsics
        let k = resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &options).unwrap().unwrap();
        // (a given for every image, b from the file: the record says file)
        assert_eq!(
            (k.k_a[(0, 0)], k.k_b[(0, 0)], k.source),
            (700.0, 800.0, IntrinsicsSource::File)
        );
        // nothing for a (no EXIF in memory): no pair intrinsics, the shared-focal case
        options.every = None;
        assert!(
            resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &options).unwrap().is_none()
        );
        // both from the pair list
        let both = PairRecord { k_b: pair.k_a, ..pair.clone() };
        let k = resolve_pair_intrinsics(&both, &a, &b, &options).unwrap().unwrap();
        assert_eq!(k.source, IntrinsicsSource::PairList);
    }

    #[test]
    fn k_for_another_size_is_rescaled_or_rejected() {
        let k = [1000.0, 0.0, 799.5, 0.0, 1000.0, 599.5, 0.0, 0.0, 1.0];
        let pair = PairRecord {
            k_a: Some(k),
            k_b: Some(k),
            size_a: Some([1600, 1200]),
            size_b: Some([1600, 1200]),
            ..PairRecord::default()
        };
        let options = IntrinsicsOptions::default();
        // stored at half size: rescaled (pixel centres aligned)
        let half = image("a.png", ImageSize::new(800, 600));
        let r = resolve_pair_intrinsics(&pair, &half, &half, &options).unwrap().unwrap();
        assert_eq!((r.k_a[(0, 0)], r.k_a[(0, 2)], r.k_a[(1, 2)]), (500.0, 399.5, 299.5));
        // a rounding pixel off (227x170 from 1600x1200) is still a resize
        let odd = image("a.png", ImageSize::new(227, 170));
        assert!(resolve_pair_intrinsics(&pair, &odd, &odd, &options).is_ok());
        // a crop (another aspect ratio) is refused, naming the image and both sizes
        let crop = image("crop.png", ImageSize::new(1200, 1200));
        let err = resolve_pair_intrinsics(&pair, &crop, &half, &options).unwrap_err();
        assert!(matches!(err, IntrinsicsError::SizeMismatch { .. }), "{err}");
        let text = err.to_string();
        assert!(
            text.contains("crop.png") && text.contains("1600x1200") && text.contains("1200x1200"),
            "{text}"
        );
        // an invalid K in the pair list is a typed error too
        let bad = PairRecord { k_a: Some([0.0; 9]), ..pair };
        let err = resolve_pair_intrinsics(&bad, &half, &half, &options).unwrap_err();
        assert!(matches!(err, IntrinsicsError::Invalid { .. }), "{err}");
    }

    #[test]
    fn implausible_k_from_any_source_is_an_error_naming_the_source() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("k.csv");
        std::fs::write(&file, "image,fx,fy,cx,cy\na.png,1e9,1e9,320,240\n").unwrap();
        let table = IntrinsicsTable::read(&file).unwrap();
        let size = ImageSize::new(640, 480);
        let absurd = k_from_params([1e12, 1e12, 320.0, 240.0]);
        let a = image("a.png", size);
        let given = ImageRef { k: Some(absurd), ..a };
        let from_pair = PairRecord {
            k_a: Some([1e12, 0.0, 320.0, 0.0, 1e12, 240.0, 0.0, 0.0, 1.0]),
            ..PairRecord::default()
        };
        let every =
            IntrinsicsOptions { every: Some([600.0, 6.0, 320.0, 240.0]), ..Default::default() };
        let in_file = IntrinsicsOptions { table, ..Default::default() };
        for (pair, img, options, needle) in [
            (&from_pair, &a, &IntrinsicsOptions::default(), "a.png (the pair list's K)"),
            (&PairRecord::default(), &given, &IntrinsicsOptions::default(), "a.png (given K)"),
            (&PairRecord::default(), &a, &in_file, "a.png (the intrinsics file)"),
            (&PairRecord::default(), &a, &every, "a.png (--intrinsics)"),
        ] {
            let e = resolve_pair_intrinsics(pair, img, img, options).unwrap_err().to_string();
            assert!(
                e.contains(needle) && (e.contains("implausible") || e.contains("factor")),
                "{e}"
            );
        }
    }

    #[test]
    fn intrinsics_files_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let json = write(
            "k.json",
            r#"[{"image": "x/a.png", "fx": 500, "fy": 500, "cx": 10, "cy": 20, "width": 1600, "height": 1200}]"#,
        );
        let t = IntrinsicsTable::read(&json).unwrap();
        // an entry with a folder matches that path only, rescaled to the stored size
        assert!(t.get("a.png").is_none());
        // a table that names none of a run's images is an error naming both
        assert!(t.check_names_any(["y/b.png", "x/a.png"]).is_ok());
        assert!(t.check_names_any([]).is_ok());
        let msg = t.check_names_any(["a.png", "y/b.png"]).unwrap_err().to_string();
        assert!(
            msg.contains("k.json: none of its 1 entries")
                && msg.contains("\"x/a.png\"")
                && msg.contains("\"a.png\""),
            "{msg}"
        );
        let a = image("x/a.png", ImageSize::new(800, 600));
        let (k, source) =
            resolve_image(&a, None, None, &IntrinsicsOptions { table: t, ..Default::default() })
                .unwrap()
                .unwrap();
        assert_eq!((k[(0, 0)], source), (250.0, IntrinsicsSource::File));
        for (name, text, expect) in [
            (
                "neg.csv",
                "image,fx,fy,cx,cy\na.png,-5,500,1,1\n",
                "line 2: a.png: intrinsic matrix is invalid",
            ),
            (
                "twice.csv",
                "image,fx,fy,cx,cy\na.png,5,5,1,1\na.png,5,5,1,1\n",
                "line 3: a.png is listed twice",
            ),
            ("text.csv", "image,fx,fy,cx,cy\na.png,five,5,1,1\n", "line 2"),
            (
                "half.csv",
                "image,fx,fy,cx,cy,width,height\na.png,5,5,1,1,640,\n",
                "width and height",
            ),
            ("empty.csv", "image,fx,fy,cx,cy\n", "no entries"),
            (
                "extra.json",
                r#"[{"image": "a", "fx": 1, "fy": 1, "cx": 0, "cy": 0, "f": 2}]"#,
                "unknown field",
            ),
        ] {
            let err = IntrinsicsTable::read(&write(name, text)).unwrap_err().to_string();
            assert!(err.contains(name) && err.contains(expect), "{name}: {err}");
        }
        let missing = IntrinsicsTable::read(&dir.path().join("none.csv")).unwrap_err();
        assert!(matches!(missing, IntrinsicsError::Io { .. }));
    }

    #[test]
    fn exif_focal_lengths() {
        // made by tests/fixtures/exif/make_exif_fixtures.py, 64x48
        let size = ImageSize::new(64, 48);
        // FocalLengthIn35mmFilm 50 mm over the 80-pixel diagonal
        let k = exif_intrinsics(&fixture("focal35.jpg"), size).unwrap();
        approx::assert_relative_eq!(
            k[(0, 0)],
            50.0 * 80.0 / FRAME_35MM_DIAGONAL_MM,
            epsilon = 1e-9
        );
        assert_eq!((k[(0, 2)], k[(1, 2)]), (31.5, 23.5));
        // FocalLength 4 mm at 10 pixels per mm on a sensor 128 pixels wide: 20 pixels here
        let k = exif_intrinsics(&fixture("focal_plane.jpg"), size).unwrap();
        approx::assert_relative_eq!(k[(0, 0)], 20.0, epsilon = 1e-9);
        approx::assert_relative_eq!(k[(1, 1)], 20.0, epsilon = 1e-9);
        // a corrupt EXIF segment, a zero focal length, no EXIF, no file: none
        for name in ["corrupt.jpg", "zero_focal.jpg", "no_exif.jpg", "missing.jpg"] {
            assert!(exif_intrinsics(&fixture(name), size).is_none(), "{name}");
        }
        // through the resolution: both images' EXIF, the record says so
        let (pa, pb) = (fixture("focal35.jpg"), fixture("focal_plane.jpg"));
        let a = ImageRef { path: Some(&pa), ..image("focal35.jpg", size) };
        let b = ImageRef { path: Some(&pb), ..image("focal_plane.jpg", size) };
        let k =
            resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &IntrinsicsOptions::default())
                .unwrap()
                .unwrap();
        assert_eq!(k.source, IntrinsicsSource::Exif);
        let off = IntrinsicsOptions { exif: false, ..Default::default() };
        assert!(resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &off).unwrap().is_none());
    }

    /// A 64x48 JPEG (as stored) whose EXIF says orientation `value`, FocalLength 4 mm and
    /// focal-plane resolutions of 10 px/mm across and 12 px/mm down the stored image.
    fn oriented_jpeg(path: &Path, value: u16) {
        use exif::{Field, In, Rational, Tag, Value};
        use image::ImageEncoder as _;
        let fields = [
            Field { tag: Tag::Orientation, ifd_num: In::PRIMARY, value: Value::Short(vec![value]) },
            Field {
                tag: Tag::FocalLength,
                ifd_num: In::PRIMARY,
                value: Value::Rational(vec![Rational::from((4, 1))]),
            },
            Field {
                tag: Tag::FocalPlaneXResolution,
                ifd_num: In::PRIMARY,
                value: Value::Rational(vec![Rational::from((100, 1))]),
            },
            Field {
                tag: Tag::FocalPlaneYResolution,
                ifd_num: In::PRIMARY,
                value: Value::Rational(vec![Rational::from((120, 1))]),
            },
            Field {
                tag: Tag::FocalPlaneResolutionUnit,
                ifd_num: In::PRIMARY,
                value: Value::Short(vec![3]),
            },
        ];
        let mut writer = exif::experimental::Writer::new();
        for f in &fields {
            writer.push_field(f);
        }
        let mut block = std::io::Cursor::new(Vec::new());
        writer.write(&mut block, false).unwrap();
        let mut out = Vec::new();
        let mut encoder = image::codecs::jpeg::JpegEncoder::new(&mut out);
        encoder.set_exif_metadata(block.into_inner()).unwrap();
        encoder.write_image(&[90u8; 64 * 48 * 3], 64, 48, image::ExtendedColorType::Rgb8).unwrap();
        std::fs::write(path, out).unwrap();
    }

    #[test]
    fn exif_focal_lengths_follow_the_orientation() {
        let dir = tempfile::tempdir().unwrap();
        for value in 1..=8u16 {
            let path = dir.path().join(format!("{value}.jpg"));
            oriented_jpeg(&path, value);
            let decoded = crate::preprocess::load_rgb(&path).unwrap();
            let size = ImageSize::new(decoded.width(), decoded.height());
            let k = exif_intrinsics(&path, size).unwrap();
            // 4 mm at 10 px/mm across the stored image, 12 px/mm down it
            let (fx, fy) = if value >= 5 { (48.0, 40.0) } else { (40.0, 48.0) };
            approx::assert_relative_eq!(k[(0, 0)], fx, epsilon = 1e-9);
            approx::assert_relative_eq!(k[(1, 1)], fy, epsilon = 1e-9);
            let centre = |side: u32| (f64::from(side) - 1.0) / 2.0;
            assert_eq!((k[(0, 2)], k[(1, 2)]), (centre(size.width), centre(size.height)));
            assert_eq!(
                size,
                if value >= 5 { ImageSize::new(48, 64) } else { ImageSize::new(64, 48) }
            );
        }
    }
}
