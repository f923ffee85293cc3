"""The preprocessing binding: shapes on non-square images, agreement with PIL, errors."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from relpose import _relpose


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
