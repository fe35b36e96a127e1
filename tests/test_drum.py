"""The coil model: exit errors are smooth in feed, of the documented size, and vanish off the drum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models import drum
from skills.models.arm import Arm


def _errors(arm: Arm, feeds: np.ndarray) -> np.ndarray:
    return np.array([drum.exit_error(arm, float(f)) for f in feeds])


def test_magnitudes_are_a_mm_and_mrad_scale(arm: Arm) -> None:
    E = _errors(arm, np.linspace(0.0, arm.total_length_mm, 1271))
    play = arm.drum.helix_pitch_mm - arm.sections[0].outer_diameter_mm
    assert np.abs(E[:, 0]).max() == pytest.approx(play / 2, rel=1e-3)  # lateral reaches half the play
    assert 0.5 * play / 2 < np.abs(E[:, 1]).max() <= play / 2
    assert 1e-3 < np.abs(E[:, 2]).max() < 2e-2
    assert 1e-3 < np.abs(E[:, 3]).max() < 2e-2
    # the drum is on the -y side: the straddling section pulls the exit toward it; the helix lifts it
    assert (E[:, 0] <= 0).all() and (E[:, 1] >= 0).all()


def test_errors_are_smooth_in_feed(arm: Arm) -> None:
    feeds = np.linspace(0.0, arm.total_length_mm, 12701)  # 0.1 mm
    E = _errors(arm, feeds)
    slope = np.diff(E, axis=0) / 0.1
    # C1: slopes are bounded and change little from one 0.1 mm step to the next
    assert np.abs(slope[:, 0]).max() < 0.05
    assert np.abs(np.diff(slope[:, 0])).max() < 1e-3


def test_zero_when_a_section_boundary_is_at_the_tangent_point(arm: Arm) -> None:
    lg = drum.guide_length_mm(arm)
    for start in arm.section_starts_mm[1:]:
        feed = arm.total_length_mm - lg - start
        dy, _dz, yaw, _pitch = drum.exit_error(arm, feed)
        assert abs(dy) < 1e-9 and abs(yaw) < 1e-9


def test_no_error_once_the_whole_arm_is_off_the_drum(arm: Arm) -> None:
    feed = arm.total_length_mm - drum.guide_length_mm(arm) + 1.0
    assert drum.exit_error(arm, feed) == (0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(drum.exit_transform(arm, feed), np.eye(4))


def test_transform_matches_the_errors(arm: Arm) -> None:
    feed = 400.0
    dy, dz, yaw, pitch = drum.exit_error(arm, feed)
    T = drum.exit_transform(arm, feed)
    np.testing.assert_allclose(T[:3, 3], [0.0, dy, dz])
    h = T[:3, 0]
    assert math.atan2(h[1], h[0]) == pytest.approx(yaw, abs=1e-12)
    assert math.asin(h[2]) == pytest.approx(pitch, abs=1e-12)
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_zero_play_means_no_error(arm: Arm) -> None:
    assert drum.exit_error(arm, 300.0, play=0.0) == (0.0, 0.0, 0.0, 0.0)


def test_non_finite_feed_is_refused(arm: Arm) -> None:
    with pytest.raises(ValueError, match="feed_mm"):
        drum.exit_error(arm, float("nan"))


def test_coil_centreline_lies_on_the_guide_and_the_drum(arm: Arm) -> None:
    feed = 300.0
    s = np.linspace(0.0, arm.total_length_mm, 200)
    P = drum.coil_centreline(arm, feed, s)
    s_exit = arm.total_length_mm - feed
    lg = drum.guide_length_mm(arm)
    out = s >= s_exit
    assert np.isnan(P[out]).all()
    guide = (s < s_exit) & (s >= s_exit - lg)
    np.testing.assert_allclose(P[guide, 1:], 0.0)
    coil = s < s_exit - lg
    r = np.hypot(P[coil, 0] + lg, P[coil, 1] + arm.drum.coil_radius_mm)
    np.testing.assert_allclose(r, arm.drum.coil_radius_mm, rtol=1e-12)
    # the helix descends one pitch per turn
    turns = (s_exit - lg - s[coil]) / (2 * math.pi * arm.drum.coil_radius_mm)
    np.testing.assert_allclose(P[coil, 2], -arm.drum.helix_pitch_mm * turns)
