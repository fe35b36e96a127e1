"""``onwing plan-path`` (the skill is in ``tests/test_skill_plan_path.py``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from executive.cli import main as cli_main
from skills.models.arm import Arm
from skills.world import DEFAULT_WORLD

WORLD = str(DEFAULT_WORLD)


def test_cli_plans_writes_a_path_file_and_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from skills.models.paths import load_path

    out = tmp_path / "notch.yaml"
    rc = cli_main(["plan-path", "--world", WORLD, "--target", "blade=ipc_r1/00 look=notch", "--no-follow", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "path to camera 15 mm from the leading edge of ipc_r1/00" in text and "body clearance" in text
    spec = load_path(out)
    assert 1000.0 < spec.length_mm < Arm.default().total_length_mm


def test_cli_json_report_for_an_unreachable_target_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["plan-path", "--world", WORLD, "--target", "blade=ipc_r2/06 span=50%", "--no-follow", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert rep["ok"] is False and rep["failure"] == "target_unreachable" and "out of reach" in rep["reason"]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--target", "blade=ipc_r9/00 span=50%"], "no row 'ipc_r9'"),
        (["--target", "blade=ipc_r1/00"], "span"),
        (["--target", "blade=ipc_r1/01 look=notch"], "no defect"),
        (["--target", "blade=ipc_r1/00 span=0.5", "--planner", "astar"], "not one of"),
        (["--target", "blade=ipc_r1/00 span=0.5", "--clearance-mm", "-1"], "positive"),
    ],
)
def test_cli_bad_input_exits_2_with_a_message(args: list[str], words: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["plan-path", "--world", WORLD, "--no-follow", *args])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err


def test_cli_bad_world_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "w.yaml"
    bad.write_text("name: w\nannulus: {stations: []}\n")
    rc = cli_main(["plan-path", "--world", str(bad), "--target", "blade=ipc_r1/00 span=0.5", "--no-follow"])
    err = capsys.readouterr().err
    assert rc == 2 and "w.yaml" in err and "annulus" in err
