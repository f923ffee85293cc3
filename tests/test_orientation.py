"""EXIF orientation: every reader of image files sees the image upright (docs/FORMATS.md,
"Images"): the core's decoder (``load_image``, estimator paths), the baselines' ``cv2.imread``
and the PIL reads of ``relpose.features_export``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageOps

import relpose
import relpose.errors
from relpose import _relpose
from relpose.baselines import load_image as load_bgr

EXAMPLE = Path(__file__).resolve().parents[1] / "data" / "example"

# The PIL transpose that stores an upright image so that EXIF `value` turns it back.
STORE = {
    1: None,
    2: Image.Transpose.FLIP_LEFT_RIGHT,
    3: Image.Transpose.ROTATE_180,
    4: Image.Transpose.FLIP_TOP_BOTTOM,
    5: Image.Transpose.TRANSPOSE,
    6: Image.Transpose.ROTATE_90,
    7: Image.Transpose.TRANSVERSE,
    8: Image.Transpose.ROTATE_270,
}


def _upright() -> Image.Image:
    # not square, so that 5-8 swap the sides
    return Image.open(EXAMPLE / "dtu_scan24_010.png").convert("RGB").crop((0, 0, 384, 300))


@pytest.mark.parametrize("value", range(1, 9))
def test_every_orientation_reads_upright(tmp_path: Path, value: int) -> None:
    upright = _upright()
    transpose = STORE[value]
    stored = upright if transpose is None else upright.transpose(transpose)
    exif = Image.Exif()
    exif[0x0112] = value
    path = tmp_path / f"o{value}.png"
    stored.save(path, exif=exif)
    # the fixture is what PIL's exif_transpose turns upright
    assert np.array_equal(np.asarray(ImageOps.exif_transpose(Image.open(path))), upright)
    got = np.asarray(_relpose.load_image(path))
    assert np.array_equal(got, np.asarray(upright))
    assert np.array_equal(load_bgr(path)[..., ::-1], np.asarray(upright))


def test_arrays_are_taken_as_given(tmp_path: Path) -> None:
    upright = _upright()
    stored = upright.transpose(Image.Transpose.ROTATE_90)
    exif = Image.Exif()
    exif[0x0112] = 6
    path = tmp_path / "o6.png"
    stored.save(path, exif=exif)
    est = relpose.Estimator(method="cnn")
    a = EXAMPLE / "dtu_scan24_000.png"
    from_file = est.estimate(a, path)
    from_upright = est.estimate(a, np.asarray(upright))
    from_stored = est.estimate(a, np.asarray(stored))
    assert np.allclose(from_file.q, from_upright.q) and np.allclose(from_file.t, from_upright.t)
    assert not np.allclose(from_file.q, from_stored.q)


def _scene_with(tmp_path: Path, value: int) -> Path:
    """The bundled example scene with ``dtu_scan24_010.png`` stored as EXIF ``value`` turns
    upright (its camera, in ``example_par.txt``, left as it is)."""
    for name in ("example_par.txt", "dtu_scan24_000.png"):
        (tmp_path / name).write_bytes((EXAMPLE / name).read_bytes())
    upright = Image.open(EXAMPLE / "dtu_scan24_010.png").convert("RGB")
    exif = Image.Exif()
    exif[0x0112] = value
    upright.transpose(STORE[value]).save(tmp_path / "dtu_scan24_010.png", exif=exif)
    return tmp_path / "example_par.txt"


def test_dataset_cameras_turn_with_their_images(tmp_path: Path) -> None:
    original = relpose.datasets.load_middlebury(EXAMPLE / "example_par.txt").views[1]
    for load in (relpose.datasets.load_middlebury, relpose.datasets.load):
        turned = load(_scene_with(tmp_path, 6)).views[1]
        k, k0 = np.asarray(turned.K), np.asarray(original.K)
        # 90 degrees clockwise: fx and fy swap, cx' = (h - 1) - cy, cy' = cx
        assert np.isclose(k[0, 0], k0[1, 1]) and np.isclose(k[1, 1], k0[0, 0])
        assert np.isclose(k[0, 2], original.height - 1 - k0[1, 2])
        assert np.isclose(k[1, 2], k0[0, 2])
        rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        assert np.allclose(np.asarray(turned.R), rz @ np.asarray(original.R), atol=1e-6)


def test_mirrored_dataset_images_are_refused(tmp_path: Path) -> None:
    with pytest.raises(relpose.errors.DatasetError, match="orientation 2") as err:
        relpose.datasets.load(_scene_with(tmp_path, 2))
    assert "dtu_scan24_010.png" in str(err.value)
