use image::{ImageEncoder as _, Rgb, RgbImage};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;

use super::*;
use crate::camera::check_intrinsics;
use crate::pose::RelativePose;
use crate::preprocess::{PreprocessError, decode_rgb, load_rgb, read_header};

/// A TIFF (EXIF) block whose IFD0 holds one entry: `Orientation` of `kind` (3 = SHORT) with
/// `value`, big- or little-endian.
fn exif_block(value: u16, kind: u16, big_endian: bool) -> Vec<u8> {
    let u16b = |v: u16| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    let u32b = |v: u32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    let mut b: Vec<u8> = if big_endian { b"MM\0\x2a".to_vec() } else { b"II\x2a\0".to_vec() };
    b.extend(u32b(8)); // IFD0 offset
    b.extend(u16b(1)); // one entry
    b.extend(u16b(0x0112));
    b.extend(u16b(kind));
    b.extend(u32b(1));
    b.extend(u16b(value));
    b.extend([0, 0]);
    b.extend(u32b(0)); // no next IFD
    b
}

fn png_with_exif(image: &RgbImage, exif: Option<Vec<u8>>) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = image::codecs::png::PngEncoder::new(&mut out);
    if let Some(exif) = exif {
        encoder.set_exif_metadata(exif).unwrap();
    }
    encoder
        .write_image(image.as_raw(), image.width(), image.height(), image::ExtendedColorType::Rgb8)
        .unwrap();
    out
}

fn jpeg_with_exif(image: &RgbImage, exif: Option<Vec<u8>>) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 95);
    if let Some(exif) = exif {
        encoder.set_exif_metadata(exif).unwrap();
    }
    encoder
        .write_image(image.as_raw(), image.width(), image.height(), image::ExtendedColorType::Rgb8)
        .unwrap();
    out
}

/// An upright reference with no symmetry: every pixel differs.
fn reference(width: u32, height: u32) -> RgbImage {
    RgbImage::from_fn(width, height, |x, y| {
        Rgb([(x * 37 % 256) as u8, (y * 53 % 256) as u8, ((x * 5 + y * 11) % 256) as u8])
    })
}

/// The image stored so that `orientation` turns it into `upright`: pixel (x, y) of the stored
/// image is the upright image's pixel `A (x, y)`, by the hand-derived [`pixel_map`].
fn stored_for(upright: &RgbImage, orientation: Orientation) -> RgbImage {
    let up = ImageSize::new(upright.width(), upright.height());
    let stored = upright_size(orientation, up); // the swap is its own inverse
    let a = pixel_map(orientation, stored);
    RgbImage::from_fn(stored.width, stored.height, |x, y| {
        let p = a * Vector3::new(f64::from(x), f64::from(y), 1.0);
        *upright.get_pixel(p.x as u32, p.y as u32)
    })
}

#[test]
fn every_orientation_decodes_to_the_upright_pixels() {
    let upright = reference(7, 4);
    for o in ALL {
        let stored = stored_for(&upright, o);
        for big_endian in [true, false] {
            let exif = Some(exif_block(u16::from(o.to_exif()), 3, big_endian));
            let png = png_with_exif(&stored, exif.clone());
            assert_eq!(decode_rgb(&png).unwrap(), upright, "PNG, EXIF {}", o.to_exif());
            // JPEG is lossy: the tagged file decodes to the untagged one's pixels, turned.
            let jpeg = jpeg_with_exif(&stored, exif);
            let plain = decode_rgb(&jpeg_with_exif(&stored, None)).unwrap();
            let turned = decode_rgb(&jpeg).unwrap();
            let a = pixel_map(o, ImageSize::new(stored.width(), stored.height()));
            assert_eq!(turned.dimensions(), upright.dimensions(), "JPEG, EXIF {}", o.to_exif());
            for (x, y, px) in plain.enumerate_pixels() {
                let p = a * Vector3::new(f64::from(x), f64::from(y), 1.0);
                assert_eq!(turned.get_pixel(p.x as u32, p.y as u32), px, "EXIF {}", o.to_exif());
            }
        }
    }
}

#[test]
fn files_and_headers_are_upright() {
    let dir = tempfile::tempdir().unwrap();
    let upright = reference(9, 5);
    for o in ALL {
        let stored = stored_for(&upright, o);
        let exif = exif_block(u16::from(o.to_exif()), 3, true);
        for (ext, bytes) in [
            ("png", png_with_exif(&stored, Some(exif.clone()))),
            ("jpg", jpeg_with_exif(&stored, Some(exif.clone()))),
        ] {
            let path = dir.path().join(format!("o{}.{ext}", o.to_exif()));
            std::fs::write(&path, bytes).unwrap();
            let header = read_header(&path).unwrap();
            assert_eq!(header.orientation, o, "{}", path.display());
            assert_eq!(header.stored, ImageSize::new(stored.width(), stored.height()));
            assert_eq!(header.upright_size(), ImageSize::new(9, 5), "{}", path.display());
            let decoded = load_rgb(&path).unwrap();
            assert_eq!(decoded.dimensions(), (9, 5), "{}", path.display());
            if ext == "png" {
                assert_eq!(decoded, upright, "{}", path.display());
            }
        }
    }
}

