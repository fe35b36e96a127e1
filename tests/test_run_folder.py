"""A run's folder: its files, where the run can be reached, and the index the replay opens from."""

from __future__ import annotations

import json
from pathlib import Path

from executive.journal import (
    INDEX_SCHEMA,
    REACH_SCHEMA,
    Journal,
    RunFolder,
    read_index,
    read_journal,
    read_reach,
    run_index,
    write_index,
    write_reach,
)


def test_each_run_gets_its_own_folder(tmp_path: Path) -> None:
    a = RunFolder.create(tmp_path / "runs", "m", stamp="20260101-120000")
    b = RunFolder.create(tmp_path / "runs", "m", stamp="20260101-120000")  # the same second
    assert a.path.name == "m-20260101-120000" and b.path.name == "m-20260101-120000-2"
    assert a.recording == a.path / "recording.rrd" and a.journal.name == "journal.jsonl" and a.pack_log.name == "pack.log"
    assert RunFolder.of(a.path) is None, "an empty folder is no run's"
    a.journal.write_text("")
    assert RunFolder.of(a.path) == a and RunFolder.of(a.journal) == a, "the folder, or a file in it"
    assert RunFolder.of(tmp_path / "runs") is None


def test_the_reach_file_says_where_the_run_is(tmp_path: Path) -> None:
    f = RunFolder.create(tmp_path, "m")
    assert read_reach(f) is None
    wrote = write_reach(f, endpoint="tcp/127.0.0.1:7447", robot_id="r1", mission="m", embedded=True, zenoh_config=None)
    data = json.loads(f.reach.read_text())
    assert data == wrote and data["schema"] == REACH_SCHEMA
    assert (data["endpoint"], data["robot_id"], data["embedded_router"]) == ("tcp/127.0.0.1:7447", "r1", True)
    assert read_reach(f) == data
    f.reach.write_text('{"schema": "something else"}')
    assert read_reach(f) is None, "not a reach file"
    assert not list(f.path.glob(".*.tmp")), "written whole, no temporary left"


def _journal(path: Path) -> list[dict]:
    j = Journal(path)

    def at(tick: int, t: float, kind: str, **kw: object) -> None:
        j.tick, j.sim_time_s = tick, t
        j.write(kind, **kw)

    at(0, 0.0, "start", mission="m", robot_id="r1", clock="lockstep", tick_hz=25.0)
    at(1, 0.0, "tree", changes={"m": "RUNNING", "m/go": "RUNNING"})
    at(11, 0.4, "telemetry", drum_feed_mm=5.0)
    at(21, 0.8, "telemetry", drum_feed_mm=12.0)
    at(25, 1.0, "tree", changes={"m/go": "SUCCESS", "m/look": "RUNNING", "m/set": "SUCCESS"})
    at(30, 1.2, "image", camera="left", width=4, height=4, frame_time_s=1.2)
    at(30, 1.2, "image", camera="right", width=4, height=4, frame_time_s=1.2)
    at(30, 1.2, "event", level="info", text="look: fine")
    at(31, 1.24, "event", level="error", text="look: a problem")
    at(32, 1.28, "tree", changes={"m/look": "FAILURE", "m": "FAILURE"})
    at(32, 1.28, "failure", node="m/look", reason="it failed")
    at(32, 1.28, "outcome", outcome="failed", reason="look: it failed", results={})
    j.close()
    return read_journal(path)


def test_the_index_says_what_the_run_holds_and_its_moments(tmp_path: Path) -> None:
    idx = run_index(_journal(tmp_path / "j.jsonl"))
    assert idx["schema"] == INDEX_SCHEMA and (idx["mission"], idx["robot_id"]) == ("m", "r1")
    assert (idx["outcome"], idx["reason"], idx["ticks"]) == ("failed", "look: it failed", 32)
    assert idx["sim_time_s"] == [0.0, 1.28]
    assert idx["cameras"] == {"left": 1, "right": 1} and idx["captures"][0] == {"camera": "left", "tick": 30, "sim_time_s": 1.2}
    nodes = {n["path"]: n for n in idx["nodes"]}
    assert nodes["m/go"] == {"path": "m/go", "start_s": 0.0, "end_s": 1.0, "status": "SUCCESS"}
    assert nodes["m/set"]["start_s"] == nodes["m/set"]["end_s"] == 1.0, "done within the tick it started"
    assert idx["last_tree_change"] == "m: RUNNING -> FAILURE" and idx["tree_changes"] == 7
    assert idx["events"] == 2 and idx["errors"] == ["look: a problem", "it failed"]
    assert idx["moments"] == {"start": 0.0, "end": 1.28, "inspection": 1.2, "deepest": 0.8}
    f = RunFolder.create(tmp_path, "m")
    assert read_index(f) is None
    write_index(f, idx)
    assert read_index(f) == json.loads(json.dumps(idx))
