"""The recorder driven by the executive's tick loop (against the in-process fake pack)."""

from __future__ import annotations

from pathlib import Path

import pytest

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from executive.recording import Recorder, read_recording
from executive.runner import Executive
from skills.models.arm import Arm
from tests.support.missions import FakeLink, write_mission

pytestmark = pytest.mark.usefixtures("test_registry")


def _run(tmp: Path, tree: str, rec: Recorder) -> object:
    m = load_mission(write_mission(tmp, tree), load_models=False)
    link = FakeLink()
    clock = MissionClock("lockstep", 50, source=link.pack_time_s)
    ex = Executive(T.build_tree(m.root), link, clock, recorder=rec, arm=Arm.default(), blackboard=m.blackboard)
    assert ex.setup()
    result = ex.run(max_ticks=1000)
    rec.close()
    return result


@pytest.mark.parametrize(
    ("tree", "outcome", "root_status"),
    [
        ("sequence: {name: main, children: [{t_ok: {}}, {t_move: {duration_s: 0.5}}]}", "succeeded", "SUCCESS"),
        ("sequence: {name: main, children: [{t_ok: {}}, {t_fail: {ticks: 3}}]}", "failed", "FAILURE"),
    ],
)
def test_ticks_and_tree_state_of_a_run(tmp_path: Path, tree: str, outcome: str, root_status: str) -> None:
    rec = Recorder(tmp_path / "run.rrd", recording_name="m")
    rec.log_static(Arm.default(), mission_text=tree)
    r = _run(tmp_path, tree, rec)
    assert r.outcome == outcome  # type: ignore[attr-defined]
    c = read_recording(rec.path)
    ticks = c.ticks()
    assert len(ticks) == r.ticks == rec.ticks_logged  # type: ignore[attr-defined]
    assert ticks == sorted(set(ticks))
    changes = [x for _t, row in c.rows("tree/changes", "TextLog:text") for x in row]
    root_changes = [x for x in changes if x.startswith("main: ")]
    assert root_changes[-1].endswith(f"-> {root_status}")
    last_doc = c.rows("tree/status", "TextDocument:text")[-1][1][0]
    assert f"| main | {root_status} |" in last_doc or f"| **main** | {root_status} |" in last_doc
    assert last_doc.index("main") < last_doc.index("t_ok")  # parents first
    # the telemetry of every tick reached the pack entities, with the shape estimate from it
    assert len(c.rows("pack/spools/position", "Scalars:scalars")) >= len(ticks) - 1
    assert len(c.rows("world/arm/tip", "Points3D:positions")) >= len(ticks) - 1
    log = [x for _t, row in c.rows("log", "TextLog:text", sort_by="wall_time") for x in row]
    assert any(f"mission {outcome}" in line for line in log)
