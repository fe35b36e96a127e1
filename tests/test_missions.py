"""The shipped missions, and injected faults, through the executive's tick loop.

The missions run in-process on :class:`tests.support.fakes.SimFakeLink` (the model's own shape with
the world's cameras and material removal; the executive's ``Executive`` loop, lockstep
mission clock, real skills, solvers and world). The fault tests start at the stand-off in
front of the notched blade (the insertion record of a tip-following plan of the shipped path,
computed once) so that they need not navigate 1.2 m each: a notch too deep for the limits, a
path into a vane, a camera that fails; each falls back to retract as the tree says, with the
reason in the result. When a tree test fails it prints the tree with statuses.

Every shipped mission also runs whole, from the guide exit and back (the ``test_mission_*``
tests): each asserts its outcome and its key results (drift within the mission's bound, the
notch found and measured near its true 0.8 mm, the blend made and verified, the arm back at
feed 0 with the spindle off). The link is given a :class:`tests.support.fakes.LockstepExecutor`: the
skills' solver work runs on the executive's worker threads and the fake pack lets it finish
before each step, as the real lockstep pack's round trip does (without that the in-process
tick loop starves the solver thread of the GIL and mission time runs away: see
``tests/support/fakes.py``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from executive.mission import load_mission
from executive.runner import RunResult
from skills.behaviours.motion import FEED_KEY, Q_KEY
from tests.support.fakes import FakeLink, SimFakeLink
from tests.support.sim_missions import MISSIONS, REPAIR_TREE, explain, repair_mission, run_mission, standoff_link

SHIPPED = ("ipc_stage1_inspect.yaml", "ipc_stage1_inspect_and_blend.yaml", "endoscope_survey.yaml", "ipc_stage1_inspect_planned.yaml")
#: the notch of blade ipc_r1/00 in worlds/trent_ipc_mockup.yaml, mm
NOTCH_DEPTH_MM = 0.8


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_missions_validate(name: str) -> None:
    m = load_mission(MISSIONS / name)
    assert m.name == name.removesuffix(".yaml")


# --------------------------------------------------------------------- at the stand-off
def test_fault_notch_too_deep_refuses_and_retracts(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    src = (MISSIONS / "worlds/trent_ipc_mockup.yaml").read_text()
    deep = src.replace("depth_mm: 0.8             # into the chord", "depth_mm: 1.6             # into the chord")
    assert deep != src
    wf = tmp_path / "deep_world.yaml"
    wf.write_text(deep)
    link, bb = standoff_link(at_standoff, wf)
    to = bb[FEED_KEY] - 30.0
    res, root, link = run_mission(repair_mission(tmp_path, REPAIR_TREE % {"to": to}, world=str(wf)), link, bb)
    assert res.outcome == "failed", explain(res, root)
    assert "blend refused, outside the limits: blend depth" in res.reason, explain(res, root)
    assert "exceeds the limit of 1.500 mm" in res.reason
    assert not any(c.startswith("spindle True") for c in link.commands)  # nothing was cut
    assert link.feed == pytest.approx(to, abs=0.1)  # the fallback retracted


def test_fault_camera_failing_falls_back(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    link, bb = standoff_link(at_standoff, MISSIONS / "worlds/trent_ipc_mockup.yaml", fail_camera="right")
    to = bb[FEED_KEY] - 30.0
    res, root, link = run_mission(repair_mission(tmp_path, REPAIR_TREE % {"to": to}), link, bb)
    assert res.outcome == "failed", explain(res, root)
    assert "camera" in res.reason and "right" in res.reason, explain(res, root)
    assert link.feed == pytest.approx(to, abs=0.1)


def test_fault_path_into_a_vane_stops_before_contact(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    # from the stand-off, a straight path sideways into the blade row's vanes
    link, bb = standoff_link(at_standoff, MISSIONS / "worlds/trent_ipc_mockup.yaml")
    arm = at_standoff["arm"]
    from skills.models.insertion import tcp_pose_base

    T = tcp_pose_base(arm, bb[Q_KEY], bb[FEED_KEY])
    path = tmp_path / "into_vane.yaml"
    # the path so far (the record's tip targets are the path) then 60 mm along the tool axis
    from skills.solvers.tip_follower import TipFollower  # noqa: F401 - the solver must be there

    pts = np.array([p for p in _tip_points(arm, at_standoff["record"])])
    end = pts[-1] + np.outer(np.arange(1, 31) * 2.0, T[:3, 0])
    path.write_text("points_mm:\n" + "".join(f"  - [{x:.4f}, {y:.4f}, {z:.4f}]\n" for x, y, z in np.vstack([pts, end])))
    to = bb[FEED_KEY] - 30.0
    tree = f"""\
