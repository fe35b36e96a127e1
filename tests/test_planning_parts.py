"""The planner's parts: arm profile, corner rounding, exact cached clearance, targets, OMPL search."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models.arm import Arm
from skills.planning.curves import arc_lengths, curvature, resample
from skills.planning.field import LipschitzCache
from skills.planning.fillet import fillet_path
from skills.planning.profile import ArmProfile
from skills.planning.search import SearchProblem, search
from skills.planning.targets import BladeTarget, PoseTarget, TargetError, parse_target


@pytest.fixture(scope="module")
def profile() -> ArmProfile:
    return ArmProfile(Arm.default(), bend_use=0.8)


def test_profile_widest_and_stiffest_part_at_a_path_point(profile: ArmProfile) -> None:
    arm = profile.arm
    L = arm.total_length_mm
    # at full insertion of a 1000 mm path, path point 0 carries the arm's arc L - 1000 = 270 mm: base section 2
    assert profile.section_on_path(np.array([0.0]), 1000.0)[0] == 1
    assert profile.required_distance(np.array([0.0]), 1000.0, 2.0)[0] == pytest.approx(20.0 + 2.0)
    # the path's end carries only the tip
    assert profile.section_on_path(np.array([1000.0]), 1000.0)[0] == arm.n_sections - 1
    assert profile.required_distance(np.array([1000.0]), 1000.0, 2.0)[0] == pytest.approx(6.5 + 2.0)
    # curvature limit: bend_use * (pi/2) / S
    k = profile.curvature_limit_on_path(np.array([1000.0]), 1000.0)[0]
    assert k == pytest.approx(0.8 * (math.pi / 2) / 50.0)
    assert profile.radius_at1(L - 1.0) == pytest.approx(6.5)
    assert profile.radius_at1(10.0) == pytest.approx(20.0)


def test_fillet_rounds_corners_tangentially_within_the_section_limit(profile: ArmProfile) -> None:
    V = np.array([[0.0, 0, 0], [300, 0, 0], [600, 150, 0], [900, 150, 80], [1000, 150, 80]])
    fr = fillet_path(V, profile, preferred_radius_mm=400.0, step_mm=1.0)
    assert fr.ok and len(fr.corners) == 3
    pts = resample(fr.points_mm, 2.0)
    k = curvature(pts)
    u = arc_lengths(pts)
    lim = profile.curvature_limit_on_path(u, float(u[-1]))
    assert np.all(k[1:-1] <= lim[1:-1] * 1.03)
    # tangent continuous: no turn between neighbouring 2 mm chords above 2 mm * kmax
    d = np.diff(pts, axis=0)
    t = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1, 1))
    assert turn.max() < 2.5 * 2.0 * lim.max()
    # starts along +x and ends at the last vertex
    assert np.allclose(pts[0], 0) and np.allclose(pts[-1], V[-1])
    assert np.allclose(t[0], [1, 0, 0], atol=1e-6)


def test_fillet_reports_a_corner_too_tight_for_its_section(profile: ArmProfile) -> None:
    # a 90 deg turn with 20 mm legs near the exit, where a base section (R >= 119 mm) passes
    V = np.array([[0.0, 0, 0], [20, 0, 0], [20, 20, 0], [20, 800, 0]])
    fr = fillet_path(V, profile)
    assert not fr.ok
    bad = [c for c in fr.corners if not c.ok]
    assert bad and bad[0].section <= 2 and bad[0].radius_mm < bad[0].min_radius_mm


def test_lipschitz_cache_answers_exactly() -> None:
    calls = {"n": 0}

    def dist(p: np.ndarray) -> np.ndarray:
        calls["n"] += len(p)
        return 40.0 - np.linalg.norm(p - np.array([100.0, 0.0, 0.0]), axis=1)  # inside a 40 mm ball

    cache = LipschitzCache(dist, cell_mm=3.0, block=4)
    rng = np.random.default_rng(3)
    pts = rng.uniform([60, -40, -40], [140, 40, 40], size=(3000, 3))
    r = rng.uniform(0, 20, size=3000)
    got = np.array([cache.clear(*p, rr) for p, rr in zip(pts, r, strict=True)])
    want = dist(pts) >= r
    assert np.array_equal(got, want)
    assert cache.exact_calls < 3000  # the grid settles most questions


def test_parse_target_operator_forms_and_errors() -> None:
    t = parse_target("blade=ipc_r1/07 span=60% standoff_mm=15")
    assert isinstance(t, BladeTarget) and t.blade == "ipc_r1/07" and t.span_position == pytest.approx(0.6) and t.standoff_mm == 15
    t = parse_target("row=ipc_r2 blade=3 span=0.5")
    assert isinstance(t, BladeTarget) and t.blade == "ipc_r2/03"
    t = parse_target("blade=ipc_r1/00 look=notch")
    assert isinstance(t, BladeTarget) and t.look == "notch" and t.span_position is None
    t = parse_target("tcp_mm=1,2,3 heading=0,0,2 frame=engine")
    assert isinstance(t, PoseTarget) and t.heading == pytest.approx((0, 0, 1)) and t.frame == "engine"
    for bad, words in [
        ("blade=ipc_r1/07", "span"),
        ("blade=ipc_r1/07 span=140%", "0..1"),
        ("blade=7 span=0.5", "row"),
        ("tcp_mm=1,2 heading=1,0,0", "three"),
        ("colour=red", "unknown"),
        ("blade ipc_r1/07", "key=value"),
    ]:
        with pytest.raises(TargetError, match=words):
            parse_target(bad)


def test_ompl_search_threads_a_hole_in_a_wall() -> None:
    def valid(x: float, y: float, z: float) -> bool:
        return not (390 < x < 410 and not (100 < y < 140 and -20 < z < 20))

    prob = SearchProblem(
        np.array([30.0, 0, 0]),
        np.array([[700.0, 50, 30]]),
        valid,
        np.array([-50.0, -300, -300]),
        np.array([900.0, 300, 300]),
        time_s=2.0,
        resolution_mm=0.5,  # the motions are checked as finely as the path is checked below
    )
    res = search(prob)
    assert res.found and res.goal_index == 0
    pts = resample(res.points_mm, 0.5)
    assert np.allclose(pts[0], [30, 0, 0]) and np.allclose(pts[-1], [700, 50, 30])
    assert all(valid(*p) for p in pts)
    crossing = pts[(pts[:, 0] > 390) & (pts[:, 0] < 410)]
    assert len(crossing) and np.all((crossing[:, 1] > 100) & (crossing[:, 1] < 140))


def test_ompl_search_reports_failure_when_walled_off() -> None:
    prob = SearchProblem(
        np.array([30.0, 0, 0]),
        np.array([[700.0, 0, 0]]),
        lambda x, y, z: not (390 < x < 410),
        np.array([-50.0, -100, -100]),
        np.array([900.0, 100, 100]),
        time_s=0.3,
    )
    res = search(prob)
    assert not res.found and len(res.points_mm) == 0 and res.states_checked > 0
