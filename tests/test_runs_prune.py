"""``onwing runs``: the run folders and their size; ``prune --keep N`` keeps the newest N and
never deletes a run still going or a folder that is not a run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from executive.cli import main
from executive.journal import Journal, RunFolder, write_reach


def _run(out: Path, name: str, stamp: str, started: float, *, ended: bool = True, pid: int | None = None, mb: float = 1.0) -> RunFolder:
    f = RunFolder.create(out, name, stamp=stamp)
    write_reach(f, endpoint="tcp/127.0.0.1:7447", robot_id="r1", mission=name, embedded=True, zenoh_config=None)
    data = json.loads(f.reach.read_text())
    data["started_wall_time"] = started
    data["pid"] = pid if pid is not None else data["pid"]
    f.reach.write_text(json.dumps(data))
    j = Journal(f.journal)
    j.write("start", mission=name)
    if ended:
        j.write("outcome", outcome="succeeded", reason="", results={})
    j.close()
    f.recording.write_bytes(b"\0" * int(mb * 1e6))
    return f


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_prune_keeps_the_newest_n_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs"
    # names out of order on purpose: the newest is when a run started, not its name
    runs = [_run(out, f"m{i}", f"2026010{9 - i}-100000", 1000.0 + i) for i in range(5)]
    going = _run(out, "going", "20250101-000000", 900.0, ended=False, pid=os.getpid())  # oldest, but still running
    crashed = _run(out, "crashed", "20250101-000001", 901.0, ended=False, pid=_dead_pid())
    (out / "notes").mkdir()
    (out / "notes" / "a.txt").write_text("not a run")
    assert main(["runs", "--out", str(out)]) == 0
    listed = capsys.readouterr().out
    assert "7 runs in" in listed and "7.0 MB" in listed and "running" in listed and "no outcome" in listed
    assert main(["runs", "prune", "--keep", "2", "--out", str(out), "--dry-run"]) == 0
    assert "would delete 4 runs" in capsys.readouterr().out and all(f.path.is_dir() for f in runs), "a dry run deletes nothing"
    assert main(["runs", "prune", "--keep", "2", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    left = sorted(p.name for p in out.iterdir())
    assert left == sorted([runs[3].path.name, runs[4].path.name, going.path.name, "notes"]), left
    assert f"kept    {going.path} (still running)" in said and not crashed.path.exists()
    assert "deleted 4 runs, 4.0 MB; 3 kept" in said


def test_prune_needs_keep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs").mkdir()
    assert main(["runs", "prune", "--out", str(tmp_path / "runs")]) == 2
    assert "give --keep N" in capsys.readouterr().err
    assert main(["runs", "--keep", "3", "--out", str(tmp_path / "runs")]) == 2
