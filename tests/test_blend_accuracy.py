"""Blend accuracy (issue 7's 0.02 mm goal) and the edge-location bias behind it (issue 6).

The error of a blend splits into (a) the cut itself: the true edge left in the simulated
blade's material against the plan, and (b) the measurement: what ``verify_blend`` reports
against what is really there. Both are held here at 0.02 mm on the in-process simulator
(:class:`tests.fakes.SimFakeLink`: the model's own arm shape, the world's cameras and material),
starting at the stand-off in front of the notched blade (the insertion record of a
tip-following plan of the shipped path, computed once). Also: the stereo pair places the
undamaged leading edge where it is (the bias that made every blend 0.04 mm too deep), and a
cut that is off the plan is seen as off.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
import pytest

from executive.clock import MissionClock
from executive.mission import load_mission
from executive.runner import Executive
from executive.tree import build_tree, render
from skills import blendplan as bp
from skills.blend import edge_frame
from skills.inspect import defect_record
from skills.motion import FEED_KEY, Q_KEY, RECORD_KEY, InsertionRecord, tcp_pose_base
from skills.verify_blend import PROBE_MM, compare_profiles, measured_profile, plan_from_record
from skills.world import load_world
from skills.world.cameras import Renderer
from skills.world.material import BladeMaterial
from skills.world.measure import expected_measurement, measure_defect
from tests.fakes import SimFakeLink, lockstep_executor

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
GOAL_MM = 0.02


@pytest.fixture(scope="module")
def world() -> Any:
    return load_world()


def _link(st: dict[str, Any], world: Any) -> tuple[SimFakeLink, dict[str, Any]]:
    from skills.cables import spool_positions

    arm = st["arm"]
    feed, q = st["record"][-1]
    link = SimFakeLink(arm, world)
    link.spools = link.spool_target = spool_positions(arm, q)
    link.feed = link.feed_target = feed
    rec = InsertionRecord((f, q) for f, q in st["record"] if f >= feed - 40.0)
    return link, {Q_KEY: q.copy(), FEED_KEY: feed, RECORD_KEY: rec}


def _mission(tmp_path: Path, to_feed_mm: float) -> Path:
    text = textwrap.dedent(
        f"""\
        mission: blend_accuracy
        robot: {MISSIONS / "robots/slender_25dof.yaml"}
        world: {MISSIONS / "worlds/trent_ipc_mockup.yaml"}
        blackboard: {{blend_verified: false}}
        tree:
          sequence:
            name: repair
            children:
              - inspect: {{blade: ipc_r1/00}}
              - blend: {{limit_depth_mm: 1.5, limit_length_mm: 10.0, depth_per_pass_mm: 0.3, cut_speed_mm_s: 1.0}}
              - verify_blend: {{max_error_mm: {GOAL_MM}}}
              - retract: {{to_feed_mm: {to_feed_mm}}}
        """
    )
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


def test_the_pair_places_the_undamaged_edge_where_it_is(at_standoff: dict[str, Any], world: Any) -> None:
    """The measured edge line, less its silhouette offset, is the true leading edge (it was
    0.043 mm into the chord at 15 mm), and the notch reads its true depth and length."""
    arm = at_standoff["arm"]
    feed, q = at_standoff["record"][-1]
    (d,) = world.defects
    span = world.row(d.blade.split("/")[0]).span_mm
    sp = Renderer(world, arm.end_effector.cameras).render_stereo(tcp_pose_base(arm, q, feed), seed=3)
    m = measure_defect(
        sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    fr = edge_frame(defect_record(m), world, arm)
    true_edge = world.to_base(world.blade_local_to_engine(d.blade, np.array([[0.0, 0.0, m.span_position * span]])))
    v_true = float(fr.to_edge(true_edge)[0, 1])  # the true edge along the chord, from the blend's origin
    assert abs(v_true) <= 0.005
    assert m.edge_offset_mm > 0.03  # the silhouette of the round nose lies well inside the apex
    assert abs(m.depth_mm - d.depth_mm) <= GOAL_MM
    assert abs(m.length_mm - d.width_mm) <= 0.03


def test_blend_at_the_standoff_is_within_002_mm_true_and_measured(at_standoff: dict[str, Any], world: Any, tmp_path: Path) -> None:
    """inspect -> blend -> verify_blend (max 0.02 mm) -> retract: (a) the material left vs the
    plan and (b) the re-measured profile vs the material are each within 0.02 mm."""
    link, bb = _link(at_standoff, world)
    to = bb[FEED_KEY] - 30.0
    m = load_mission(_mission(tmp_path, to))
    root = build_tree(m.root)
    clock = MissionClock("lockstep", m.tick_hz, source=lambda: link.t)
    ex = Executive(root, link, clock, arm=m.arm, world=m.world, blackboard={**m.blackboard, **bb}, heartbeat_s=None)
    # The in-process pack steps in microseconds: without this the tick loop can starve the
    # measuring worker of the GIL and run mission time out (CI did: 200 000 ticks in inspect).
    lockstep_executor(ex, link)
    res = ex.run(max_ticks=200_000)
    assert res.outcome == "succeeded", f"{res.outcome}: {res.reason}\n{render(root)}"
    S = py_trees.blackboard.Blackboard.storage
    plan = plan_from_record(S["/blend_result"])
    check = S["/blend_check"]
    # (a) the cut: the blade's true edge against the plan, over the blend's length
    u, depth = link.env.materials["ipc_r1/00"].edge_profile(plan.span_position)
    true_err = bp.profile_error_mm(plan, u, depth)
    # (b) the measurement: verify's own figures
    measured_err = float(S["/blend_error_mm"])
    print(f"blend: true error {true_err:.4f} mm, measured {measured_err:.4f} mm; check {check}")
    assert true_err <= GOAL_MM
    assert measured_err <= GOAL_MM
    assert float(check["error_vs_plan_mm"]) <= GOAL_MM  # where the cameras resolve the edge
    assert float(check["resolved_fraction"]) >= 0.6  # 70-80 % of the rows here: the blind ends are the rest
    assert S["/blend_verified"] is True
    assert link.env.materials["ipc_r1/00"].version > 0  # material was removed
    assert link.feed == pytest.approx(to, abs=0.1)  # and the arm retracted 30 mm


def test_a_cut_off_the_plan_is_seen_off_the_plan(at_standoff: dict[str, Any], world: Any) -> None:
    """The comparison with the image of the plan does not hide an error: a blend cut 0.05 mm
    deeper than planned reads 0.04-0.08 mm off, the planned cut within 0.02 mm."""
    arm = at_standoff["arm"]
    feed, q = at_standoff["record"][-1]
    (d,) = world.defects
    span = world.row(d.blade.split("/")[0]).span_mm
    plan = bp.plan_blend(d.depth_mm, d.width_mm, d.span_position, ratio=4.0, cleanup_margin_mm=0.1)
    r = Renderer(world, arm.end_effector.cameras)
    w_c = plan.span_position * span
    uu = np.linspace(-0.5 * plan.length_mm - 0.5, 0.5 * plan.length_mm + 0.5, 3001)
    out = {}
    for extra in (0.0, 0.05):
        mat = BladeMaterial(world, d.blade)
        mat.set_profile(w_c + uu, bp.arc_depth_mm(plan, uu, plan.depth_mm + extra))
        sp = r.render_stereo(tcp_pose_base(arm, q, feed), blade_state={d.blade: mat}, seed=7)
        m = measure_defect(
            sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
        )
        e = expected_measurement(world, d.blade, sp.left_pose, sp.intrinsics, sp.baseline_mm, w_c + uu, bp.arc_depth_mm(plan, uu))
        pr = expected_measurement(
            world, d.blade, sp.left_pose, sp.intrinsics, sp.baseline_mm, w_c + uu, bp.arc_depth_mm(plan, uu, plan.depth_mm + PROBE_MM)
        )
        assert e is not None and pr is not None
        got = compare_profiles(plan, measured_profile(m, plan, span), measured_profile(e, plan, span), measured_profile(pr, plan, span))
        out[extra] = got
    print(out)
    assert out[0.0]["error_mm"] <= GOAL_MM and out[0.0]["error_vs_plan_mm"] <= GOAL_MM
    # 0.05 mm everywhere the edge is resolved (the deeper arc also runs a little wider, into the
    # plan's unresolved ends): verify at 0.02 mm refuses it
    assert 0.04 <= out[0.05]["error_vs_plan_mm"] <= 0.075
    assert 0.04 <= out[0.05]["error_mm"] <= 0.08
