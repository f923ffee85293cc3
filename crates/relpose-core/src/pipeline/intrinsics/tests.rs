//! Tests of the intrinsics' resolution: its order, rescaled and rejected K, intrinsics files
//! and EXIF focal lengths.

use super::from_exif::FRAME_35MM_DIAGONAL_MM;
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
    std::fs::write(&file, "image,fx,fy,cx,cy,width,height\nb.jpg,800,800,319.5,239.5,,\n").unwrap();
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
    assert_eq!((k.k_a[(0, 0)], k.k_b[(0, 0)], k.source), (700.0, 800.0, IntrinsicsSource::File));
    // nothing for a (no EXIF in memory): no pair intrinsics, the shared-focal case
    options.every = None;
    assert!(resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &options).unwrap().is_none());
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
    let every = IntrinsicsOptions { every: Some([600.0, 6.0, 320.0, 240.0]), ..Default::default() };
    let in_file = IntrinsicsOptions { table, ..Default::default() };
    for (pair, img, options, needle) in [
        (&from_pair, &a, &IntrinsicsOptions::default(), "a.png (the pair list's K)"),
        (&PairRecord::default(), &given, &IntrinsicsOptions::default(), "a.png (given K)"),
        (&PairRecord::default(), &a, &in_file, "a.png (the intrinsics file)"),
        (&PairRecord::default(), &a, &every, "a.png (--intrinsics)"),
    ] {
        let e = resolve_pair_intrinsics(pair, img, img, options).unwrap_err().to_string();
        assert!(e.contains(needle) && (e.contains("implausible") || e.contains("factor")), "{e}");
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
        ("half.csv", "image,fx,fy,cx,cy,width,height\na.png,5,5,1,1,640,\n", "width and height"),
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
    approx::assert_relative_eq!(k[(0, 0)], 50.0 * 80.0 / FRAME_35MM_DIAGONAL_MM, epsilon = 1e-9);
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
    let k = resolve_pair_intrinsics(&PairRecord::default(), &a, &b, &IntrinsicsOptions::default())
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
        assert_eq!(size, if value >= 5 { ImageSize::new(48, 64) } else { ImageSize::new(64, 48) });
    }
}

#[test]
fn source_and_degeneracy_names_round_trip() {
    for s in IntrinsicsSource::ALL {
        assert_eq!(IntrinsicsSource::from_name(s.name()), Some(s));
    }
    assert_eq!(IntrinsicsSource::from_name("guessed"), None);
    let estimated: Vec<&str> = IntrinsicsSource::ALL
        .into_iter()
        .filter(IntrinsicsSource::is_focal_estimated)
        .map(|s| s.name())
        .collect();
    assert_eq!(estimated, ["shared_focal", "prior_focal", "cnn_focal"]);
    for d in crate::pose::PoseDegeneracy::ALL {
        assert_eq!(crate::pose::PoseDegeneracy::from_name(d.name()), Some(d));
    }
    assert_eq!(crate::pose::PoseDegeneracy::from_name("ambiguous"), None);
}