#[test]
fn garbage_orientations_decode_as_stored() {
    let stored = reference(6, 3);
    let block = exif_block(6, 3, true);
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("value 0", exif_block(0, 3, true)),
        ("value 9", exif_block(9, 3, false)),
        ("value 65535", exif_block(u16::MAX, 3, true)),
        ("type LONG", exif_block(6, 4, true)),
        ("truncated block", block[..block.len() - 8].to_vec()),
        ("IFD offset past the end", {
            let mut b = block.clone();
            b[4..8].copy_from_slice(&1000u32.to_be_bytes());
            b
        }),
        ("not TIFF", b"garbage, not an EXIF block".to_vec()),
        ("empty", Vec::new()),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (what, exif) in cases {
        let exif = (!exif.is_empty()).then_some(exif);
        let png = png_with_exif(&stored, exif.clone());
        assert_eq!(decode_rgb(&png).unwrap(), stored, "PNG, {what}");
        let jpeg = jpeg_with_exif(&stored, exif);
        assert_eq!(decode_rgb(&jpeg).unwrap().dimensions(), (6, 3), "JPEG, {what}");
        let path = dir.path().join("g.jpg");
        std::fs::write(&path, &jpeg).unwrap();
        let header = read_header(&path).unwrap();
        assert_eq!(header.orientation, Orientation::NoTransforms, "{what}");
        assert_eq!(header.upright_size(), ImageSize::new(6, 3), "{what}");
    }
}

#[test]
fn header_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.jpg");
    let err = read_header(&missing).unwrap_err();
    assert!(matches!(err, PreprocessError::Read { .. }), "{err}");
    assert!(err.to_string().contains("missing.jpg"), "{err}");
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"not an image at all").unwrap();
    let err = read_header(&junk).unwrap_err();
    assert!(err.to_string().contains("junk.png"), "{err}");
}

#[test]
fn the_map_is_what_the_image_crate_does_to_pixels() {
    let stored = reference(5, 3);
    for o in ALL {
        let mut turned = image::DynamicImage::ImageRgb8(stored.clone());
        turned.apply_orientation(o);
        let turned = turned.into_rgb8();
        let up = upright_size(o, ImageSize::new(5, 3));
        assert_eq!(turned.dimensions(), (up.width, up.height), "EXIF {}", o.to_exif());
        let a = pixel_map(o, ImageSize::new(5, 3));
        assert!((a.fixed_view::<2, 2>(0, 0).determinant().abs() - 1.0).abs() < 1e-12);
        assert_eq!(a.fixed_view::<2, 2>(0, 0).determinant() < 0.0, is_mirrored(o));
        for (x, y, px) in stored.enumerate_pixels() {
            let p = a * Vector3::new(f64::from(x), f64::from(y), 1.0);
            assert_eq!(turned.get_pixel(p.x as u32, p.y as u32), px, "EXIF {}", o.to_exif());
        }
    }
    assert_eq!(ALL.map(Orientation::to_exif), [1, 2, 3, 4, 5, 6, 7, 8]);
}

#[test]
fn mirrored_orientations_have_no_camera() {
    let camera = Camera::new(
        Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0),
        Pose::identity(),
    )
    .unwrap();
    for o in ALL {
        assert_eq!(camera_rotation(o).is_none(), is_mirrored(o));
        assert_eq!(
            upright_camera(&camera, o, ImageSize::new(640, 480)).unwrap().is_none(),
            is_mirrored(o),
            "EXIF {}",
            o.to_exif()
        );
    }
}

#[test]
fn a_centred_principal_point_stays_centred() {
    let stored = ImageSize::new(640, 480);
    let k = Matrix3::new(500.0, 0.0, 319.5, 0.0, 510.0, 239.5, 0.0, 0.0, 1.0);
    let camera = Camera::new(k, Pose::identity()).unwrap();
    for o in [Orientation::Rotate90, Orientation::Rotate180, Orientation::Rotate270] {
        let up = upright_camera(&camera, o, stored).unwrap().unwrap();
        let size = upright_size(o, stored);
        assert_eq!(up.k[(0, 2)], (f64::from(size.width) - 1.0) / 2.0);
        assert_eq!(up.k[(1, 2)], (f64::from(size.height) - 1.0) / 2.0);
        // fx and fy follow the image's axes
        let (fx, fy) = if swaps_sides(o) { (510.0, 500.0) } else { (500.0, 510.0) };
        assert_eq!((up.k[(0, 0)], up.k[(1, 1)]), (fx, fy));
    }
}

const ROTATIONS: [Orientation; 4] = [
    Orientation::NoTransforms,
    Orientation::Rotate90,
    Orientation::Rotate180,
    Orientation::Rotate270,
];

