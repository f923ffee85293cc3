"""COLMAP sparse models through the Python package, on the real reconstruction in
tests/fixtures/data/colmap_strecha (pycolmap's model of three Strecha fountain-P11 views), and
COLMAP's mapper on the database `relpose export-colmap` writes (the 49 real DTU scan-24 views
of tests/fixtures/data/dtu_scan24_384)."""

import json
import subprocess

import numpy as np
import pycolmap
import pytest

import relpose
from relpose import datasets, metrics
from relpose.errors import DatasetError


def _rel(scene, a, b):
    va, vb = scene[a], scene[b]
    r = vb.R @ va.R.T
    t = vb.t - r @ va.t
    return r, t / np.linalg.norm(t)


def test_text_and_binary_models_load_alike(data):
    root = data / "colmap_strecha"
    text = datasets.load_colmap(root / "sparse/0")
    binary = datasets.load(root / "sparse/1")
    project = datasets.load(root)
    assert [v.id for v in text] == ["0000", "0001", "0002"] == [v.id for v in binary]
    assert text.name == "colmap_strecha" and project.has_covisibility
    for a, b, c in zip(text, binary, project, strict=True):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.R, c.R)
        assert a.distortion == b.distortion
        assert a.distortion["model"] == "SIMPLE_RADIAL" and a.distortion["names"] == ["k"]
    # COLMAP's principal point (192, 128) is relpose's (191.5, 127.5).
    assert (text[0].K[0, 2], text[0].K[1, 2]) == (191.5, 127.5)


def test_relative_poses_agree_with_the_strecha_ground_truth(data):
    colmap = datasets.load_colmap(data / "colmap_strecha")
    gt = datasets.load(data / "strecha_mini")
    for a, b in [(0, 1), (0, 2), (1, 2)]:
        (rc, tc), (rg, tg) = _rel(colmap, a, b), _rel(gt, a, b)
        angle = np.degrees(np.arccos(np.clip((np.trace(rc.T @ rg) - 1) / 2, -1, 1)))
        assert angle < 2.0, (a, b, angle)
        assert metrics.translation_angle_error_deg(tc, tg) < 5.0


def test_covisibility_pairs(data):
    scene = datasets.load(data / "colmap_strecha")
    frustum = scene.pairs(min_overlap=0.0)
    cov = scene.pairs(min_overlap=0.0, covisibility=True)
    assert [(p["index_a"], p["index_b"]) for p in cov] == [(0, 1), (0, 2), (1, 2)]
    assert all(0 < p["overlap"] <= 1 for p in cov)
    # Same ground truth either way; only the overlap differs.
    for f, c in zip(frustum, cov, strict=True):
        assert f["q"] == c["q"] and f["t"] == c["t"]
    with pytest.raises(ValueError, match="near and far"):
        scene.pairs(covisibility=True, near=1.0, far=2.0)
    with pytest.raises(ValueError, match="points3D"):
        datasets.load(data / "strecha_mini").pairs(covisibility=True)


def test_bad_models_raise_dataset_errors_naming_the_line(tmp_path, data):
    src = data / "colmap_strecha/sparse/0"
    for f in ["cameras.txt", "images.txt", "points3D.txt"]:
        (tmp_path / f).write_text((src / f).read_text())
    cams = tmp_path / "cameras.txt"
    cams.write_text(cams.read_text().replace("SIMPLE_RADIAL", "NO_SUCH_MODEL", 1))
    with pytest.raises(DatasetError, match=r"cameras.txt:4: unknown camera model 'NO_SUCH_MODEL'"):
        datasets.load_colmap(tmp_path)
    with pytest.raises(DatasetError, match="holds no COLMAP model"):
        datasets.load_colmap(tmp_path / "missing")


