"""The preprocessing binding: shapes on non-square images, agreement with PIL, errors."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from relpose import _relpose, errors


def gradient(w: int, h: int) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = np.linspace(0, 255, w).astype(np.uint8)[None, :]
    img[:, :, 1] = np.linspace(0, 255, h).astype(np.uint8)[:, None]
    img[:, :, 2] = 77
    return img


def test_squash_non_square_is_chw_and_matches_pil_bilinear() -> None:
    img = gradient(100, 40)
    out = _relpose.prepare_image(img, 20, 10, mean=(0, 0, 0), std=(1, 1, 1))
    assert out.shape == (3, 10, 20) and out.dtype == np.float32
    ref = np.asarray(Image.fromarray(img).resize((20, 10), Image.BILINEAR), np.float32) / 255
    np.testing.assert_allclose(out.transpose(1, 2, 0), ref, atol=1.5 / 255)


def test_normalisation_and_gray_input() -> None:
    gray = np.full((5, 7), 128, np.uint8)
    out = _relpose.prepare_image(gray, 7, 5)
    mean = np.array([0.485, 0.456, 0.406], np.float32)[:, None, None]
    std = np.array([0.229, 0.224, 0.225], np.float32)[:, None, None]
    np.testing.assert_allclose(out, (128 / 255 - mean) / std + np.zeros((3, 5, 7)), rtol=1e-5)


def test_shorter_crop_offset() -> None:
    img = gradient(200, 100)
    centred = _relpose.prepare_image(img, 40, 30, resize="shorter-crop", shorter=50)
    explicit = _relpose.prepare_image(
        img, 40, 30, resize="shorter-crop", shorter=50, crop_offset=(30, 10)
    )
    np.testing.assert_array_equal(centred, explicit)
    with pytest.raises(ValueError, match="does not fit"):
        _relpose.prepare_image(img, 40, 30, resize="shorter-crop", shorter=50, crop_offset=(61, 0))
    with pytest.raises(ValueError, match="shorter"):
        _relpose.prepare_image(img, 40, 30, resize="shorter-crop")


def test_load_image_and_errors(tmp_path: Path) -> None:
    img = gradient(31, 17)
    Image.fromarray(img).convert("RGBA").save(tmp_path / "a.png")
    loaded = _relpose.load_image(tmp_path / "a.png")
    assert loaded.shape == (17, 31, 3) and loaded.dtype == np.uint8
    np.testing.assert_array_equal(loaded, img)
    with pytest.raises(FileNotFoundError):
        _relpose.load_image(tmp_path / "missing.jpg")
    (tmp_path / "junk.jpg").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"junk\.jpg"):
        _relpose.load_image(tmp_path / "junk.jpg")
    with pytest.raises(ValueError, match="shape"):
        _relpose.prepare_image(np.zeros((4, 4, 2), np.uint8), 4, 4)


def test_metadata_keys() -> None:
    meta = _relpose.input_policy_metadata(224, 160, resize="shorter-crop", shorter=256)
    assert meta["relpose.input_size"] == "224x160"
    assert meta["relpose.resize"] == "shorter-crop"
    assert meta["relpose.resize_shorter"] == "256"


def test_every_size_prepares_with_both_policies() -> None:
    """About 7 % of sizes (1296x968 and 968x1296 among them) were refused: the crop box
    rounded past the image edge."""
    rng = np.random.default_rng(14)
    sizes = [(1296, 968), (968, 1296), *map(tuple, rng.integers(100, 4000, size=(30, 2)))]
    for w, h in sizes:
        img = np.zeros((h, w, 3), np.uint8)
        out = _relpose.prepare_image(img, 227, 227)
        assert out.shape == (3, 227, 227), (w, h)
        out = _relpose.prepare_image(img, 224, 224, resize="shorter-crop", shorter=256)
        assert out.shape == (3, 224, 224), (w, h)


def real_image_files(tmp_path: Path, data: Path) -> list[Path]:
    """The real DTU image as PNG, baseline JPEG and progressive JPEG."""
    png = data / "dtu_scan24_384" / "dtu_scan24_000.png"
    if not png.is_file():
        png = Path(__file__).resolve().parent.parent / "data" / "example" / "dtu_scan24_000.png"
    img = Image.open(png).convert("RGB")
    img.save(tmp_path / "base.jpg", quality=90)
    img.save(tmp_path / "progressive.jpg", quality=90, progressive=True)
    return [png, tmp_path / "base.jpg", tmp_path / "progressive.jpg"]


def test_truncated_files_are_errors_as_for_pil(tmp_path: Path, data: Path) -> None:
    for whole in real_image_files(tmp_path, data):
        bytes_ = whole.read_bytes()
        full = _relpose.load_image(whole)
        with Image.open(whole) as pil:
            assert full.shape[:2] == pil.size[::-1]
        # Cuts in the headers, early and late in the image data, and inside the end marker
        # (PIL accepts a PNG whose IEND chunk alone is cut; relpose refuses any cut file).
        for cut in (700, len(bytes_) // 3, len(bytes_) - 200, len(bytes_) - 2):
            cut_path = tmp_path / f"cut_{cut}{whole.suffix}"
            cut_path.write_bytes(bytes_[:cut])
            if whole.suffix != ".png" or cut < len(bytes_) - 12:
                with pytest.raises(OSError, match="truncated"), Image.open(cut_path) as pil:
                    pil.load()  # PIL refuses it too
            with pytest.raises(errors.ImageError, match="truncated"):
                _relpose.load_image(cut_path)


def test_sizes_beyond_the_limits_raise_before_allocating(tmp_path: Path) -> None:
    img = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(errors.ImageError, match="too large"):
        _relpose.prepare_image(img, 100_000, 100_000)
    # 300 MB of zeros, untouched (lazily mapped): refused from its shape alone.
    with pytest.raises(errors.ImageError, match="65535 pixels a side"):
        _relpose.prepare_image(np.zeros((1, 100_000_000, 3), np.uint8), 227, 227)
    with pytest.raises(errors.ImageError, match="65535 pixels a side"):
        _relpose.prepare_image(np.zeros((70_000, 1), np.uint8), 8, 8)
    with pytest.raises(errors.ImageError, match="shorter"):
        _relpose.prepare_image(img, 8, 8, resize="shorter-crop", shorter=100_000)
    if Path("/dev/zero").exists():
        with pytest.raises(errors.ImageError, match="not a PNG or JPEG"):
            _relpose.load_image("/dev/zero")


def test_hostile_arguments_raise_errors_not_panics(tmp_path: Path) -> None:
    """pyo3's PanicException derives from BaseException: `pytest.raises(Exception)` does not
    catch it, so a panic fails this test."""
    img = np.zeros((30, 40, 3), np.uint8)
    calls = [
        lambda: _relpose.prepare_image(img, 0, 10),
        lambda: _relpose.prepare_image(img, 65_536, 1),
        lambda: _relpose.prepare_image(img, 2**32, 1),
        lambda: _relpose.prepare_image(img, 8, 8, mean=(float("nan"), 0, 0)),
        lambda: _relpose.prepare_image(img, 8, 8, std=(0, 1, 1)),
        lambda: _relpose.prepare_image(img, 8, 8, crop_offset=(2**32 - 1, 2**32 - 1)),
        lambda: _relpose.prepare_image(
            img, 8, 8, resize="shorter-crop", shorter=8, crop_offset=(2**32 - 1, 0)
        ),
        lambda: _relpose.prepare_image(img, 8, 8, resize="shorter-crop", shorter=2**32 - 1),
        lambda: _relpose.prepare_image(np.zeros((0, 5, 3), np.uint8), 8, 8),
        lambda: _relpose.prepare_image(np.zeros((5, 5, 5), np.uint8), 8, 8),
        lambda: _relpose.prepare_image(np.zeros((2, 2, 2, 3), np.uint8), 8, 8),
        lambda: _relpose.load_image(tmp_path),
        lambda: _relpose.input_policy_metadata(0, 0),
        lambda: _relpose.input_policy_metadata(8, 8, resize="shorter-crop", shorter=0),
    ]
    for call in calls:
        with pytest.raises(Exception):  # noqa: B017 - any error, as long as not a panic
            call()
