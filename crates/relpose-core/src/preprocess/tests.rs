//! Tests of preprocessing: resizing and cropping against references, normalisation, decoding,
//! truncated and oversized files, and the limits.

use std::path::Path;

use fast_image_resize::images::Image as FirImage;
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::{ImageBuffer, Luma, Rgb, Rgba};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

use super::prepare::{resize_window, source_span, temp_pixels};
use super::*;

/// A non-square test image whose red encodes x and green encodes y.
fn gradient(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| Rgb([(x * 255 / (w - 1)) as u8, (y * 255 / (h - 1)) as u8, 77]))
}

fn identity_norm(p: InputPolicy) -> InputPolicy {
    p.with_normalisation([0.0; 3], [1.0; 3])
}

#[test]
fn squash_non_square_keeps_axes() {
    // 64 wide, 32 high -> 20 wide, 10 high: a (3, W, H) mix-up would fail here.
    let img = gradient(64, 32);
    let out = prepare(&img, &identity_norm(InputPolicy::squash(20, 10))).unwrap();
    assert_eq!(out.size, ImageSize::new(20, 10));
    assert_eq!(out.data.len(), 3 * 20 * 10);
    // Red grows along x (columns), green along y (rows).
    assert!(out.at(0, 5, 19) > out.at(0, 5, 0) + 0.8);
    assert!((out.at(0, 0, 10) - out.at(0, 9, 10)).abs() < 0.02);
    assert!(out.at(1, 9, 10) > out.at(1, 0, 10) + 0.8);
    assert!((out.at(1, 5, 0) - out.at(1, 5, 19)).abs() < 0.02);
    // Blue is constant 77.
    assert!((out.at(2, 3, 7) - 77.0 / 255.0).abs() < 1e-3);
}

#[test]
fn squash_tall_image_to_wide_target() {
    let img = gradient(30, 90);
    let out = prepare(&img, &identity_norm(InputPolicy::squash(48, 16))).unwrap();
    assert_eq!(out.size, ImageSize::new(48, 16));
    assert!(out.at(0, 8, 47) > 0.9 && out.at(0, 8, 0) < 0.1);
    assert!(out.at(1, 15, 24) > 0.9 && out.at(1, 0, 24) < 0.1);
}

#[test]
fn shorter_crop_centre_and_offset() {
    // 200 x 100, shorter side -> 50 gives 100 x 50; crop 40 x 30 centred at (30, 10).
    let img = gradient(200, 100);
    let policy = identity_norm(InputPolicy::shorter_crop(40, 30, 50));
    assert_eq!(policy.resized_size(ImageSize::new(200, 100)), ImageSize::new(100, 50));
    assert_eq!(policy.centre_crop_offset(ImageSize::new(200, 100)), CropOffset { x: 30, y: 10 });
    let centred = prepare(&img, &policy).unwrap();
    assert_eq!(centred.size, ImageSize::new(40, 30));
    // The centre crop's middle column is the image's middle: red about 0.5.
    assert!((centred.at(0, 15, 20) - 0.5).abs() < 0.03, "{}", centred.at(0, 15, 20));
    let same = prepare_at(&img, &policy, CropOffset { x: 30, y: 10 }).unwrap();
    assert_eq!(centred, same);
    // Left-most crop starts at red 0, top-most at green 0.
    let corner = prepare_at(&img, &policy, CropOffset { x: 0, y: 0 }).unwrap();
    assert!(corner.at(0, 0, 0) < 0.02 && corner.at(1, 0, 0) < 0.03);
    // The crop at x = 60 is the right edge: last column red about 1.
    let right = prepare_at(&img, &policy, CropOffset { x: 60, y: 20 }).unwrap();
    assert!(right.at(0, 29, 39) > 0.97 && right.at(1, 29, 39) > 0.97);
    let err = prepare_at(&img, &policy, CropOffset { x: 61, y: 0 }).unwrap_err();
    assert!(matches!(err, PreprocessError::CropOutside { .. }), "{err}");
}

#[test]
fn shorter_crop_equals_resize_then_crop() {
    // Resizing the window directly must match resizing fully then cropping (up to rounding).
    let img = gradient(120, 80);
    let policy = identity_norm(InputPolicy::shorter_crop(32, 40, 40));
    let direct = prepare_at(&img, &policy, CropOffset { x: 10, y: 0 }).unwrap();
    let full_policy = identity_norm(InputPolicy::squash(60, 40));
    let full = prepare(&img, &full_policy).unwrap();
    for c in 0..3 {
        for y in 1..39 {
            for x in 1..31 {
                let d = (direct.at(c, y, x) - full.at(c, y, x + 10)).abs();
                assert!(d < 0.02, "c{c} y{y} x{x}: {d}");
            }
        }
    }
}