def test_reader_agrees_with_pycolmap(data):
    for form in ["sparse/0", "sparse/1"]:
        rec = pycolmap.Reconstruction(str(data / "colmap_strecha" / form))
        scene = datasets.load_colmap(data / "colmap_strecha" / form)
        images = sorted(rec.images.values(), key=lambda im: im.image_id)
        assert len(images) == len(scene)
        for im, view in zip(images, scene, strict=True):
            pose = im.cam_from_world()
            np.testing.assert_allclose(view.R, pose.rotation.matrix(), atol=1e-12)
            np.testing.assert_allclose(view.t, pose.translation, atol=1e-12)
            cam = rec.cameras[im.camera_id]
            k = cam.calibration_matrix()
            np.testing.assert_allclose(view.K[:2, :2], k[:2, :2], atol=1e-12)
            np.testing.assert_allclose(view.K[:2, 2], k[:2, 2] - 0.5, atol=1e-12)
            assert view.distortion["coefficients"] == list(cam.params[3:])


def _angle_deg(r):
    return np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


def test_colmap_maps_every_dtu_view_from_the_exported_database(tmp_path, data, cli):
    """relpose's matches alone (no SIFT) are enough for COLMAP's incremental mapper to
    register all 49 views; its relative poses agree with the DTU calibration."""
    scan = data / "dtu_scan24_384"
    pairs = tmp_path / "pairs.json"
    run = lambda *args: subprocess.run(  # noqa: E731
        [str(cli), *map(str, args)], check=True, capture_output=True, text=True
    )
    run("pairs", scan / "scan24_par.txt", "--min-overlap", "0.75", "--out", pairs)
    listed = json.loads(pairs.read_text())
    db = tmp_path / "database.db"
    out = run("export-colmap", "--pairs", pairs, "--out", db)
    assert "49 images (49 with known intrinsics)" in out.stderr, out.stderr
    maps = pycolmap.incremental_mapping(str(db), str(scan / "images"), str(tmp_path / "sparse"))
    assert len(maps) == 1, {i: r.num_reg_images() for i, r in maps.items()}
    rec = maps[0]
    assert rec.num_reg_images() == 49
    pose = {im.name: im.cam_from_world() for im in rec.images.values()}
    roe, rte = [], []
    for p in listed:
        a, b = (pose[p[k].rsplit("/", 1)[-1]] for k in ("image_a", "image_b"))
        r = b.rotation.matrix() @ a.rotation.matrix().T
        t = b.translation - r @ a.translation
        w, x, y, z = p["q"]
        roe.append(_angle_deg(r.T @ pycolmap.Rotation3d(np.array([x, y, z, w])).matrix()))
        rte.append(metrics.translation_angle_error_deg(t / np.linalg.norm(t), np.array(p["t"])))
    # measured 2026-12-25: ROE median 0.15, max 0.5 deg; RTE median 1.9 deg
    assert np.median(roe) < 0.5 and max(roe) < 2.0, (np.median(roe), max(roe))
    assert np.median(rte) < 5.0, np.median(rte)


def test_python_exports_the_same_database(tmp_path, data):
    """`Estimator.export_colmap` is the CLI's export: the same summary, and a database
    pycolmap maps all three Strecha views from."""
    est = relpose.Estimator()
    project = data / "colmap_strecha"
    pairs = datasets.load(project).pairs(min_overlap=0.0)
    db = tmp_path / "database.db"
    s = est.export_colmap(pairs, db, image_root=project / "images")
    assert (s["images"], s["calibrated_images"], s["pairs"]) == (3, 3, 3), s
    assert s["inliers"] <= s["matches"] and len(s["records"]) == 3 and s["turned"] == []
    rec = pycolmap.incremental_mapping(str(db), str(project / "images"), str(tmp_path / "sparse"))
    assert rec[0].num_reg_images() == 3
    with pytest.raises(ValueError, match="not under the image folder"):
        est.export_colmap(pairs, tmp_path / "other.db", image_root=tmp_path)
    assert not (tmp_path / "other.db").exists()