fn arb_camera() -> impl Strategy<Value = (Camera, ImageSize)> {
    (
        (200u32..2000, 200u32..2000),
        (100.0f64..3000.0, 0.5f64..2.0),
        (-0.2f64..1.2, -0.2f64..1.2),
        prop_oneof![Just(0.0), -5.0f64..5.0],
        (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
        (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0),
    )
        .prop_map(|((w, h), (f, aspect), (px, py), skew, (ax, ay, az), (tx, ty, tz))| {
            let size = ImageSize::new(w, h);
            let k = Matrix3::new(
                f,
                skew,
                px * f64::from(w),
                0.0,
                f * aspect,
                py * f64::from(h),
                0.0,
                0.0,
                1.0,
            );
            let pose =
                Pose::new(UnitQuaternion::from_euler_angles(ax, ay, az), Vector3::new(tx, ty, tz));
            (Camera::new(k, pose).unwrap(), size)
        })
}

proptest! {
    #[test]
    fn the_upright_camera_projects_to_the_turned_pixel(
        (camera, size) in arb_camera(),
        o in prop::sample::select(ROTATIONS.to_vec()),
        (u, v, depth) in (0.0f64..1.0, 0.0f64..1.0, 0.5f64..20.0),
    ) {
        let pixel = Vector2::new(u * f64::from(size.width), v * f64::from(size.height));
        let x = camera.unproject(&pixel, depth);
        let up = upright_camera(&camera, o, size).unwrap().unwrap();
        prop_assert!(check_intrinsics(&up.k).is_ok());
        let a = pixel_map(o, size);
        let expected = a * Vector3::new(pixel.x, pixel.y, 1.0);
        let got = up.project(&x).unwrap();
        let scale = f64::from(size.width.max(size.height));
        prop_assert!((got - expected.xy()).norm() < 1e-9 * scale, "{got} vs {expected}");
        // the same centre, the optical axis unchanged
        prop_assert!((up.center() - camera.center()).norm() < 1e-9 * (1.0 + camera.center().norm()));
        prop_assert!((up.optical_axis() - camera.optical_axis()).norm() < 1e-9);
        if camera.k[(0, 1)] == 0.0 {
            let rz = camera_rotation(o).unwrap();
            prop_assert!((up.pose.rotation_matrix() - rz * camera.pose.rotation_matrix()).norm() < 1e-12);
            prop_assert!((up.pose.translation - rz * camera.pose.translation).norm() < 1e-12);
        }
    }

    #[test]
    fn relative_poses_turn_with_the_cameras(
        (c1, s1) in arb_camera(),
        (c2, s2) in arb_camera(),
        o1 in prop::sample::select(ROTATIONS.to_vec()),
        o2 in prop::sample::select(ROTATIONS.to_vec()),
    ) {
        prop_assume!((c1.center() - c2.center()).norm() > 1e-2);
        // A skewed K turned by 90 degrees is re-decomposed, which turns R by more than Rz (the
        // upright camera still projects as the stored one: the test above).
        prop_assume!(c1.k[(0, 1)] == 0.0 && c2.k[(0, 1)] == 0.0);
        let stored = RelativePose::between(&c1.pose, &c2.pose).unwrap();
        let u1 = upright_camera(&c1, o1, s1).unwrap().unwrap();
        let u2 = upright_camera(&c2, o2, s2).unwrap().unwrap();
        let upright = RelativePose::between(&u1.pose, &u2.pose).unwrap();
        let (rz1, rz2) = (camera_rotation(o1).unwrap(), camera_rotation(o2).unwrap());
        let r = stored.rotation.to_rotation_matrix().into_inner();
        let expected_r = rz2 * r * rz1.transpose();
        prop_assert!((upright.rotation.to_rotation_matrix().into_inner() - expected_r).norm() < 1e-9);
        let expected_t = rz2 * stored.direction.into_inner();
        prop_assert!((upright.direction.into_inner() - expected_t).norm() < 1e-9);
        // Both orientations alike (one phone held one way): the angle between the cameras is kept.
        if o1 == o2 {
            prop_assert!((upright.rotation.angle() - stored.rotation.angle()).abs() < 1e-9);
        }
    }
}

#[test]
fn a_decoded_image_matches_its_header_for_every_orientation() {
    // The size checks read headers, the networks decode: both agree.
    let dir = tempfile::tempdir().unwrap();
    let stored = reference(8, 3);
    for o in ALL {
        let path = dir.path().join(format!("{}.png", o.to_exif()));
        std::fs::write(
            &path,
            png_with_exif(&stored, Some(exif_block(u16::from(o.to_exif()), 3, false))),
        )
        .unwrap();
        let decoded = load_rgb(&path).unwrap();
        let header = read_header(&path).unwrap();
        let up = header.upright_size();
        assert_eq!((decoded.width(), decoded.height()), (up.width, up.height));
    }
}