#[test]
fn squash_rejects_nonzero_offset() {
    let img = gradient(50, 40);
    let err =
        prepare_at(&img, &InputPolicy::squash(20, 20), CropOffset { x: 1, y: 0 }).unwrap_err();
    assert!(matches!(err, PreprocessError::CropOutside { .. }));
}

#[test]
fn normalisation_matches_formula() {
    let img = RgbImage::from_pixel(7, 5, Rgb([255, 0, 128]));
    let policy = InputPolicy { size: None, ..InputPolicy::default() };
    let out = prepare(&img, &policy).unwrap();
    assert_eq!(out.size, ImageSize::new(7, 5));
    let expect = |v: f32, c: usize| (v / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
    assert!((out.at(0, 4, 6) - expect(255.0, 0)).abs() < 1e-5);
    assert!((out.at(1, 0, 0) - expect(0.0, 1)).abs() < 1e-5);
    assert!((out.at(2, 2, 3) - expect(128.0, 2)).abs() < 1e-5);
}

#[test]
fn downscaling_is_antialiased() {
    // A one-pixel checkerboard averages to mid-grey, not to aliasing stripes.
    let img =
        RgbImage::from_fn(
            100,
            60,
            |x, y| if (x + y) % 2 == 0 { Rgb([255; 3]) } else { Rgb([0; 3]) },
        );
    let out = prepare(&img, &identity_norm(InputPolicy::squash(10, 6))).unwrap();
    for v in &out.data {
        assert!((v - 0.5).abs() < 0.05, "{v}");
    }
}

#[test]
fn decodes_gray_rgba_and_16_bit_png() {
    let dir = tempfile::tempdir().unwrap();
    let gray: ImageBuffer<Luma<u8>, Vec<u8>> = ImageBuffer::from_pixel(6, 4, Luma([100]));
    let p = dir.path().join("gray.png");
    gray.save(&p).unwrap();
    let rgb = load_rgb(&p).unwrap();
    assert_eq!((rgb.width(), rgb.height()), (6, 4));
    assert_eq!(rgb.get_pixel(5, 3).0, [100, 100, 100]);

    let rgba: ImageBuffer<Rgba<u8>, Vec<u8>> =
        ImageBuffer::from_pixel(3, 5, Rgba([10, 20, 30, 40]));
    let p = dir.path().join("rgba.png");
    rgba.save(&p).unwrap();
    assert_eq!(load_rgb(&p).unwrap().get_pixel(2, 4).0, [10, 20, 30]);

    let deep: ImageBuffer<Rgb<u16>, Vec<u16>> =
        ImageBuffer::from_pixel(4, 2, Rgb([65535, 0, 32896]));
    let p = dir.path().join("deep.png");
    deep.save(&p).unwrap();
    assert_eq!(load_rgb(&p).unwrap().get_pixel(3, 1).0, [255, 0, 128]);

    let jpg = dir.path().join("gray.jpg");
    gray.save(&jpg).unwrap();
    let decoded = load_rgb(&jpg).unwrap();
    assert_eq!((decoded.width(), decoded.height()), (6, 4));
    assert!(decoded.get_pixel(0, 0).0.iter().all(|&v| v.abs_diff(100) <= 2));
}

#[test]
fn sizes_whose_window_rounds_past_the_edge_resize() {
    // 1296 / 227 * 227 = 1296.0000000000002: the resizer refused such windows.
    let img = gradient(1296, 968);
    for (w, h) in [(1296, 968), (968, 1296)] {
        let img = if w == 1296 { img.clone() } else { gradient(w, h) };
        let out = prepare(&img, &InputPolicy::squash(227, 227)).unwrap();
        assert_eq!(out.size, ImageSize::new(227, 227));
    }
    assert_eq!(source_span(0, 227, 227, 1296), (0.0, 1296.0));
}

fn check_prepares(w: u32, h: u32, policy: &InputPolicy) -> Result<(), TestCaseError> {
    // A flat image: the crop arithmetic is what is tested, not the pixels.
    let img = RgbImage::from_pixel(w, h, Rgb([9, 99, 199]));
    let size = ImageSize::new(w, h);
    let resized = policy.resized_size(size);
    let out = policy.output_size(size);
    let last = CropOffset { x: resized.width - out.width, y: resized.height - out.height };
    for offset in [policy.centre_crop_offset(size), CropOffset::default(), last] {
        let prepared = prepare_at(&img, policy, offset)
            .map_err(|e| TestCaseError::fail(format!("{w}x{h} at {offset:?}: {e}")))?;
        prop_assert_eq!(prepared.size, out);
        let expect = (99.0 / 255.0 - IMAGENET_MEAN[1]) / IMAGENET_STD[1];
        prop_assert!((prepared.at(1, 0, 0) - expect).abs() < 0.02);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn every_size_prepares_with_both_policies(w in 100u32..4000, h in 100u32..4000) {
        check_prepares(w, h, &InputPolicy::squash(227, 227))?;
        check_prepares(w, h, &InputPolicy::shorter_crop(224, 224, 256))?;
    }
}

#[test]
fn resizer_memory_is_bounded_by_the_smaller_pass_order() {
    // 10,000,000 x 1 squashed to 227 x 227: vertical-first needs 2.27e9 pixels (7 GB).
    let (from, out) = (ImageSize::new(10_000_000, 1), ImageSize::new(227, 227));
    let (vertical, horizontal) = temp_pixels(from, 1e7, out);
    assert!(vertical > 2e9 && horizontal < 300.0, "{vertical} {horizontal}");
    // Whatever the shapes, the smaller is at most sqrt(source x output) pixels.
    for (fw, fh, ow, oh) in [
        (65_535, 1, 227, 227),
        (1, 65_535, 227, 227),
        (65_535, 1500, 227, 65_535),
        (4000, 3000, 227, 227),
    ] {
        let (v, hz) = temp_pixels(ImageSize::new(fw, fh), f64::from(fw), ImageSize::new(ow, oh));
        let bound = (f64::from(fw) * f64::from(fh) * f64::from(ow) * f64::from(oh)).sqrt();
        assert!(v.min(hz) <= bound * 1.1 + 1000.0, "{fw}x{fh} -> {ow}x{oh}: {v} {hz}");
    }
    // A wide image takes the horizontal-first path and gives the pixels of
    // fast_image_resize's single call (up to the rounding of the intermediate image).
    for img in [gradient(3000, 20), gradient(20, 3000)] {
        let from = ImageSize::new(img.width(), img.height());
        let out = ImageSize::new(60, 50);
        let (v, hz) = temp_pixels(from, f64::from(from.width), out);
        assert_eq!(v > hz, from.width == 3000);
        let window = (0.0, 0.0, f64::from(from.width), f64::from(from.height));
        let ours = resize_window(&img, window, out).unwrap();
        let src = fast_image_resize::images::ImageRef::new(
            from.width,
            from.height,
            img.as_raw(),
            PixelType::U8x3,
        )
        .unwrap();
        let mut single = FirImage::new(out.width, out.height, PixelType::U8x3);
        let options = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
        Resizer::new().resize(&src, &mut single, &options).unwrap();
        for (i, (a, b)) in ours.iter().zip(single.buffer()).enumerate() {
            assert!(a.abs_diff(*b) <= 1, "{from}: byte {i}: {a} vs {b}");
        }
    }
}

#[test]
fn sizes_beyond_the_limits_are_errors() {
    let tall = RgbImage::new(1, MAX_IMAGE_SIDE + 1);
    let err = prepare(&tall, &InputPolicy::squash(8, 8)).unwrap_err();
    assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
    assert!(err.to_string().contains(MAX_IMAGE_PIXELS_ENV), "{err}");
    let err = InputPolicy::squash(100_000, 100_000).validate().unwrap_err();
    assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
    assert!(InputPolicy::squash(20_000, 10_000).validate().is_err(), "2e8 pixels");
    assert!(InputPolicy::shorter_crop(8, 8, 70_000).validate().is_err());
    let err = rgb_from_interleaved(ImageSize::new(100_000_000, 1), 1, &[]).unwrap_err();
    assert!(matches!(err, PreprocessError::BufferSize { .. }), "{err}");
    let big = vec![0u8; 70_000];
    let err = rgb_from_interleaved(ImageSize::new(70_000, 1), 1, &big).unwrap_err();
    assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
}

/// A PNG of `width` x 1 black pixels, written row by row (small: it compresses well).
fn wide_png(path: &Path, width: u32) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        file,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::NoFilter,
    );
    use image::ImageEncoder;
    encoder
        .write_image(&vec![0u8; width as usize], width, 1, image::ExtendedColorType::L8)
        .unwrap();
}

