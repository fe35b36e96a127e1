"""The simulator's truth beside the executive's figures: the profile query, the truth report.

The simulated pack serves a blade's true leading edge (``pack/truth/profile``, simulator only)
and publishes the arm's true shape (``pack/truth``); the executive's :class:`executive.truth.
TruthReport` turns them into the run's ``truth_navigation`` and ``truth_blend`` results. No skill
may use either (checked on the sources).
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from executive.packlink import PackLink
from executive.run_results import RunResults
from executive.truth import blend_truth, true_drift_mm, truth_result_lines
from skills.behaviours.motion import Report
from skills.models import blendplan as bp
from skills.pack import protocol as P
from skills.pack.link import LinkError
from tests.support import REPO
from tests.support.packproc import start_pack, start_router
from tests.support.ports import free_port

WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"


# ----------------------------------------------------------------------------- protocol
def test_profile_messages_round_trip_and_bad_ones_are_refused_with_the_reason() -> None:
    req = P.decode_profile_request(P.encode(P.ProfileRequest(schema=1, seq=3, blade="ipc_r1/00")))
    assert (req.blade, req.seq) == ("ipc_r1/00", 3)
    with pytest.raises(P.ProtocolError, match="name the blade"):
        P.decode_profile_request(b'{"schema":1,"blade":""}')
    with pytest.raises(P.ProtocolError, match="schema 2"):
        P.decode_profile_request(b'{"schema":2,"blade":"ipc_r1/00"}')
    with pytest.raises(P.ProtocolError, match="invalid profile request"):
        P.decode_profile_request(b'{"schema":1,"blade":"ipc_r1/00","extra":1}')
    prof = P.BladeProfile(schema=1, blade="ipc_r1/00", sim_time_s=2.0, w_mm=[1.0, 2.0], depth_mm=[0.0, 0.1])
    assert P.decode_blade_profile(P.encode_msgpack(prof)) == prof
    with pytest.raises(P.ProtocolError, match="2 stations but 1 depths"):
        P.decode_blade_profile(P.encode_msgpack(msgspec.structs.replace(prof, depth_mm=[0.0])))
    with pytest.raises(P.ProtocolError, match="finite"):
        P.decode_blade_profile(P.encode_msgpack(msgspec.structs.replace(prof, depth_mm=[0.0, float("nan")])))


def test_the_simulated_pack_answers_with_its_material_and_refuses_what_it_has_not(arm: Any, world: Any) -> None:
    from hw_sim.environment import SimEnvironment
    from hw_sim.sim import PackSim

    env = SimEnvironment(world, arm)
    sim = PackSim(arm, env=env)
    raw = sim.blade_profile(P.encode(P.ProfileRequest(schema=1, blade="ipc_r1/00")))
    prof = P.decode_blade_profile(raw)
    w, d = env.profile("ipc_r1/00")
    assert np.array_equal(prof.w_mm, w) and np.array_equal(prof.depth_mm, d)
    (notch,) = world.defects_on("ipc_r1/00")  # the demo's notch
    assert max(prof.depth_mm) == pytest.approx(notch.depth_mm, abs=1e-6)  # the notch as built
    with pytest.raises(P.ProtocolError, match="no blade 'ipc_r1/99'"):
        sim.blade_profile(P.encode(P.ProfileRequest(schema=1, blade="ipc_r1/99")))
    with pytest.raises(P.ProtocolError, match="without --world"):
        PackSim(arm).blade_profile(P.encode(P.ProfileRequest(schema=1, blade="ipc_r1/00")))


def test_the_pack_serves_the_profile_over_zenoh_and_refusals_reach_the_executive() -> None:
    port = free_port()
    with start_router(port), start_pack(port, "t1", world=str(WORLD)):
        link = PackLink(f"tcp/127.0.0.1:{port}", "t1")
        try:
            assert link.wait_alive(20.0)
            prof = link.true_profile("ipc_r1/00", timeout_s=30.0)
            assert prof.blade == "ipc_r1/00" and len(prof.w_mm) == len(prof.depth_mm) > 100
            with pytest.raises(LinkError, match="ipc_r1/99"):
                link.true_profile("ipc_r1/99", timeout_s=30.0)
        finally:
            link.close()


# ----------------------------------------------------------------------------- the figures
def test_true_drift_is_the_largest_distance_of_the_path_to_the_true_body() -> None:
    path = np.column_stack([np.linspace(0.0, 100.0, 51), np.zeros(51), np.zeros(51)])
    body = np.column_stack([np.linspace(-50.0, 100.0, 151), np.full(151, 3.0), np.zeros(151)])
    body[:50, 1] = 40.0  # behind the exit (the coil): not the path's to follow
    assert true_drift_mm(path, 80.0, body) == pytest.approx(3.0, abs=1e-9)
    bent = body.copy()
    bent[101:, 2] = 5.0  # the body's last 50 mm is 5 mm higher
    assert true_drift_mm(path, 100.0, bent) == pytest.approx(np.hypot(3.0, 5.0), abs=1e-6)
    assert true_drift_mm(path, 40.0, bent) == pytest.approx(3.0, abs=1e-9)  # not yet that far in


def test_the_blend_truth_compares_the_true_edge_with_the_plan(world: Any) -> None:
    plan = bp.plan_blend(0.8, 3.0, 0.6, ratio=4.0, cleanup_margin_mm=0.1)
    span = world.row("ipc_r1").span_mm
    w = np.linspace(0.6 * span - 4.0, 0.6 * span + 4.0, 401)
    rec = plan.as_dict()

    def prof(depth: np.ndarray) -> P.BladeProfile:
        return P.BladeProfile(schema=1, blade="ipc_r1/00", sim_time_s=0.0, w_mm=w.tolist(), depth_mm=depth.tolist())

    exact = bp.arc_depth_mm(plan, w - 0.6 * span)
    t = blend_truth(world, "ipc_r1/00", rec, prof(exact))
    assert t["error_mm"] < 1e-9 and t["depth_mm"] == pytest.approx(plan.depth_mm, abs=1e-3)
    deep = blend_truth(world, "ipc_r1/00", rec, prof(exact + 0.05))
    assert deep["error_mm"] == pytest.approx(0.05, abs=1e-9)
    shifted = blend_truth(world, "ipc_r1/00", rec, prof(bp.arc_depth_mm(plan, w - 0.6 * span - 0.3)))
    assert shifted["error_mm"] > 0.2  # a blend 0.3 mm along the span is off by its flank's slope


def test_a_run_on_a_simulated_as_built_arm_reports_the_true_navigation(arm: Any, world: Any, tmp_path: Path) -> None:
    """60 mm of the shipped path on an as-built arm in-process: the run's results carry the
    true drift and tip error beside the executive's own (the navigation entry)."""
    from hw_sim.as_built import draw
    from tests.support.fakes import PackSimLink
    from tests.support.sim_missions import run_mission

    mission = tmp_path / "m.yaml"
    mission.write_text(
        textwrap.dedent(
            f"""\
            mission: truth
            robot: {REPO / "missions" / "robots" / "slender_25dof.yaml"}
            world: {WORLD}
            tree:
              sequence:
                children:
                  - tip_follow: {{path_file: {REPO / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"}, length_mm: 60.0}}
            """
        )
    )
    link = PackSimLink(arm, world, draw(arm, 3))
    res, _root, _link = run_mission(mission, link=link)
    assert res.outcome == "succeeded", res.reason
    truth = res.results.get("truth_navigation", "")
    print(res.results)
    figures = dict(re.findall(r"(\w+)=([-\d.e]+)", truth))
    assert "simulator truth" in truth
    for k in ("max_drift_mm", "max_tip_error_mm", "tip_error_mm"):
        assert k in figures and np.isfinite(float(figures[k])), (k, truth)
    # the as-built arm is not the model: its true tip is off the path by more than the model's own figure
    assert float(figures["max_tip_error_mm"]) > 0.05
    nav = res.results["navigation"]
    assert "max_drift_mm" in nav and "truth" not in nav


