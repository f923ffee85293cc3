"""relpose.metrics on inputs at the edges: huge quaternions, zero ground truth, curve bins."""

import numpy as np
import pytest

from relpose import metrics
from relpose.errors import MetricsError


def test_huge_quaternions_are_normalised_not_overflowed():
    # |q|^2 overflows for these: the angle is 90 degrees, not 0.
    assert metrics.rotation_error_deg([1, 0, 0, 0], [1e200, 1e200, 0, 0]) == pytest.approx(90)
    assert metrics.rotation_error_deg([1e308, 1e308, 0, 0], [1, 0, 0, 0]) == pytest.approx(90)
    q = [np.cos(0.05), 0, 0, np.sin(0.05)]
    assert metrics.rotation_error_deg(q, [1e308, 1e308, 0, 0]) == pytest.approx(
        metrics.rotation_error_deg(q, [1, 1, 0, 0])
    )
    assert metrics.translation_angle_error_deg([1e300, 0, 0], [0, 0, 1e300]) == pytest.approx(90)


def test_zero_or_non_finite_ground_truth_is_an_error_not_a_score():
    for bad in ([0, 0, 0, 0], [np.nan, 1, 0, 0], [np.inf, 0, 0, 0]):
        with pytest.raises(MetricsError, match="ground-truth quaternion"):
            metrics.rotation_error_deg([1, 0, 0, 0], bad)
    with pytest.raises(MetricsError, match="ground-truth translation"):
        metrics.translation_angle_error_deg([1, 0, 0], [0, 0, 0])


@pytest.mark.parametrize(
    ("step", "max_deg"),
    [
        (0.5, np.inf),
        (0.5, np.nan),
        (0.5, 0.0),
        (0.5, -10.0),
        (0.0, 10.0),
        (np.inf, 10.0),
        (1e-300, 180.0),
    ],
)
def test_cumulative_curve_bins_are_validated(step, max_deg):
    # max_deg = inf used to raise a PanicException out of the core.
    with pytest.raises(MetricsError, match="cumulative curve"):
        metrics.cumulative_curve(np.array([1.0, 2.0]), step, max_deg)


def test_cumulative_curve_ends_at_max_deg():
    edges, shares = metrics.cumulative_curve(np.array([0.5]), 0.3, 1.0)
    np.testing.assert_allclose(edges, [0.0, 0.3, 0.6, 0.9, 1.0])
    assert shares[-1] == 1.0