#[test]
fn huge_images_fail_before_decoding() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("wide.png");
    wide_png(&p, 10_000_000);
    assert!(std::fs::metadata(&p).unwrap().len() < 100_000, "a small file");
    let err = load_rgb(&p).unwrap_err();
    assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
    assert!(
        err.to_string().contains("wide.png") && err.to_string().contains("10000000x1"),
        "{err}"
    );
}

#[cfg(unix)]
#[test]
fn endless_input_is_not_an_image() {
    let err = load_rgb(Path::new("/dev/zero")).unwrap_err();
    assert!(matches!(err, PreprocessError::UnknownFormat { .. }), "{err}");
    assert!(err.to_string().contains("00 00 00"), "{err}");
    let err = load_rgb(Path::new("/")).unwrap_err();
    assert!(matches!(err, PreprocessError::Read { .. }), "{err}");
}

/// The real DTU image of the repository, as PNG and as a 95 % JPEG.
fn real_files() -> Vec<(&'static str, Vec<u8>)> {
    let png_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example/dtu_scan24_000.png");
    let png = std::fs::read(&png_path).unwrap();
    let rgb = decode_rgb(&png).unwrap();
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95).encode_image(&rgb).unwrap();
    let mut small_jpeg = Vec::new();
    let small = image::imageops::resize(&rgb, 120, 90, image::imageops::FilterType::Triangle);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut small_jpeg, 60)
        .encode_image(&small)
        .unwrap();
    vec![("PNG", png), ("JPEG", jpeg), ("JPEG", small_jpeg)]
}

