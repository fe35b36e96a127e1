"""Planning on the shipped Trent mock-up: paths to blades that the whole body can follow, and the
reasons targets fail (inside a vane, behind the annulus wall, past the arm's length, no gap)."""

from __future__ import annotations

import math
import types
from pathlib import Path

import numpy as np
import pytest

from skills.models.arm import Arm
from skills.planning import PlanOptions, PoseTarget, parse_target, path_file_text, plan_path
from skills.planning.curves import arc_lengths, curvature
from skills.planning.field import WorldDistance
from skills.planning.profile import ArmProfile
from skills.world import load_world
from skills.world.clearance import Clearance
from skills.world.design import follow_the_leader_body
from skills.world.model import world_from_doc
from skills.yamlio import parse_yaml

MARGIN = 2.0
FAST = PlanOptions(follow=False, time_budget_s=60.0)  # all attempts even on a loaded machine (speed is for bench/)


@pytest.fixture(scope="module")
def dist(world, arm: Arm) -> WorldDistance:  # noqa: ANN001
    return WorldDistance(world, arm)


def _check_followable(world, arm: Arm, result, margin: float = MARGIN) -> None:  # noqa: ANN001
    """Independent checks with the world's own tools: ends, curvature, body clearance over the insertion."""
    pts = result.points_mm
    rep = result.report
    assert rep.ok, rep.reason
    # leaves the exit along +x and ends at the tip disk of the final pose
    assert np.allclose(pts[0], 0.0, atol=1e-6)
    t0 = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
    assert t0 @ np.array([1.0, 0, 0]) > math.cos(math.radians(2.0))
    tip = result.tcp_mm - arm.end_effector.length_mm * result.heading
    assert np.linalg.norm(pts[-1] - tip) < 1e-3
    tn = (pts[-1] - pts[-2]) / np.linalg.norm(pts[-1] - pts[-2])
    assert tn @ result.heading > math.cos(math.radians(5.0))
    u = arc_lengths(pts)
    assert u[-1] <= arm.total_length_mm
    # curvature within what the passing section can hold
    prof = ArmProfile(arm, bend_use=1.0)
    k = curvature(pts)
    assert np.all(k[2:-2] <= prof.curvature_limit_on_path(u, float(u[-1]))[2:-2])
    # the whole tapered body at every 10 mm of an ideal follow-the-leader insertion (the world's model)
    cl = Clearance(world, arm)
    worst = math.inf
    for f in np.append(np.arange(10.0, u[-1], 10.0), u[-1]):
        body, radii, sec = follow_the_leader_body(
            pts, f, arm.total_length_mm, arm.section_starts_mm, arm.section_outer_radii_mm, arm.end_effector.length_mm
        )
        worst = min(worst, cl.check(body, radii, sec).min_mm)
    assert worst >= margin - 1e-6
    assert margin - 1e-6 <= rep.min_clearance_mm <= worst + 0.05  # the planner's own figure is never the optimistic one


@pytest.mark.parametrize(
    "text",
    [
        "blade=ipc_r1/00 look=notch",  # the notched blade
        "blade=ipc_r1/01 span=60%",
        "blade=ipc_r1/35 span=60%",
        "blade=ipc_r1/34 span=50%",
        "blade=ipc_r2/36 span=80%",  # stage 2
        "blade=ipc_r2/00 span=80%",
    ],
)
def test_paths_to_blades_are_followable_by_the_whole_body(world, arm: Arm, dist: WorldDistance, text: str) -> None:  # noqa: ANN001
    target = parse_target(text)
    result = plan_path(world, arm, target, FAST, distance=dist)
    _check_followable(world, arm, result)
    # the camera ends up where the operator asked: 15 mm from the edge point, looking at it
    edge = world.edge_frame(
        target.blade, target.span_position if target.span_position is not None else world.defects_on(target.blade)[0].span_position
    )
    assert np.linalg.norm(edge[:3, 3] - result.tcp_mm) == pytest.approx(target.standoff_mm, abs=1e-6)
    look = (edge[:3, 3] - result.tcp_mm) / target.standoff_mm
    assert look @ result.heading == pytest.approx(1.0, abs=1e-9)


