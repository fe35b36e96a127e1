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
from skills.behaviours.blend import edge_frame
from skills.behaviours.inspect import defect_record
from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY, InsertionRecord
from skills.behaviours.verify_blend import compare_with_plan, plan_from_record
from skills.models import blendplan as bp
from skills.models.insertion import tcp_pose_base
from skills.world.cameras import Renderer
from skills.world.material import BladeMaterial
from skills.world.measure import measure_defect
from tests.support.fakes import SimFakeLink, lockstep_executor

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
GOAL_MM = 0.02


def _link(st: dict[str, Any], world: Any) -> tuple[SimFakeLink, dict[str, Any]]:
    from skills.models.insertion import spools_for

    arm = st["arm"]
    feed, q = st["record"][-1]
    link = SimFakeLink(arm, world)
    link.spools = link.spool_target = spools_for(arm, q, feed)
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
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    span = world.row(d.blade.split("/")[0]).span_mm
    sp = Renderer(world, arm.end_effector.cameras).render_stereo(tcp_pose_base(arm, q, feed), seed=3)
    m = measure_defect(
        sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    fr = edge_frame(defect_record(m), world, arm)
    true_edge = world.to_base(world.blade_local_to_engine(d.blade, np.array([[0.0, 0.0, m.span_position * span]])))
    v_true = float(fr.to_edge(true_edge)[0, 1])  # the true edge along the chord, from the blend's origin
    assert abs(v_true) <= 0.005
    # the pair does not see the apex: row by row it places the undamaged edge up to 0.06 mm off it
    # (here 0.06 mm inside on one side of the notch and 0.01 mm outside on the other, where the
    # meshed nose shows the cameras other facets; the measurement takes each row against its own)
    assert np.max(np.abs(m.profile_silhouette_mm)) > 0.03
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


def _measure_cut(at_standoff: dict[str, Any], world: Any, extra_mm: float, feed_offset_mm: float = 0.0, seed: int = 7) -> dict[str, float]:
    """verify's comparison (:func:`compare_with_plan`) of a blend cut ``extra_mm`` deeper than
    the plan for the shipped notch, imaged from the stand-off moved ``feed_offset_mm``."""
    arm = at_standoff["arm"]
    feed, q = at_standoff["record"][-1]
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    span = world.row(d.blade.split("/")[0]).span_mm
    plan = bp.plan_blend(d.depth_mm, d.width_mm, d.span_position, ratio=4.0, cleanup_margin_mm=0.1)
    w_c = plan.span_position * span
    uu = np.linspace(-0.5 * plan.length_mm - 0.5, 0.5 * plan.length_mm + 0.5, 3001)
    mat = BladeMaterial(world, d.blade)
    mat.set_profile(w_c + uu, bp.arc_depth_mm(plan, uu, plan.depth_mm + extra_mm))
    sp = Renderer(world, arm.end_effector.cameras).render_stereo(
        tcp_pose_base(arm, q, feed + feed_offset_mm), blade_state={d.blade: mat}, seed=seed
    )
    m = measure_defect(
        sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    got = compare_with_plan(world, d.blade, m, (sp.left_pose, sp.right_pose, sp.intrinsics), plan, span)
    assert got is not None and got[1] == "profile against the image of the plan"
    return got[0]


def test_a_cut_off_the_plan_is_seen_off_the_plan(at_standoff: dict[str, Any], world: Any) -> None:
    """The comparison with the image of the plan does not hide an error: a blend cut 0.05 mm
    deeper than planned reads 0.04-0.08 mm off, the planned cut within 0.02 mm."""
    out = {extra: _measure_cut(at_standoff, world, extra) for extra in (0.0, 0.05)}
    print(out)
    assert out[0.0]["error_mm"] <= GOAL_MM and out[0.0]["error_vs_plan_mm"] <= GOAL_MM
    # 0.05 mm everywhere the edge is resolved (the deeper arc also runs a little wider, into the
    # plan's unresolved ends): verify at 0.02 mm refuses it
    assert 0.04 <= out[0.05]["error_vs_plan_mm"] <= 0.075
    assert 0.04 <= out[0.05]["error_mm"] <= 0.08


def test_rows_at_the_notch_threshold_do_not_fail_a_perfect_cut(at_standoff: dict[str, Any], world: Any) -> None:
    """From 0.2 mm past the stand-off, toward the blend's ends a few rows' set-back lies at the
    notch threshold: the real pair and the image of the plan classed them apart (the image's
    threshold came from its own, noiseless edge), a step of the silhouette offset in the
    averaged profile, and a perfect cut read 0.017 mm off (0.003 mm from most stand-offs; the
    one refusal of a 50-demo soak read 0.021). The image of the plan now uses the real
    measurement's threshold, and rows whose averaging window is not clearly past it are not
    compared; a cut 0.03 mm too deep or too shallow is still refused from there."""
    perfect = _measure_cut(at_standoff, world, 0.0, feed_offset_mm=0.2, seed=1)
    deep = _measure_cut(at_standoff, world, 0.03, feed_offset_mm=0.2, seed=1)
    shallow = _measure_cut(at_standoff, world, -0.03, feed_offset_mm=0.2, seed=1)
    print({"perfect": perfect, "deep": deep, "shallow": shallow})
    assert perfect["error_mm"] <= 0.01
    assert perfect["resolved_fraction"] >= 0.5
    assert deep["error_mm"] > GOAL_MM and shallow["error_mm"] > GOAL_MM


def test_clean_rows_need_their_whole_averaging_window_in_the_notch() -> None:
    from skills.world.measure import PROFILE_ROWS, _clean_rows

    in_notch = np.zeros(30, dtype=bool)
    in_notch[5:20] = True
    clean = _clean_rows(in_notch)
    h = PROFILE_ROWS // 2
    assert np.flatnonzero(clean).tolist() == list(range(5 + h, 20 - h))
    in_notch[12] = False  # one row at the threshold spoils the windows around it
    assert not _clean_rows(in_notch)[12 - h : 12 + h + 1].any()
    assert not _clean_rows(np.ones(PROFILE_ROWS - 1, dtype=bool)).any()
