"""``onwing recover``: the retract plan from a journal, and clear errors (no traceback) for a bad journal or no pack."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from executive.recovery import JournalError, Setpoint, compact_records, load_journal, plan_from_records, retract_order
from tests.support.ports import free_port

REPO = Path(__file__).resolve().parents[1]


def _sp(tick: int, feed: float, s: float = 0.0) -> Setpoint:
    return Setpoint(tick, (s,) * 24, feed)


def test_retract_order_leaves_along_the_way_in() -> None:
    # in to 10, machining at 10 (spools move), partly out to 6, in again to 8 (crash there)
    sps = [_sp(i, f) for i, f in enumerate([0, 2, 4, 6, 8, 10])]
    sps += [_sp(6, 10, 1.0), _sp(7, 10, 2.0)]
    sps += [_sp(8, 8), _sp(9, 6), _sp(10, 7), _sp(11, 8)]
    out = retract_order(sps)
    assert [s.feed_mm for s in out] == [8, 7, 6, 6, 4, 2, 0], "deeper excursions are skipped, the feed never goes back in"
    assert [s.tick for s in out][:4] == [11, 10, 9, 3]
    assert out[0].tick == 11
    # the arm measured at 6.2 mm (it had not reached the last setpoint): start there
    assert [s.feed_mm for s in retract_order(sps, measured_feed_mm=6.2)] == [6, 6, 4, 2, 0]
    # spool-only motion at one feed is undone in reverse
    mach = [_sp(0, 0), _sp(1, 5), _sp(2, 5, 1.0), _sp(3, 5, 2.0)]
    assert [(s.feed_mm, s.spools_mm[0]) for s in retract_order(mach)] == [(5, 2.0), (5, 1.0), (5, 0.0), (0, 0.0)]


def test_plan_keeps_only_accepted_finite_setpoints_and_the_active_node() -> None:
    recs = [
        {"kind": "mission", "connect": "tcp/127.0.0.1:1", "file": "m.yaml"},
        {"kind": "start", "robot_id": "r3", "clock": "lockstep", "tick_hz": 25.0, "mission": "m"},
        {"kind": "tree", "tick": 1, "changes": {"/seq": "RUNNING", "/seq/tip_follow": "RUNNING"}},
        {"kind": "cmd", "tick": 1, "command": "setpoint", "ok": True, "spools_mm": [0.0] * 24, "drum_feed_mm": 0.0},
        {"kind": "cmd", "tick": 2, "command": "setpoint", "ok": False, "spools_mm": [9.0] * 24, "drum_feed_mm": 99.0},
        {"kind": "cmd", "tick": 3, "command": "setpoint", "ok": True, "spools_mm": [1.0] * 23, "drum_feed_mm": 5.0},
        {"kind": "cmd", "tick": 4, "command": "setpoint", "ok": True, "spools_mm": [1.0] * 24, "drum_feed_mm": float("nan")},
        {"kind": "cmd", "tick": 5, "command": "setpoint", "ok": True, "spools_mm": [2.0] * 24, "drum_feed_mm": 10.0},
    ]
    plan = plan_from_records(recs)
    assert plan.info["robot_id"] == "r3" and plan.info["tick_hz"] == 25.0 and plan.info["connect"] == "tcp/127.0.0.1:1"
    assert [s.feed_mm for s in plan.setpoints] == [0.0, 10.0]
    assert plan.info["active"] == "/seq/tip_follow"
    comp = compact_records(recs)
    assert [r["kind"] for r in comp].count("setpoints") == 2  # the refused one splits the run


def test_load_journal_refuses_missing_binary_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(JournalError, match="cannot read"):
        load_journal(tmp_path / "nope.jsonl")
    (tmp_path / "bin.jsonl").write_bytes(b"\x00\xff\xfe" * 100)
    with pytest.raises(JournalError, match="not UTF-8"):
        load_journal(tmp_path / "bin.jsonl")
    (tmp_path / "other.jsonl").write_text('{"a": 1}\n[1, 2]\nnot json\n')
    with pytest.raises(JournalError, match="not an onwing run journal"):
        load_journal(tmp_path / "other.jsonl")
    (tmp_path / "torn.jsonl").write_text('{"kind": "mission", "connect": "tcp/127.0.0.1:1"}\n{"kind": "cmd", "tic')
    recs, bad = load_journal(tmp_path / "torn.jsonl")
    assert len(recs) == 1 and bad == 1, "a torn last line (a crash mid-write) is skipped, the rest kept"


def _recover(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", "recover", *args],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


def test_cli_errors_are_clear_exit_2_for_the_journal_1_for_no_pack(tmp_path: Path) -> None:
    p = _recover("--journal", str(tmp_path / "missing.jsonl"))
    assert p.returncode == 2 and "cannot read the journal" in p.stderr and "Traceback" not in p.stderr, p.stderr
    (tmp_path / "junk.jsonl").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    p = _recover("--journal", str(tmp_path / "junk.jsonl"))
    assert p.returncode == 2 and "is not a journal" in p.stderr and "Traceback" not in p.stderr, p.stderr
    good = tmp_path / "run.jsonl"
    port = free_port()  # nothing listens there
    lines = [
        {"kind": "mission", "connect": f"tcp/127.0.0.1:{port}"},
        {"kind": "start", "robot_id": "r1", "clock": "lockstep", "tick_hz": 50},
        {"kind": "cmd", "command": "setpoint", "ok": True, "spools_mm": [0.0] * 24, "drum_feed_mm": 3.0},
    ]
    good.write_text("".join(json.dumps(r) + "\n" for r in lines))
    p = _recover("--journal", str(good), "--timeout", "1", "--yes")
    assert p.returncode == 1 and ("cannot connect" in p.stderr or "no pack" in p.stderr) and "Traceback" not in p.stderr, p.stderr
    p = _recover("--journal", str(good), "--connect", "not-an-endpoint")
    assert p.returncode == 2 and "invalid Zenoh endpoint" in p.stderr, p.stderr