selector:
  name: mission
  children:
    - sequence:
        name: go
        children:
          - tip_follow: {{path_file: {path}, clearance_mm: 0.5}}
    - sequence:
        name: fallback
        children:
          - retract: {{to_feed_mm: {to}}}
          - check: {{name: arrived, expression: "False"}}
"""
    res, root, link = run_mission(repair_mission(tmp_path, tree), link, bb)
    assert res.outcome == "failed", explain(res, root)
    assert "stopped before contact" in res.reason, explain(res, root)
    assert link.feed == pytest.approx(to, abs=0.1)


def _tip_points(arm: Any, record: list[tuple[float, np.ndarray]]) -> list[np.ndarray]:
    from skills.models.insertion import fk_to_base
    from skills.models.kinematics import forward_kinematics

    out = [np.zeros(3)]
    for f, q in record[1:]:
        out.append(fk_to_base(arm, forward_kinematics(arm, q).tip_pose[:3, 3][None, :], f, exit_error=False)[0])
    return out


# inspect -> blend -> verify -> retract from the stand-off is tests/test_blend_accuracy.py's
# test_blend_at_the_standoff_is_within_002_mm_true_and_measured (with the 0.02 mm goal).


# --------------------------------------------------------------------- whole shipped missions
#: a whole mission takes 10-60 s on a quiet machine, four times that on a loaded one
MISSION_TIMEOUT = pytest.mark.timeout(900)


def _bb(key: str) -> Any:
    import py_trees

    return py_trees.blackboard.Blackboard.storage.get("/" + key)


def _tip_follows(mission: Path) -> list[dict[str, Any]]:
    """The tip_follow parameter sets of a mission file (its drift bounds)."""
    import yaml

    out: list[dict[str, Any]] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k == "tip_follow" and isinstance(v, dict):
                    out.append(v)
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(yaml.safe_load(mission.read_text())["tree"])
    return out


def _check_back_out(res: RunResult, root: Any, link: SimFakeLink | FakeLink) -> None:
    """The arm is back at the guide exit, straight, the spindle off."""
    assert link.feed == pytest.approx(0.0, abs=0.1), explain(res, root)
    assert float(_bb(FEED_KEY)) == pytest.approx(0.0, abs=1e-6)
    assert np.max(np.abs(np.asarray(_bb(Q_KEY)))) < 1e-6, "the arm is not straight at the end"
    assert not link.spindle_on and link.spindle_target_rpm == 0.0


def _followed_path_mm(root: Any) -> float:
    """Length of the path the tip_follow that succeeded followed (a path file, or a plan on the blackboard), mm."""
    import py_trees

    from skills.behaviours.tip_follow import TipFollow
    from skills.models.paths import load_path, path_from_points

    done = [b for b in root.iterate() if isinstance(b, TipFollow) and b.status == py_trees.common.Status.SUCCESS]
    assert len(done) == 1, f"{len(done)} tip_follow nodes succeeded"
    p = done[0].params
    if p["path_key"]:
        pts = np.asarray(path_from_points(np.asarray(_bb(p["path_key"])["points_mm"], dtype=float)).dense_mm, dtype=float)
    else:
        pts = np.asarray(load_path(Path(str(p["path_file"]))).dense_mm, dtype=float)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _check_inspection(res: RunResult, root: Any, link: SimFakeLink, mission: Path) -> None:
    """The whole path followed inside the drift bound, the notch found and measured near its true depth."""
    nav = _bb("navigation")
    limits = [float(p.get("drift_limit_mm", 10.0)) for p in _tip_follows(mission)]
    assert nav is not None and limits, explain(res, root)
    print(f"navigation: {nav!r}; defect: {_bb('defect')!r}")
    path_mm = _followed_path_mm(root)
    assert nav["feed_mm"] == pytest.approx(path_mm, abs=0.5)  # the whole path was followed
    assert nav["steps"] >= (path_mm - 20.0) / 2.0 - 1  # in 2 mm steps after the 20 mm uncoiled
    assert 0.0 < nav["max_drift_mm"] <= min(limits)
    assert nav["min_clearance_mm"] >= 0.5
    d = _bb("defect")
    assert _bb("defect_found") is True and d is not None
    assert d["blade"] == "ipc_r1/00"
    assert abs(float(d["depth_mm"]) - NOTCH_DEPTH_MM) <= 0.06, d
    assert float(d["uncertainty_mm"]) <= 0.05


@MISSION_TIMEOUT
def test_mission_ipc_stage1_inspect() -> None:
    path = MISSIONS / "ipc_stage1_inspect.yaml"
    res, root, link = run_mission(path)
    assert res.outcome == "succeeded", explain(res, root)
    _check_inspection(res, root, link, path)
    _check_back_out(res, root, link)


@MISSION_TIMEOUT
def test_mission_ipc_stage1_inspect_and_blend() -> None:
    path = MISSIONS / "ipc_stage1_inspect_and_blend.yaml"
    res, root, link = run_mission(path)
    assert res.outcome == "succeeded", explain(res, root)
    _check_inspection(res, root, link, path)
    blend, check = _bb("blend_result"), _bb("blend_check")
    print(f"blend: {blend!r}; check: {check!r}")
    assert blend is not None and blend["passes_done"] == blend["n_passes"] >= 1
    assert float(blend["depth_mm"]) > NOTCH_DEPTH_MM  # the notch and its cleanup margin are gone
    assert link.env.materials["ipc_r1/00"].version > 0  # material was removed
    assert _bb("blend_verified") is True
    assert float(_bb("blend_error_mm")) <= 0.02
    assert any(c.startswith("spindle True") for c in link.commands)
    _check_back_out(res, root, link)


# ~23 s CPU at 25 Hz (28 639 ticks); the timeout leaves room for a loaded machine
@pytest.mark.timeout(900)
def test_mission_ipc_stage1_inspect_planned() -> None:
    path = MISSIONS / "ipc_stage1_inspect_planned.yaml"
    res, root, link = run_mission(path)
    assert res.outcome == "succeeded", explain(res, root)
    print(f"use_planned: {_bb('use_planned')!r}")
    if _bb("use_planned"):
        planned = _bb("planned_path")
        assert planned is not None and len(planned["points_mm"]) >= 2
    _check_inspection(res, root, link, path)
    _check_back_out(res, root, link)


@MISSION_TIMEOUT
def test_mission_endoscope_survey_with_scripted_nudges() -> None:
    """The survey in-process, nudged by the executive's own request queue as the remote server does.

    (From another process over Zenoh: ``tests/test_missions_remote.py``.)
    """
    import threading

    from executive.runner import Executive as _Ex
    from skills.behaviours.tip_follow import HEADING_KEY

    nudges = [(np.radians(8.0), np.radians(-3.0)), (np.radians(-4.0), 0.0)]
    answers: list[tuple[bool, str]] = []

    def script(ex: _Ex) -> None:
        def nudge_when_surveying() -> None:
            for yaw, pitch in nudges:
                while not ex.finished:
                    st = ex.status()
                    if any(p.endswith("endoscope") for p in st.active_path) and _bb("endoscope_nudge") is None:
                        break
                    threading.Event().wait(0.002)
                answers.append(ex.request("nudge", yaw_rad=yaw, pitch_rad=pitch, operator="test", wait_s=10.0))

        threading.Thread(target=nudge_when_surveying, daemon=True).start()

    res, root, link = run_mission(MISSIONS / "endoscope_survey.yaml", on_start=script)
    assert res.outcome == "succeeded", explain(res, root)
    assert answers == [(True, "")] * len(nudges), answers
    heading = np.asarray(_bb(HEADING_KEY))
    assert np.degrees(np.arccos(np.clip(heading[0], -1.0, 1.0))) > 2.0  # the nudges turned it away from +x
    nav = _bb("navigation")
    assert nav["feed_mm"] == pytest.approx(80.0, abs=0.01)  # 20 mm uncoiled + 60 mm surveyed
    _check_back_out(res, root, link)
