"""The endoscope survey run by ``onwing run`` (router + simulated pack subprocesses), steered by
``onwing remote nudge`` from another process, as an operator would."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.packproc import stop_process
from tests.support.ports import free_port

REPO = Path(__file__).resolve().parents[1]


def _remote(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "executive.cli", "remote", "--connect", f"tcp/127.0.0.1:{port}", "--id", "r1", "--timeout", "3", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30, cwd=str(REPO))


@pytest.mark.timeout(600)
def test_endoscope_survey_steered_from_another_process(tmp_path: Path) -> None:
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "executive.cli",
        "run",
        str(REPO / "missions" / "endoscope_survey.yaml"),
        "--headless",
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--out",
        str(tmp_path),
    ]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=str(REPO))
    nudged = False
    try:
        end = time.monotonic() + 420  # a first run compiles the solvers (minutes on a loaded machine)
        while time.monotonic() < end and run.poll() is None:
            st = _remote(port, "status", "--json")
            if st.returncode == 0 and st.stdout.strip():
                reply = json.loads(st.stdout)
                status = reply.get("status", reply)
                if any("endoscope" in p for p in status.get("active_path", [])):
                    r = _remote(port, "nudge", "--yaw-deg", "8", "--pitch-deg", "-3", "--operator", "test")
                    assert r.returncode == 0, r.stdout + r.stderr
                    nudged = True
                    break
            time.sleep(0.5)
        out, _ = run.communicate(timeout=300)
    finally:
        stop_process(run)
    assert nudged, "the endoscope never became active"
    assert run.returncode == 0, out  # the summary prints the tree with statuses when it fails
    assert "SUCCEEDED" in out, out
    assert "navigation   " in out and "mm of insertion" in out, out  # the survey's result, in words
    # the journal: the nudge accepted, the heading it ended with yawed by it, the survey's 80 mm,
    # the arm back at feed 0, spindle off
    from executive.journal import read_journal

    (jpath,) = tmp_path.glob("*/journal.jsonl")
    records = list(read_journal(jpath))
    head = [r["changes"]["endoscope_heading"] for r in records if r.get("kind") == "blackboard" and "endoscope_heading" in r["changes"]]
    assert head and "[1.,0.,0.]" not in head[-1].replace(" ", ""), head[-1:]
    assert any(r.get("kind") == "operator" and r.get("command") == "nudge" for r in records), "the nudge is not in the journal"
    outcome = next(r for r in records if r.get("kind") == "outcome")
    assert outcome["outcome"] == "succeeded", outcome
    res = outcome["results"]
    assert "feed_mm=80" in res["navigation"], res["navigation"]
    assert float(res["feed_cmd_mm"]) == 0.0, res
    setpoints = [r for r in records if r.get("kind") == "cmd" and r.get("command") == "setpoint"]
    assert setpoints and abs(float(setpoints[-1]["drum_feed_mm"])) < 1e-6, setpoints[-1:]
    spindle = [r for r in records if r.get("kind") == "cmd" and r.get("command") == "spindle"]
    assert spindle and spindle[-1].get("on") is False, spindle[-1:]