#[test]
fn truncated_files_are_errors_at_every_cut() {
    for (format, bytes) in real_files() {
        let whole = decode_rgb(&bytes).unwrap();
        let n = bytes.len();
        // Cuts inside headers, early and late image data, and just before the end marker.
        for cut in [20, 200, 700, n / 3, n / 2, n - 100, n - 13, n - 2, n - 1] {
            let err = decode_rgb(&bytes[..cut]).unwrap_err();
            assert!(
                matches!(err, PreprocessError::Truncated { .. } | PreprocessError::Decode { .. }),
                "{format} cut at {cut} of {n}: {err}"
            );
        }
        // Bytes after the end marker are allowed (cameras append data there).
        let mut trailing = bytes.clone();
        trailing.extend_from_slice(b"trailer");
        assert_eq!(decode_rgb(&trailing).unwrap(), whole, "{format}");
        // Through a file, the error names it.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cut.img");
        std::fs::write(&p, &bytes[..n / 2]).unwrap();
        let err = load_rgb(&p).unwrap_err();
        assert!(
            err.to_string().contains("cut.img") && err.to_string().contains("truncated"),
            "{err}"
        );
        assert!(err.to_string().contains(format), "{err}");
    }
}

#[test]
fn unreadable_files_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.jpg");
    assert!(matches!(load_rgb(&missing), Err(PreprocessError::Read { .. })));
    let junk = dir.path().join("junk.jpg");
    std::fs::write(&junk, b"not an image at all").unwrap();
    let err = load_rgb(&junk).unwrap_err();
    assert!(matches!(err, PreprocessError::UnknownFormat { .. }), "{err}");
    assert!(err.to_string().contains("junk.jpg"));
}

#[test]
fn interleaved_buffers() {
    let size = ImageSize::new(3, 2);
    let gray = rgb_from_interleaved(size, 1, &[1, 2, 3, 4, 5, 6]).unwrap();
    assert_eq!(gray.get_pixel(2, 1).0, [6, 6, 6]);
    let rgba: Vec<u8> = (0..24).collect();
    assert_eq!(rgb_from_interleaved(size, 4, &rgba).unwrap().get_pixel(1, 0).0, [4, 5, 6]);
    assert!(matches!(
        rgb_from_interleaved(size, 3, &[0; 17]),
        Err(PreprocessError::BufferSize { .. })
    ));
    assert!(rgb_from_interleaved(size, 2, &[0; 12]).is_err());
}
