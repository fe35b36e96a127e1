"""``onwing run`` end to end (subprocess, real skills, simulated pack), and losing the pack mid-mission."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from executive.journal import read_journal
from tests.support.missions import ROBOT
from tests.support.ports import free_port
from tests.support.remote import remote, running, wait_for

REPO = Path(__file__).resolve().parents[1]


def _mission(tmp: Path, tree: str, name: str = "m") -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(
        f"mission: {name}\nrobot: {ROBOT}\npack: {{robot_id: {name}}}\ntree:\n" + "".join(f"  {ln}\n" for ln in tree.strip().splitlines())
    )
    return p


def _procs_with(text: str) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if any(text == a for a in (p.info["cmdline"] or [])):
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "executive.cli", "run", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=str(REPO),
    )


def _finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
        raise AssertionError(f"onwing run did not end:\n{err}") from None
    return proc.returncode, out, err


def test_run_succeeds_with_recording_journal_and_summary(tmp_path: Path) -> None:
    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 0.5}}, {set: {values: {defect: none_found}}}]}", name="okrun")
    out = tmp_path / "runs"
    proc = _start([str(m), "--headless", "--out", str(out)])
    try:
        code, stdout, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(15)
    assert code == 0, stderr + stdout
    assert "outcome   SUCCEEDED" in stdout and "defect" in stdout and "none_found" in stdout
    assert "Traceback" not in stderr
    (folder,) = out.glob("okrun-*")  # one folder per run, everything of the run in it
    assert folder.is_dir() and {p.name for p in folder.iterdir()} >= {
        "recording.rrd",
        "journal.jsonl",
        "pack.log",
        "reach.json",
        "index.json",
        "report.md",
        "report.html",
    }
    rrd = folder / "recording.rrd"
    assert rrd.stat().st_size > 0 and str(rrd) in stdout and str(folder / "report.md") in stdout
    recs = read_journal(folder / "journal.jsonl")
    outcome = [r for r in recs if r["kind"] == "outcome"]
    assert len(outcome) == 1 and outcome[0]["outcome"] == "succeeded"
    assert 0.5 <= outcome[0]["sim_time_s"] <= 0.6
    assert recs[-1]["kind"] == "results" and recs[-1]["values"] == {"defect": "none_found"}, "the results close the journal"
    sent = [r for r in recs if r["kind"] == "cmd"]
    assert [r["command"] for r in sent[-2:]] == ["spindle", "hold"] and all(r["ok"] for r in sent[-2:]), "the end is journaled"
    warnings = [r for r in recs if r["kind"] in ("warning", "error")]
    assert not warnings, f"recorder, shape estimate and pack link ran without a problem: {warnings}"
    assert not _procs_with("okrun"), "the pack process was stopped"


def test_run_json_prints_one_object_on_stdout_and_everything_else_on_stderr(tmp_path: Path) -> None:
    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 0.2}}, {set: {values: {defect: none_found, n: 3}}}]}", name="jsonrun")
    out = tmp_path / "runs"
    proc = _start([str(m), "--headless", "--no-record", "--json", "--out", str(out)])
    try:
        code, stdout, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(15)
    assert code == 0, stderr
    doc = json.loads(stdout)  # the whole of stdout is the one object
    assert (doc["mission"], doc["outcome"], doc["robot_id"]) == ("jsonrun", "succeeded", "jsonrun")
    assert doc["values"] == {"defect": "none_found", "n": 3} and doc["results"] == {} and doc["limits_met"] is True
    (folder,) = out.glob("jsonrun-*")
    assert doc["run_dir"] == str(folder) and doc["files"]["journal"] == str(folder / "journal.jsonl") and "recording" not in doc["files"]
    reach = json.loads((folder / "reach.json").read_text())
    assert doc["reach"] == {"endpoint": reach["endpoint"], "robot_id": "jsonrun"} and reach["endpoint"] in stderr
    # the progress and log lines, and the summary in words, went to stderr
    assert "onwing run: reach it at" in stderr and "outcome   SUCCEEDED" in stderr and "values       defect = none_found, n = 3" in stderr


def test_run_remote_pause_resume_then_ctrl_c_aborts_and_cleans_up(tmp_path: Path) -> None:
    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 600}}]}", name="longrun")
    port = free_port()
    out = tmp_path / "runs"
    proc = _start([str(m), "--headless", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}", "--clock", "realtime"])
    try:

        def state() -> str:
            for _ in range(3):  # a loaded machine can make one status query time out
                r = remote(port, "status", "--id", "longrun", "--json", "--timeout", "5")
                if r.returncode == 0:
                    return json.loads(r.stdout)["status"]["state"]
            return ""

        assert wait_for(lambda: state() == "running", 60), proc.stderr.read() if proc.poll() is not None else "no status"
        assert len(_procs_with("longrun")) == 1, "the simulated pack (--id longrun) is running"
        p = remote(port, "pause", "--id", "longrun")
        assert p.returncode == 0, p.stderr
        assert state() == "paused"
        p = remote(port, "resume", "--id", "longrun")
        assert p.returncode == 0, p.stderr
        assert state() == "running"
        os.kill(proc.pid, signal.SIGINT)  # no terminal: Ctrl-C aborts, the arm held
        code, stdout, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.terminate()  # SIGTERM aborts and cleans up
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
    assert code == 1, stderr
    assert "outcome   ABORTED: aborted by Ctrl-C" in stdout
    assert "Traceback" not in stderr
    recs = read_journal(next(out.glob("longrun-*/journal.jsonl")))
    cmds = [r["command"] for r in recs if r["kind"] == "operator"]
    assert cmds == ["pause", "resume", "abort"]
    assert wait_for(lambda: not _procs_with("longrun"), 10), "the pack process was stopped"


@pytest.mark.usefixtures("test_registry")
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_killing_the_pack_ends_the_run_cleanly_within_200ms(tmp_path: Path, clock: str) -> None:
    with running(tmp_path, "sequence: {children: [{t_move: {duration_s: 1000.0}}]}", clock=clock) as r:
        ex = r["ex"]
        assert wait_for(lambda: ex.tick_count > 25)
        ticks_before = ex.tick_count
        t_kill = time.monotonic()
        os.kill(r["pack"].proc.pid, signal.SIGKILL)
        assert wait_for(lambda: "result" in r, 10)
        wall = time.monotonic() - t_kill
        res = r["result"]
    assert res.outcome == "halted" and res.exit_code == 1
    assert res.reason.startswith("pack gone") or "did not advance" in res.reason, res.reason
    ticks_after = res.ticks - ticks_before
    assert ticks_after * 0.02 <= 0.2, f"{ticks_after} ticks (of 20 ms) after the pack died"
    if clock == "realtime":  # the mission-time bound is the tick count above; this only guards against a hang
        assert wall <= 1.0, f"realtime: ended {wall * 1000:.0f} ms after the kill"


def test_sigkill_of_the_executive_leaves_no_pack_behind(tmp_path: Path) -> None:
    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 600}}]}", name="killed")
    proc = _start([str(m), "--headless", "--out", str(tmp_path / "runs"), "--clock", "realtime", "--no-record"])
    try:
        assert wait_for(lambda: bool(_procs_with("killed")), 60), "the pack started"
        assert wait_for(lambda: any((tmp_path / "runs").glob("*/journal.jsonl")), 60)
        proc.kill()
        proc.wait(10)
        assert wait_for(lambda: not _procs_with("killed"), 10), "the pack dies with its executive"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for p in _procs_with("killed"):
            p.kill()


def test_run_against_a_pack_behind_an_existing_router(tmp_path: Path) -> None:
    from tests.support.packproc import start_pack, start_router

    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 0.2}}]}", name="ext")
    port = free_port()
    with start_router(port), start_pack(port, "r7") as pack:
        proc = _start(
            [str(m), "--headless", "--no-record", "--out", str(tmp_path / "runs"), "--connect", f"tcp/127.0.0.1:{port}", "--id", "r7"]
        )
        try:
            code, stdout, stderr = _finish(proc)
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(15)
        assert code == 0 and "outcome   SUCCEEDED" in stdout, stderr
        assert "embedded router" not in stderr and not list((tmp_path / "runs").glob("*/pack.log"))
        assert pack.proc.poll() is None, "an external pack is left running"


def test_pack_fault_mid_run_halts_with_the_reason(tmp_path: Path) -> None:
    from executive.packlink import PackLink

    m = _mission(tmp_path, "sequence: {children: [{wait: {duration_s: 600}}]}", name="faulty")
    port = free_port()
    out = tmp_path / "runs"
    proc = _start(
        [
            str(m),
            "--headless",
            "--no-record",
            "--out",
            str(out),
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--clock",
            "realtime",
            "--fault-injection",
        ]
    )
    try:
        assert wait_for(lambda: remote(port, "status", "--id", "faulty", "--timeout", "2").returncode == 0, 60), "the run started"
        link = PackLink(f"tcp/127.0.0.1:{port}", "faulty")
        try:
            assert link.wait_alive(10)
            link.inject_fault("over_tension", index=7, value=500.0, duration_s=5.0)
        finally:
            link.close()
        code, stdout, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(15)
    assert code == 1, stderr
    assert "outcome   HALTED: pack fault: cable 7: tension" in stdout or "outcome   HALTED: tension over limit: cable 7" in stdout, stdout
    assert "Traceback" not in stderr