def test_the_truth_reaches_the_run_results_in_words_and_as_data() -> None:
    """``onwing run`` lists the truth entries after the skills' results: labelled as the
    simulator's truth, their figures in the words and the JSON (a results record reads them back)."""
    nav = Report({"max_drift_mm": 7.25, "max_tip_error_mm": 7.5, "tip_error_arrival_mm": 3.6, "tip_error_mm": 0.41, "tcp_error_mm": 0.05})
    blend = Report({"error_mm": 0.0123, "mean_error_mm": 0.004, "depth_mm": 0.9, "planned_depth_mm": 0.9, "blade": "ipc_r1/00"})
    lines = truth_result_lines({"truth_navigation": nav, "truth_blend": blend})
    assert [r.key for r in lines] == ["truth_navigation", "truth_blend"]
    assert all(r.text.startswith("simulator truth:") for r in lines)
    assert "max drift 7.250 mm" in lines[0].text and "tip 0.410 mm" in lines[0].text and "3.600 mm on arrival" in lines[0].text
    assert "0.012 mm from the plan" in lines[1].text
    back = RunResults.from_json(RunResults(lines).as_json())
    assert back.results[1].fields["error_mm"] == pytest.approx(0.0123)
    assert truth_result_lines({}) == []


# ----------------------------------------------------------------------------- the skills
def test_no_skill_uses_the_simulator_only_truth() -> None:
    """The truth frames and the profile query are for the executive's reporting: nothing under
    skills/ but the protocol's definitions and the executive's link Protocol names them."""
    allowed = {REPO / "skills" / "pack" / "protocol.py", REPO / "skills" / "pack" / "link.py"}
    pattern = re.compile(r"true_profile|truth_profile|BladeProfile|ProfileRequest|take_new_truth|\bTruth\b")
    offenders = [
        f"{p.relative_to(REPO)}:{i}: {line.strip()}"
        for p in sorted((REPO / "skills").rglob("*.py"))
        if p not in allowed
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line)
    ]
    assert not offenders, "skills use the simulator's truth:\n" + "\n".join(offenders)
