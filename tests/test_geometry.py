"""The Python face of the core's poses and metrics, checked against numpy and the definitions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import relpose
from relpose import metrics
from relpose.errors import GeometryError, MetricsError, RelposeError


def rot(axis_angle):
    """Rodrigues' formula (test-side reference)."""
    v = np.asarray(axis_angle, float)
    a = np.linalg.norm(v)
    if a < 1e-15:
        return np.eye(3)
    k = v / a
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


def test_relative_pose_normalises_and_exposes_numpy():
    p = relpose.RelativePose([-2.0, 0, 0, 0], [0, 0, 3.0])
    np.testing.assert_array_equal(p.q, [1, 0, 0, 0])
    np.testing.assert_array_equal(p.t, [0, 0, 1])
    np.testing.assert_allclose(p.R, np.eye(3))
    assert p.as_matrix().shape == (4, 4)
    assert "RelativePose(q=" in repr(p)
    with pytest.raises(GeometryError):
        relpose.RelativePose([0, 0, 0, 0], [1, 0, 0])
    with pytest.raises(ValueError):
        relpose.RelativePose([1, 0, 0, 0], [float("nan"), 0, 0])


axis = st.lists(st.floats(-3, 3), min_size=3, max_size=3)
vec = st.lists(st.floats(-5, 5), min_size=3, max_size=3)


@settings(max_examples=50, deadline=None)
@given(axis, vec, axis, vec)
def test_between_matches_the_convention(a1, t1, a2, t2):
    r1, r2 = rot(a1), rot(a2)
    t1, t2 = np.array(t1), np.array(t2)
    c1, c2 = -r1.T @ t1, -r2.T @ t2
    if np.linalg.norm(c1 - c2) < 1e-3:
        return
    p = relpose.RelativePose.between(r1.tolist(), t1.tolist(), r2.tolist(), t2.tolist())
    r = r2 @ r1.T
    t = t2 - r @ t1
    np.testing.assert_allclose(p.R, r, atol=1e-9)
    np.testing.assert_allclose(p.t, t / np.linalg.norm(t), atol=1e-9)
    assert p.q[0] >= 0
    inv = p.inverse()
    np.testing.assert_allclose(inv.R, r.T, atol=1e-9)
    # Composing with the inverse cancels the motion: no translation direction is left.
    with pytest.raises(GeometryError):
        p.compose(inv)
    # Composing the inverse of the inverse gives the pose back.
    np.testing.assert_allclose(inv.inverse().R, p.R, atol=1e-9)
    np.testing.assert_allclose(inv.inverse().t, p.t, atol=1e-9)


def test_metrics_known_values_and_symmetry():
    assert metrics.rotation_error_deg([1, 0, 0, 0], [0, 1, 0, 0]) == pytest.approx(180)
    q = [np.cos(0.05), np.sin(0.05), 0, 0]
    assert metrics.rotation_error_deg([1, 0, 0, 0], q) == pytest.approx(np.degrees(0.1))
    assert metrics.translation_angle_error_deg([1, 0, 0], [0, 0, 2]) == pytest.approx(90)
    qs = np.array([[1.0, 0, 0, 0], q])
    e = metrics.rotation_errors_deg(qs, qs[::-1].copy())
    np.testing.assert_allclose(e, [np.degrees(0.1)] * 2)
    with pytest.raises(ValueError):
        metrics.rotation_errors_deg(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(MetricsError):
        metrics.rotation_error_deg([0, 0, 0, 0], [1, 0, 0, 0])


def test_summary_and_curve():
    s = metrics.summary(np.array([1.0, 3.0, 8.0, 15.0, 25.0, 180.0]))
    assert s["count"] == 6
    assert s["median_deg"] == pytest.approx(11.5)
    assert s["under_10"] == pytest.approx(0.5)
    edges, shares = metrics.cumulative_curve(np.array([0.5, 1.5, 1.5, 9.0]), 1.0, 10.0)
    assert len(edges) == 11 and shares[-1] == 1.0 and shares[2] == 0.75
    assert np.all(np.diff(shares) >= 0)
    with pytest.raises(RelposeError):
        metrics.summary(np.array([]))