@pytest.mark.timeout(600)  # the first use of TipFollower compiles its solver (minutes on a loaded machine); then ~10 s
def test_notch_path_under_tip_following_keeps_drift_and_body_clearance(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    result = plan_path(world, arm, parse_target("blade=ipc_r1/00 look=notch"), PlanOptions(follow=True, follow_step_mm=8.0), distance=dist)
    rep = result.report
    assert rep.ok, rep.reason
    assert rep.max_drift_mm is not None and rep.max_drift_mm <= 5.0
    assert rep.follow_min_clearance_mm is not None and rep.follow_min_clearance_mm >= MARGIN
    assert result.follow_steps and result.follow_steps[-1].insertion_mm == pytest.approx(rep.length_mm, abs=1e-6)
    # the actual body at the end really is that clear (recomputed with the world's model)
    assert Clearance(world, arm).check(result.follow_steps[-1].backbone_mm).min_mm >= MARGIN


@pytest.mark.timeout(600)  # the first use of TipFollower may compile its solver
@pytest.mark.parametrize(
    "text",
    [
        "blade=ipc_r1/01 span=60%",
        "blade=ipc_r1/35 span=60%",
        "blade=ipc_r1/34 span=50%",
        "blade=ipc_r2/36 span=80%",
        "blade=ipc_r2/00 span=80%",
    ],
)
def test_other_blades_keep_drift_and_body_clearance_under_tip_following(world, arm: Arm, text: str) -> None:  # noqa: ANN001
    # the goal for the notched blade's neighbours and stage 2: drift <= 5 mm at 2 mm steps
    # (a fresh distance grid: the result does not depend on which test ran before)
    result = plan_path(world, arm, parse_target(text), PlanOptions(time_budget_s=60.0), distance=WorldDistance(world, arm))
    rep = result.report
    assert rep.ok, rep.summary()
    assert rep.max_drift_mm is not None and rep.max_drift_mm <= 5.0
    assert rep.follow_min_clearance_mm is not None and rep.follow_min_clearance_mm >= MARGIN - 1e-6
    assert result.follow_steps and max(s.drift_mm for s in result.follow_steps) == pytest.approx(rep.max_drift_mm)


def _drifting_follow(monkeypatch: pytest.MonkeyPatch, drifts: list[float]) -> list[int]:
    """Make the planner's tip-following check report these drifts, one per path it checks."""
    from skills.planning import planner

    calls: list[int] = []

    def fake(result, dist, arm, opt):  # noqa: ANN001, ANN202
        d = drifts[min(len(calls), len(drifts) - 1)]
        calls.append(1)
        rep = result.report
        rep.max_drift_mm, rep.max_tip_error_mm, rep.follow_min_clearance_mm = d, 0.05, 5.0
        result.follow_steps = [types.SimpleNamespace(ok=True, drift_mm=d)]
        if d > opt.drift_limit_mm:
            rep.ok, rep.failure, rep.reason = False, "drift", f"tip-following drift {d:.2f} mm exceeds {opt.drift_limit_mm:g} mm"

    monkeypatch.setattr(planner, "_follow", fake)
    return calls


def test_a_path_that_drifts_over_the_limit_is_replanned(world, arm: Arm, dist: WorldDistance, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    calls = _drifting_follow(monkeypatch, [6.2, 3.1])
    result = plan_path(world, arm, parse_target("blade=ipc_r1/34 span=50%"), PlanOptions(time_budget_s=60.0), distance=dist)
    assert len(calls) == 2, "the drifting path was not replanned"
    assert result.report.ok and result.report.max_drift_mm == 3.1
    assert result.report.plans_refused == 1
    assert "1 earlier path(s) refused under tip-following" in result.report.summary()


def test_when_every_path_drifts_the_least_drifting_one_is_reported(
    world, arm: Arm, dist: WorldDistance, monkeypatch: pytest.MonkeyPatch
) -> None:  # noqa: ANN001
    calls = _drifting_follow(monkeypatch, [6.2, 5.4, 7.0])
    opt = PlanOptions(time_budget_s=60.0, attempts=2)
    result = plan_path(world, arm, parse_target("blade=ipc_r1/34 span=50%"), opt, distance=dist)
    assert len(calls) == 3  # every attempt of the schedule (2 + the wider last one)
    rep = result.report
    assert not rep.ok and rep.failure == "drift" and rep.max_drift_mm == 5.4
    assert "5.40 mm exceeds 5 mm" in rep.reason and rep.plans_refused == 2
    assert len(result.points_mm) > 0  # the path is there to look at, with its figures


def test_target_inside_a_vane_fails_naming_it(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    row = world.row("igv")
    mid = np.array([[21.0, float(row.aerofoil.camber_n(np.array([21.0]))[0]), 0.5 * row.span_mm]])
    p = world.to_base(world.blade_local_to_engine("igv/00", mid))[0]
    res = plan_path(world, arm, PoseTarget(tuple(p), (1.0, 0.0, 0.0)), FAST, distance=dist)
    assert not res.report.ok and res.report.failure == "target_inside_material"
    assert "igv/00" in res.report.reason and "inside" in res.report.reason
    assert len(res.points_mm) == 0


def test_target_behind_the_annulus_wall_fails(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    p = world.to_base(np.array([[1090.0, 0.0, 520.0]]))[0]  # casing radius there is ~499 mm
    res = plan_path(world, arm, PoseTarget(tuple(p), (1.0, 0.0, 0.0)), FAST, distance=dist)
    assert not res.report.ok and res.report.failure == "target_outside_gas_path"
    assert "annulus wall" in res.report.reason and "annulus/outer" in res.report.reason


def test_target_past_the_arm_length_fails(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    res = plan_path(world, arm, parse_target("blade=ipc_r2/06 span=50%"), FAST, distance=dist)
    assert not res.report.ok and res.report.failure == "target_unreachable"
    assert f"{arm.total_length_mm:.0f} mm" in res.report.reason
    assert res.report.plan_s < 10.0


def test_no_gap_wide_enough_fails_with_the_reason(arm: Arm) -> None:
    text = Path(load_world().source).read_text()
    # 110 inlet guide vanes instead of 52: their passages are narrower than the 13 mm tip plus margins
    crowded = world_from_doc(
        parse_yaml(text.replace("count: 52\n    axial_position_mm: 1042.0", "count: 110\n    axial_position_mm: 1042.0"), "crowded.yaml")
    )
    assert crowded.row("igv").count == 110
    res = plan_path(
        crowded, arm, parse_target("blade=ipc_r1/00 look=notch cone_deg=0"), PlanOptions(follow=False, search_time_s=1.0, attempts=1)
    )
    assert not res.report.ok
    assert res.report.failure in ("no_gap", "target_blocked")
    assert ("no gap" in res.report.reason) or ("no room" in res.report.reason)


def test_path_file_loads_with_the_solvers_reader(world, arm: Arm, dist: WorldDistance, tmp_path: Path) -> None:  # noqa: ANN001
    from skills.models.paths import load_path

    res = plan_path(world, arm, parse_target("blade=ipc_r1/01 span=60%"), FAST, distance=dist)
    assert res.report.ok
    f = tmp_path / "p.yaml"
    f.write_text(path_file_text(res, name="p"))
    spec = load_path(f)
    assert spec.length_mm == pytest.approx(res.report.length_mm, abs=1.0)
    assert np.linalg.norm(spec.points_mm(2.0)[-1] - res.points_mm[-1]) < 0.5


def test_tool_pose_target_in_the_engine_frame(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    # the camera pose in front of blade 34's edge, given as a tool pose in the engine frame
    edge = world.edge_frame("ipc_r1/34", 0.5, base=False)
    axis = np.array([1.0, 0.0, 0.0])
    tcp_e = edge[:3, 3] - 15.0 * axis
    res = plan_path(world, arm, PoseTarget(tuple(tcp_e), tuple(axis), frame="engine"), FAST, distance=dist)
    _check_followable(world, arm, res)
    assert np.allclose(res.tcp_mm, world.to_base(tcp_e[None])[0], atol=1e-6)
    assert np.allclose(res.heading, world.base_from_engine[:3, :3] @ axis, atol=1e-9)
