"""``onwing robot show``: the table, and exit codes 0 / 1 / 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from executive.cli import main
from executive.commands.robot_cmd import design_case
from skills.models.arm import DEFAULT_ROBOT, Arm


def test_show_default_prints_every_section_and_totals(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "show"]) == 0
    out = capsys.readouterr().out
    arm = Arm.default()
    case = design_case(arm)
    rows = [line for line in out.splitlines() if line.startswith("│")]
    body = [r for r in rows if r.split("│")[1].strip().isdigit()]
    assert len(body) == 12
    for i, (row, sec) in enumerate(zip(body, arm.sections)):
        cells = [c.strip() for c in row.split("│")[1:-1]]
        assert cells[0] == str(i + 1)
        assert cells[1] == sec.stage
        assert float(cells[2]) == pytest.approx(sec.length_mm, abs=0.05)
        assert float(cells[3]) == pytest.approx(sec.outer_diameter_mm)
        assert cells[4] == "±90"
        assert float(cells[5]) == pytest.approx(sec.cable_radius_mm)
        assert float(cells[7]) == pytest.approx(case.actuation_force_n[i], abs=0.05)
        assert float(cells[9]) == pytest.approx(case.buckling_margin[i], abs=0.05)
    total = next(r for r in rows if "total" in r)
    assert "1270.0" in total
    worst = next(r for r in rows if "worst" in r)
    assert f"{min(case.buckling_margin):.1f}" in worst


def test_show_explicit_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "show", str(DEFAULT_ROBOT)]) == 0
    assert "slender_25dof" in capsys.readouterr().out


def test_bad_file_one_line_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = DEFAULT_ROBOT.read_text().replace("  pretension_n: 20.0 ", "  pretension_n: -3 ")
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    assert main(["robot", "show", str(p)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1
    line_no = text[: text.index("pretension_n: -3")].count("\n") + 1
    assert f"{p}:{line_no}:" in lines[0] and "cable.pretension_n" in lines[0]
    assert main(["robot", "show", str(tmp_path / "missing.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_design_case_over_the_cable_limit_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = DEFAULT_ROBOT.read_text().replace("tension_limit_n: 120.0", "tension_limit_n: 60.0")
    p = tmp_path / "weak_cables.yaml"
    p.write_text(text)
    assert main(["robot", "show", str(p)]) == 1
    cap = capsys.readouterr()
    assert "> 60" in cap.out
    assert "tension limit" in cap.err


def test_no_action_is_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot"]) == 2
    assert "robot show" in capsys.readouterr().err


def test_console_script_runs(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "robot", "show"], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert "worst" in proc.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "robot", "show", str(bad)], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and str(bad) in proc.stderr
