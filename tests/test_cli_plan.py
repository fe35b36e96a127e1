"""`onwing plan`: summary, --json keys, --out records, exit 2 with the step and reason."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from executive.cli import main

TRENT = str(Path(__file__).resolve().parents[1] / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml")
KEYS = {"steps", "max_drift_mm", "mean_drift_mm", "max_tip_error_mm", "mean_tip_error_mm", "solve_ms_median", "solve_ms_p95", "followed"}


def test_json_summary_and_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plan.json"
    assert main(["plan", TRENT, "--step-mm", "4", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) == KEYS
    assert summary["followed"] is True and summary["steps"] == 291
    assert summary["max_drift_mm"] <= 5.0 and summary["max_tip_error_mm"] <= 0.1
    rec = json.loads(out.read_text())
    steps = rec["steps"]
    assert len(steps) == 291
    s = steps[-1]
    for k in ("insertion_mm", "q", "tip_mm", "backbone_mm", "drift_mm", "tip_error_mm", "solve_ms"):
        assert k in s
    assert len(s["q"]) == 12 and len(s["q"][0]) == 2 and len(s["backbone_mm"][0]) == 3
    assert s["insertion_mm"] == pytest.approx(1161.0, abs=1e-3)


def test_text_summary(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    p = tmp_path / "short.yaml"
    p.write_text("segments:\n  - arc: {angle_deg: 10, length_mm: 60, toward: [0, 0, 1]}\n")
    assert main(["plan", str(p)]) == 0
    text = capsys.readouterr().out
    assert "steps     30" in text and "followed  yes" in text and "drift     max" in text


def test_beyond_the_arm_exits_2_naming_the_step(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "long.yaml"
    p.write_text("segments:\n  - line: {length_mm: 1300}\n")
    assert main(["plan", str(p), "--step-mm", "10", "--json"]) == 2
    io = capsys.readouterr()
    assert json.loads(io.out)["followed"] is False
    assert "step 128" in io.err and "beyond the arm's length" in io.err


def test_bad_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("segments:\n  - wiggle: {length_mm: 5}\n")
    assert main(["plan", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml:2:" in err and "unknown segment type" in err
    assert main(["plan", str(p), "--step-mm", "-1"]) == 2
