"""Characterisation maths on synthetic data with known answers (ISO 9283 AP/RP, linear fit)."""

from __future__ import annotations

import numpy as np
import pytest

from executive.characterisation.iso9283 import linear_fit, navigation_stats, point_to_polyline_mm, pose_stats


def test_linear_fit_recovers_known_slope_and_r2() -> None:
    x = np.array([50.0, 100.0, 150.0, 200.0])
    y = 0.105 * x + 0.2
    fit = linear_fit(x, y)
    assert fit.slope == pytest.approx(0.105, abs=1e-12)
    assert fit.intercept == pytest.approx(0.2, abs=1e-10)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)


def test_linear_fit_r2_of_noisy_data_matches_hand_value() -> None:
    x = np.array([0.0, 1.0, 2.0])
    y = np.array([0.0, 2.0, 1.0])
    fit = linear_fit(x, y)
    # hand: slope 0.5, intercept 0.5, residuals (-0.5, 1, -0.5), SSres 1.5, SStot 2
    assert fit.slope == pytest.approx(0.5)
    assert fit.intercept == pytest.approx(0.5)
    assert fit.r2 == pytest.approx(1 - 1.5 / 2.0)


@pytest.mark.parametrize("x,y", [([1.0], [2.0]), ([1.0, 1.0], [1.0, 2.0]), ([1.0, np.nan], [1.0, 2.0]), ([1.0, 2.0], [1.0])])
def test_linear_fit_refuses_bad_data(x: list[float], y: list[float]) -> None:
    with pytest.raises(ValueError):
        linear_fit(np.array(x), np.array(y))


def test_pose_stats_known_accuracy_and_repeatability() -> None:
    c = np.array([10.0, 20.0, 30.0])
    offset = np.array([0.3, -0.4, 0.0])  # AP = 0.5
    # attained points on a sphere of radius 0.2 around the mean: l_j = 0.2 exactly, S_l = 0
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    x = c + offset + 0.2 * dirs
    st = pose_stats(c, x)
    assert st.ap_mm == pytest.approx(0.5, abs=1e-12)
    assert st.rp_mm == pytest.approx(0.2, abs=1e-12)
    assert st.n == 6


def test_pose_stats_repeatability_includes_three_sigma() -> None:
    c = np.zeros(3)
    x = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 3.0, 0], [0, -3.0, 0]])
    st = pose_stats(c, x)
    lengths = np.array([1.0, 1.0, 3.0, 3.0])
    expected = lengths.mean() + 3 * lengths.std(ddof=1)
    assert st.rp_mm == pytest.approx(expected)
    assert st.ap_mm == pytest.approx(0.0)


def test_point_to_polyline() -> None:
    poly = np.array([[0.0, 0, 0], [10.0, 0, 0], [10.0, 10.0, 0]])
    d = point_to_polyline_mm(np.array([[5.0, 2.0, 0], [12.0, 5.0, 0], [-3.0, 4.0, 0]]), poly)
    assert d == pytest.approx([2.0, 2.0, 5.0])


def test_navigation_stats_only_counts_path_travelled() -> None:
    path = np.stack([np.linspace(0, 100, 101), np.zeros(101), np.zeros(101)], axis=1)
    arc = np.linspace(0, 100, 101)
    body1 = np.array([[10.0, 1.0, 0.0]])
    body2 = np.array([[50.0, 0.0, 2.0], [90.0, 0.0, 0.0]])  # 90 is beyond insertion 60: 30 mm from the travelled end
    st = navigation_stats([body1, body2], path, np.array([20.0, 60.0]), arc)
    assert st.per_step_max_mm == pytest.approx([1.0, 30.0])
    assert st.max_mm == pytest.approx(30.0)
    assert st.rms_mm == pytest.approx(np.sqrt((1 + 4 + 900) / 3))
