"""Tip-following: the paper's Trent path is followed within the goals, and failures are clear."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skills.models import drum, kinematics
from skills.models.arm import Arm
from skills.models.paths import load_path, path_from_segments
from skills.solvers.tip_follower import FollowStep, TipFollower, body_world, drift_mm, path_from_configuration

TRENT = Path(__file__).resolve().parents[1] / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


@pytest.fixture(scope="module")
def trent_plan(arm: Arm) -> list[FollowStep]:
    return TipFollower(arm, 2.0).plan(load_path(TRENT).points_mm(2.0))


def test_trent_path_meets_the_goals(trent_plan: list[FollowStep]) -> None:
    assert len(trent_plan) == 581
    assert all(s.ok for s in trent_plan)
    assert trent_plan[-1].insertion_mm == pytest.approx(1161.0, abs=1e-3)
    assert max(s.drift_mm for s in trent_plan) <= 5.0
    assert max(s.tip_error_mm for s in trent_plan) <= 0.1


def test_drift_does_not_grow_with_insertion(trent_plan: list[FollowStep]) -> None:
    # follow-the-leader: the body stays where the tip went, so a path point's distance to the
    # body at the end of the insertion is no worse than it was soon after the tip passed it
    last = trent_plan[-1]
    pts = np.array([s.target_mm for s in trent_plan])
    _d, per_point_end = drift_mm(pts, last.backbone_mm)
    assert per_point_end.max() <= 5.0
    # no accumulation: over every stretch of 100 steps the drift stays within the goal, and
    # the last stretch is no worse than 1.5x the mid-path one (the growth that remains comes
    # from the longer proximal sections reaching the bends, see docs/solvers.md)
    d = np.array([s.drift_mm for s in trent_plan])
    windows = [d[i : i + 100].max() for i in range(0, len(d), 100)]
    assert max(windows) <= 5.0
    assert windows[-1] <= 1.5 * windows[len(windows) // 2]
    # the exit region (first 100 mm of path) stays followed all the way in
    near = pts[:50]
    for st in trent_plan[100::100]:
        assert drift_mm(near, st.backbone_mm)[0] <= 3.0


def _max_drift_by_exit_section(arm: Arm, steps: list[FollowStep]) -> dict[int, float]:
    """The largest drift while each section straddles the guide exit (the one held straight inside)."""
    f = np.array([s.insertion_mm for s in steps])
    d = np.array([s.drift_mm for s in steps])
    k = np.searchsorted(arm.section_starts_mm, arm.total_length_mm - f, side="right") - 1
    return {int(j): float(d[k == j].max()) for j in np.unique(k)}


def test_drift_is_set_by_the_section_at_the_exit_not_by_insertion(arm: Arm) -> None:
    # a long constant-curvature arc from the exit: the geometry is the same at every insertion,
    # except for which section straddles the exit (straight inside the guide, curved outside,
    # one curvature for both). The drift is that section's kappa l^2 / ~18 at any insertion: equal
    # sections give equal drift early and late, which fails if anything accumulates with insertion
    kappa = np.radians(90.0) / 1200.0
    steps = TipFollower(arm, 2.0).plan(path_from_segments([{"arc": {"angle_deg": 90, "length_mm": 1200, "toward": [0, 0, 1]}}]))
    assert all(s.ok for s in steps) and len(steps) == 600
    by = _max_drift_by_exit_section(arm, steps)
    lengths = arm.section_lengths_mm
    for j, d in by.items():
        assert 0.04 <= d / (kappa * lengths[j] ** 2) <= 0.07, (j, d)
    # the three base sections (149 mm) straddle the exit over the last 380 mm of insertion,
    # the three 122 mm ones before them: the last of each group drifts no more than the first
    assert by[0] <= 1.08 * by[2]
    assert by[3] <= 1.08 * by[5]
    # and the body does not lag: the same step solved without the closeness term (to its own
    # optimum) drifts as much, to 0.05 mm, early and late
    _check_no_lag(arm, steps, [150, 300, 450, 599])


def _check_no_lag(arm: Arm, steps: list[FollowStep], idx: list[int]) -> None:
    tf = TipFollower(arm, 2.0)
    pts_all = np.vstack([np.zeros(3), [s.target_mm for s in steps]])
    tf.start(pts_all)
    for i in idx:
        st = steps[i]
        q = st.q.reshape(-1).copy()
        for _ in range(20):  # proximal iterations: q_prev = q removes the closeness term at the fixed point
            q, _tip, bb, *_ = tf.solve_at(st.insertion_mm, st.target_mm, q, q)
        pts = pts_all[: i + 2]
        assert st.drift_mm <= drift_mm(pts, bb)[0] + 0.05, i


def test_trent_drift_is_what_the_section_at_the_exit_forces(arm: Arm, trent_plan: list[FollowStep]) -> None:
    # the Trent path's first arc (19 deg over 132 mm) starts at the exit: every section crosses
    # it, and the drift while a section straddles the exit is its kappa l^2 / 13-21, the same
    # law as on the constant-curvature arc; the growth along the path is the sections' lengths
    # (50 mm at the tip, 149 mm at the base), not insertion
    kappa = np.radians(19.0) / 132.0
    by = _max_drift_by_exit_section(arm, trent_plan)
    for j, d in by.items():
        assert d <= 0.075 * kappa * arm.section_lengths_mm[j] ** 2, (j, d)
    assert by[0] <= by[2]  # the last base section to straddle drifts no more than the first
    _check_no_lag(arm, trent_plan, [100, 300, 500, 580])


def test_reported_drift_is_the_paper_measure(arm: Arm, trent_plan: list[FollowStep]) -> None:
    st = trent_plan[400]
    pts = np.vstack([np.zeros(3), np.array([s.target_mm for s in trent_plan[:401]])])
    exact, _ = drift_mm(pts, st.backbone_mm)  # every segment searched
    assert st.drift_mm == pytest.approx(exact, abs=1e-9)
    # and the backbone is the kinematic model's body at that feed
    np.testing.assert_allclose(st.backbone_mm, body_world(arm, st.q, st.insertion_mm), atol=1e-9)


def test_sections_behind_the_exit_stay_straight(trent_plan: list[FollowStep], arm: Arm) -> None:
    ends = arm.section_starts_mm + arm.section_lengths_mm
    for st in trent_plan[::25]:
        behind = ends <= arm.total_length_mm - st.insertion_mm
        assert np.all(st.q[behind] == 0.0)
        assert np.all(np.abs(st.q) <= arm.joint_limits_rad[:, None])


def test_fifo_matches_the_whole_plan(arm: Arm, trent_plan: list[FollowStep]) -> None:
    tf = TipFollower(arm, 2.0)
    tf.start(load_path(TRENT).points_mm(2.0))
    got = [tf.next() for _ in range(30)]
    for a, b in zip(got, trent_plan[:30], strict=True):
        assert a is not None
        np.testing.assert_allclose(a.q, b.q, atol=1e-12)


def test_endoscope_mode_extends_straight_from_the_tip(arm: Arm) -> None:
    tf = TipFollower(arm, 2.0)
    tf.start(path_from_segments([{"arc": {"angle_deg": 10, "length_mm": 100, "toward": [0, 0, 1]}}]))
    first = list(tf)
    assert first[-1].insertion_mm == pytest.approx(100.0, abs=1e-6) and tf.done
    h = np.array([np.cos(np.radians(10)), 0.0, np.sin(np.radians(10))])
    tf.extend_straight(h, 60.0)
    more = list(tf)
    assert len(more) == 30 and all(s.ok for s in more)
    np.testing.assert_allclose(more[-1].target_mm, first[-1].target_mm + 60.0 * h, atol=1e-3)
    assert more[-1].tip_error_mm <= 0.1
    assert max(s.drift_mm for s in more) <= 2.0


def test_endoscope_from_the_current_shape(arm: Arm) -> None:
    tf = TipFollower(arm, 2.0)
    tf.start(None, arm.zero_q(), 0.0)
    assert tf.done
    tf.extend_straight([1, 0, 0], 20.0)
    steps = list(tf)
    assert len(steps) == 10 and steps[-1].tip_error_mm < 1e-6


def test_desired_final_configuration_is_reached(arm: Arm) -> None:
    qf = arm.zero_q()
    qf[9:] = [[0.15, 0.05], [0.1, -0.1], [0.05, 0.1]]
    feed = 150.0
    spec = path_from_configuration(arm, qf, feed)
    steps = TipFollower(arm, 2.0).plan(spec)
    assert all(s.ok for s in steps)
    fin = steps[-1]
    assert fin.insertion_mm == pytest.approx(feed, abs=0.1)
    want = body_world(arm, qf, feed)
    out = kinematics.backbone_layout(arm)[1] >= arm.total_length_mm - feed
    assert np.abs(fin.backbone_mm[out] - want[out]).max() < 2.0


def test_exit_transform_is_corrected(arm: Arm) -> None:
    path = load_path(TRENT).points_mm(2.0)[:201]

    def T(f: float) -> np.ndarray:
        return drum.exit_transform(arm, f)

    steps = TipFollower(arm, 2.0, exit_transform=T).plan(path)
    assert all(s.ok for s in steps)
    assert max(s.tip_error_mm for s in steps) <= 0.1
    assert max(s.drift_mm for s in steps) <= 5.0
    # the body really starts from the transformed exit
    st = steps[-1]
    np.testing.assert_allclose(st.backbone_mm, body_world(arm, st.q, st.insertion_mm, T(st.insertion_mm)), atol=1e-9)


def test_beyond_the_arms_length_fails_clearly(arm: Arm) -> None:
    tf = TipFollower(arm, 10.0)
    steps = tf.plan(path_from_segments([{"line": {"length_mm": 1300}}]))
    assert not steps[-1].ok and all(s.ok for s in steps[:-1])
    assert "beyond the arm's length" in steps[-1].reason and f"step {len(steps)}" in steps[-1].reason
    assert tf.next() is None


def test_too_sharp_a_bend_fails_clearly(arm: Arm) -> None:
    spec = path_from_segments([{"line": {"length_mm": 200}}, {"arc": {"angle_deg": 179, "length_mm": 60, "toward": [0, 1, 0]}}])
    steps = TipFollower(arm, 2.0).plan(spec)
    bad = steps[-1]
    assert not bad.ok and bad.insertion_mm < 260
    assert bad.reason.startswith(f"step {len(steps)} ")
    assert "limit" in bad.reason or "cannot take" in bad.reason


def test_bad_arguments_are_refused(arm: Arm) -> None:
    with pytest.raises(ValueError, match="step_mm"):
        TipFollower(arm, 0.0)
    tf = TipFollower(arm, 2.0)
    with pytest.raises(ValueError, match="feed0_mm"):
        tf.start(np.zeros((2, 3)) + [[0, 0, 0], [5, 0, 0]], None, -1.0)
    with pytest.raises(ValueError, match="heading"):
        tf.extend_straight([0, 0, 0], 10.0)
