"""Limits, messages and docs agree: run's viewer options and tick rate, recover reading the
journal's outcome before it connects, and CLI defaults that are the models' own."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from executive.cli import main
from executive.schema import TOP_LEVEL
from tests.support.ports import free_port

REPO = Path(__file__).resolve().parents[1]
MISSION = REPO / "missions" / "endoscope_survey.yaml"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


# ----------------------------------------------------------------------------- onwing run
def test_a_viewer_that_does_not_answer_is_an_error_before_anything_starts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs"
    code, err = _run(["run", str(MISSION), "--connect-viewer", f"127.0.0.1:{free_port()}", "--out", str(out)], capsys)
    assert code == 2, err
    assert "no Rerun viewer at rerun+http://127.0.0.1:" in err and "nothing was started" in err
    assert not out.exists(), "no router, pack, journal or recording was started"
    code, err = _run(["run", str(MISSION), "--connect-viewer", "nonsense::", "--out", str(out)], capsys)
    assert code == 2 and "viewer URL 'nonsense::' is not valid" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--headless", "--viewer"], "--headless (no live viewer) contradicts --viewer"),
        (["--headless", "--connect-viewer", "127.0.0.1:9"], "contradicts --connect-viewer"),
        (["--viewer", "--no-record"], "--viewer show the recording, which --no-record turns off"),
    ],
)
def test_contradicting_viewer_options_exit_2(flags: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _run(["run", str(MISSION), *flags, "--out", str(tmp_path / "runs")], capsys)
    assert code == 2 and words in err, err


def test_tick_hz_range_is_the_missions(capsys: pytest.CaptureFixture[str]) -> None:
    p = next(p for p in TOP_LEVEL if p.name == "tick_hz")
    code, err = _run(["run", str(MISSION), "--tick-hz", str(p.maximum * 2)], capsys)
    assert code == 2 and f"out of range [{p.minimum:g}, {p.maximum:g}] Hz" in err


def test_run_help_says_what_the_default_viewer_is(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "no live viewer: the default, display or not" in out
    assert "is an error before the run" in out
    docs = " ".join((REPO / "docs" / "recording.md").read_text().split())
    assert "opens no viewer, display or not (`--headless`, the default)" in docs
    assert "spawns a live viewer when a display" not in docs


# ----------------------------------------------------------------------------- onwing recover
def _journal(path: Path, *, feed_mm: float, outcome: str | None, embedded: bool, port: int) -> Path:
    recs = [
        {"kind": "mission", "file": "", "connect": f"tcp/127.0.0.1:{port}", "embedded": embedded},
        {"kind": "start", "robot_id": "r1", "clock": "lockstep", "tick_hz": 50, "mission": "survey"},
        {"kind": "cmd", "tick": 1, "command": "setpoint", "ok": True, "spools_mm": [0.0] * 24, "drum_feed_mm": 20.0},
        {"kind": "cmd", "tick": 2, "command": "setpoint", "ok": True, "spools_mm": [0.0] * 24, "drum_feed_mm": feed_mm},
    ]
    if outcome:
        recs.append({"kind": "outcome", "tick": 3, "outcome": outcome, "reason": ""})
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return path


def _recover(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", "recover", *args],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=120,
        stdin=subprocess.DEVNULL,
    )


def test_a_run_that_ended_home_has_nothing_to_recover_and_nothing_connects(tmp_path: Path) -> None:
    # nothing listens at the port: had recover tried to connect it would exit 1 ("no pack")
    j = _journal(tmp_path / "ok.jsonl", feed_mm=0.0, outcome="succeeded", embedded=True, port=free_port())
    p = _recover("--journal", str(j), "--yes", "--timeout", "5")
    assert p.returncode == 0, p.stderr
    assert "nothing to recover: the run 'survey' ended (succeeded) with the arm commanded back to feed 0.0 mm" in p.stdout


def test_a_run_that_ended_on_the_embedded_pack_has_no_pack_to_attach_to(tmp_path: Path) -> None:
    j = _journal(tmp_path / "halted.jsonl", feed_mm=35.0, outcome="halted", embedded=True, port=free_port())
    p = _recover("--journal", str(j), "--yes", "--timeout", "5")
    assert p.returncode == 1 and "on the embedded simulated pack, which stopped with `onwing run`" in p.stderr, p.stderr
    assert "feed 35.0 mm" in p.stderr and "give --connect ENDPOINT" in p.stderr
    # with --connect naming a pack, recover does try (and here finds none)
    p = _recover("--journal", str(j), "--yes", "--timeout", "1", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert p.returncode == 1 and ("no pack" in p.stderr or "cannot connect" in p.stderr), p.stderr


def test_a_crashed_run_still_connects(tmp_path: Path) -> None:
    j = _journal(tmp_path / "crash.jsonl", feed_mm=35.0, outcome=None, embedded=False, port=free_port())
    p = _recover("--journal", str(j), "--yes", "--timeout", "1")
    assert p.returncode == 1 and ("no pack" in p.stderr or "cannot connect" in p.stderr), p.stderr


# ----------------------------------------------------------------------------- defaults from one place
def test_recover_drift_default_is_tip_follows() -> None:
    from executive.commands.recover_cmd import default_drift_limit_mm
    from skills.behaviours.tip_follow import NAVIGATION_GUARDS

    assert default_drift_limit_mm() == next(p.default for p in NAVIGATION_GUARDS if p.name == "drift_limit_mm")


def test_plan_path_cli_and_skill_defaults_are_the_planners() -> None:
    from executive.commands import plan_path_cmd
    from skills.behaviours import registry
    from skills.planning import PlanOptions
    from skills.planning.search import PLANNERS

    parser = argparse.ArgumentParser()
    plan_path_cmd.add_arguments(parser)
    cli = vars(parser.parse_args(["--world", "w", "--target", "t"]))
    opt = PlanOptions()
    assert (cli["clearance_mm"], cli["planner"], cli["time_s"], cli["drift_limit_mm"]) == (
        opt.margin_mm,
        opt.planner,
        opt.search_time_s,
        opt.drift_limit_mm,
    )
    spec = registry.get("plan_path")
    assert spec is not None
    got = {n: spec.param(n).default for n in ("clearance_mm", "planner", "time_s", "drift_limit_mm", "check_follow")}  # type: ignore[union-attr]
    assert got == {
        "clearance_mm": opt.margin_mm,
        "planner": opt.planner,
        "time_s": opt.search_time_s,
        "drift_limit_mm": opt.drift_limit_mm,
        "check_follow": opt.follow,
    }
    assert spec.param("planner").choices == PLANNERS  # type: ignore[union-attr]
    for name in PLANNERS:
        assert name in parser.format_help(), f"--planner's help lists {name}"


def test_plan_step_default_is_tip_follows() -> None:
    from executive.commands import plan_cmd
    from skills.behaviours.tip_follow import NAVIGATION_GUARDS

    parser = argparse.ArgumentParser()
    plan_cmd.add_arguments(parser)
    assert parser.parse_args(["p.yaml"]).step_mm == next(p.default for p in NAVIGATION_GUARDS if p.name == "step_mm")
