"""The coil model: the bend behind the exit, the spools that take it in, and the exit error (smooth, of the documented size)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models import drum
from skills.models.arm import Arm


def _errors(arm: Arm, feeds: np.ndarray) -> np.ndarray:
    return np.array([drum.exit_error(arm, float(f)) for f in feeds])


def test_the_arm_out_of_the_guide_tilts_it_down_within_the_play(arm: Arm) -> None:
    feeds = np.linspace(0.0, arm.total_length_mm, 1271)
    E = _errors(arm, feeds)
    play = arm.drum.helix_pitch_mm - arm.sections[0].outer_diameter_mm
    lg = drum.guide_length_mm(arm)
    assert np.all(E[:, 0] == 0.0) and np.all(E[:, 2] == 0.0)  # no lateral error: the drum is beside the guide
    assert np.all(E[:, 3] <= 0.0) and np.all(E[:, 1] <= 0.0)  # the weight tilts it down
    assert E[:, 3].min() == pytest.approx(-play / lg, rel=1e-3)  # resting on the walls
    assert E[:, 1].min() == pytest.approx(-play / 2, rel=1e-3)
    assert -1e-3 < drum.exit_error(arm, 0.0).pitch_rad < 0.0  # only the end-effector sticks out
    # more arm out: more moment, more tilt, until the walls stop it
    assert np.all(np.diff(E[:, 3]) <= 1e-15)
    m = [drum.free_arm_moment_nmm(arm, f) for f in feeds]
    assert np.all(np.diff(m) > 0)


def test_the_moment_of_the_arm_out_of_the_guide(arm: Arm) -> None:
    ee = arm.end_effector
    g = 9.80665e-3
    # 10 mm out: the end-effector and 10 mm of the tip section
    tip = arm.sections[-1]
    want = g * (ee.mass_g * (10.0 + 0.5 * ee.length_mm) + tip.mass_g / tip.length_mm * 0.5 * 10.0**2)
    assert drum.free_arm_moment_nmm(arm, 10.0) == pytest.approx(want, rel=1e-12)


def test_errors_are_smooth_in_feed(arm: Arm) -> None:
    feeds = np.linspace(0.0, arm.total_length_mm, 12701)  # 0.1 mm
    E = _errors(arm, feeds)
    slope = np.diff(E, axis=0) / 0.1
    assert np.abs(slope[:, 3]).max() < 2e-3 and np.abs(slope[:, 1]).max() < 0.25
    assert np.abs(np.diff(slope[:, 3])).max() < 1e-4


def test_the_coil_and_the_guide_bend_the_sections_behind_the_exit(arm: Arm) -> None:
    lg = drum.guide_length_mm(arm)
    kappa = drum.coil_curvature_per_mm(arm)
    R, p = arm.drum.coil_radius_mm, arm.drum.helix_pitch_mm
    assert kappa == pytest.approx(R / (R**2 + (p / (2 * math.pi)) ** 2))
    feed = 300.0
    q = drum.coil_bend_q(arm, feed)
    s_exit = arm.total_length_mm - feed
    out = np.asarray(arm.section_starts_mm) >= s_exit
    assert np.all(q[out] == 0.0)
    # the guide's levelling bend adds up to the helix angle, the coil's to its curvature times the arc on the
    # drum, within a joint: the arm bends at its joints, each taking its segment's share
    seg = arm.sections[0].segment_length_mm
    assert q[:, 0].sum() == pytest.approx(-drum.helix_angle_rad(arm), abs=drum.helix_angle_rad(arm) * seg / lg)
    assert q[:, 1].sum() == pytest.approx(-kappa * (s_exit - lg), abs=kappa * seg)
    assert q[0, 1] == pytest.approx(-kappa * arm.sections[0].length_mm)  # wholly on the drum: every joint
    assert np.all(np.abs(q) < arm.joint_limits_rad[:, None])
    # nothing behind the exit once the arm is out
    assert np.all(drum.coil_bend_q(arm, arm.total_length_mm) == 0.0)


def test_a_joint_takes_the_coils_bend_as_it_crosses_the_tangent_point(arm: Arm) -> None:
    lg = drum.guide_length_mm(arm)
    kappa = drum.coil_curvature_per_mm(arm)
    sec = arm.sections[1]
    seg = sec.segment_length_mm
    # a gap-2 pivot of section 2 (the second joint of its first segment): put it at the tangent point
    pivot = arm.section_starts_mm[1] + sec.joint_length_mm + sec.disk_thickness_mm + 0.5 * sec.joint_length_mm
    feed_at = arm.total_length_mm - lg - pivot
    before = drum.coil_bend_q(arm, feed_at + 0.5 * seg)[1, 1]  # the pivot half a segment past the tangent point
    at = drum.coil_bend_q(arm, feed_at)[1, 1]
    after = drum.coil_bend_q(arm, feed_at - 0.5 * seg)[1, 1]
    assert at - after == pytest.approx(0.5 * kappa * seg, rel=1e-9) and before - at == pytest.approx(0.5 * kappa * seg, rel=1e-9)
    # smooth in feed: no step anywhere
    f = np.linspace(0.0, arm.total_length_mm, 25401)
    b = np.array([drum.coil_bend_q(arm, x) for x in f[::20]])
    assert np.abs(np.diff(b, axis=0)).max() < 0.2 * kappa * seg


def test_the_spools_take_in_what_the_coil_takes(arm: Arm) -> None:
    from skills.models import insertion

    stroke = arm.spool.stroke_mm
    for feed in (0.0, 150.0, 527.0, 1000.0):
        q = np.zeros((arm.n_sections, 2))
        q[~insertion.unfed_sections(arm, feed)] = [0.05, -0.1]
        sp = insertion.spools_for(arm, q, feed)
        assert np.abs(sp).max() < stroke  # the paper sizes the stroke for it
        np.testing.assert_allclose(insertion.config_from_spools(arm, sp, feed), q, atol=1e-8)
    # fully coiled: the tip sections' cables run through the whole coil
    sp0 = insertion.spools_for(arm, arm.zero_q(), 0.0)
    assert np.abs(sp0).max() > 50.0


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
    with pytest.raises(ValueError, match="feed_mm"):
        drum.coil_bend_q(arm, float("inf"))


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
