"""``onwing recover``: after a run stops with the arm inserted, retract along the journal's setpoints."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from executive import tree as T
from executive.clock import MissionClock
from executive.commands.recover_cmd import plan_from_journal, start_index
from executive.journal import Journal, read_journal
from executive.mission import load_mission
from executive.packlink import PackLink
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from tests.support.missions import write_mission
from tests.support.packproc import start_pack, start_router
from tests.support.ports import free_port

REPO = Path(__file__).resolve().parents[1]


def test_plan_from_journal_and_start_index() -> None:
    recs = [
        {"kind": "mission", "connect": "tcp/127.0.0.1:1"},
        {"kind": "start", "robot_id": "r3", "clock": "lockstep", "tick_hz": 25.0, "mission": "m"},
        {"kind": "cmd", "command": "setpoint", "ok": True, "spools_mm": [0.0] * 24, "drum_feed_mm": 0.0},
        {"kind": "cmd", "command": "setpoint", "ok": False, "spools_mm": [9.0] * 24, "drum_feed_mm": 99.0},
        {"kind": "cmd", "command": "setpoint", "ok": True, "spools_mm": [1.0] * 24, "drum_feed_mm": 5.0},
        {"kind": "cmd", "command": "setpoint", "ok": True, "spools_mm": [2.0] * 24, "drum_feed_mm": 10.0},
    ]
    info, sps = plan_from_journal(recs)
    assert info["robot_id"] == "r3" and info["tick_hz"] == 25.0 and info["connect"] == "tcp/127.0.0.1:1"
    assert [f for _s, f in sps] == [0.0, 5.0, 10.0], "refused setpoints are not retraced"
    assert start_index(sps, 6.0) == 1 and start_index(sps, 50.0) == 2 and start_index(sps, 0.0) == 0


@pytest.mark.usefixtures("test_registry")
def test_recover_retracts_along_the_journal(tmp_path: Path) -> None:
    port = free_port()
    jpath = tmp_path / "run.jsonl"
    m = load_mission(write_mission(tmp_path, "sequence: {children: [{t_move: {duration_s: 100}}]}"), load_models=False)
    with start_router(port), start_pack(port, "r1"):
        link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
        try:
            assert link.wait_alive(10)
            link.state()
            journal = Journal(jpath)
            journal.write("mission", file="", connect=f"tcp/127.0.0.1:{port}", embedded=False)
            ex = Executive(
                T.build_tree(m.root),
                link,
                MissionClock("lockstep", 50, source=link.pack_time_s),
                safety=SafetyMonitor(SafetyLimits(120.0), lockstep=True),
                journal=journal,
            )
            r = ex.run(max_ticks=150)  # stops with the arm out (feed about 6 mm): the "crash"
            journal.close()
            assert r.outcome == "halted"
            feed_before = link.state().telemetry.drum_feed_mm
            assert feed_before > 4.0
        finally:
            link.close()
        _info, sps = plan_from_journal(read_journal(jpath))
        assert len(sps) == 150
        p = subprocess.run(
            [sys.executable, "-m", "executive.cli", "recover", "--journal", str(jpath), "--yes"],
            capture_output=True,
            text=True,
            cwd=str(REPO),
            timeout=120,
        )
        assert p.returncode == 0, p.stderr + p.stdout
        assert "retract along" in p.stdout and "the arm holds" in p.stdout
        link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
        try:
            assert link.wait_alive(10)
            tel = link.state().telemetry
            assert tel.drum_feed_mm < 0.5, f"retracted from {feed_before:.1f} mm to {tel.drum_feed_mm:.2f} mm"
            assert tel.state == "hold"
        finally:
            link.close()


def test_recover_refuses_without_confirmation_or_setpoints(tmp_path: Path) -> None:
    j = tmp_path / "empty.jsonl"
    j.write_text('{"kind": "mission", "connect": "tcp/127.0.0.1:9"}\n')
    p = subprocess.run(
        [sys.executable, "-m", "executive.cli", "recover", "--journal", str(j)], capture_output=True, text=True, cwd=str(REPO), timeout=60
    )
    assert p.returncode == 1 and "no accepted setpoint" in p.stderr
