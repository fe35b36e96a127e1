"""The command line's conventions: help and version exit 0 on stdout; a bare ``onwing``, an unknown
command or option exits 2 with the usage of the command concerned on stderr and the nearest name."""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from executive.cli import COMMANDS, did_you_mean, main

REPO = Path(__file__).resolve().parents[1]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_bare_onwing_exits_2_with_the_command_list_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run([], capsys)
    assert code == 2 and out == ""
    assert err.startswith("usage: onwing") and "give a command" in err
    for name in ("run", "validate", "remote", "recover"):
        assert f"  {name} " in err, f"{name} is not listed"


@pytest.mark.parametrize(
    ("argv", "hint"),
    [(["--bogus"], "see `onwing --help`"), (["-v"], "did you mean '--version'?"), (["--verison"], "did you mean '--version'?")],
)
def test_unknown_top_level_option_exits_2(argv: list[str], hint: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(argv, capsys)
    assert code == 2 and out == ""
    assert err.startswith("usage: onwing [-h] [--version] COMMAND"), err
    assert f"unrecognized arguments: {argv[0]}" in err and hint in err, err


def test_misspelt_command_gets_did_you_mean(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(["valdate", "m.yaml"], capsys)
    assert code == 2 and out == ""
    assert "unknown command 'valdate'; did you mean 'validate'?" in err and err.startswith("usage: onwing")
    code, _out, err = _run(["zzzz"], capsys)
    assert code == 2 and "choose one of: " + ", ".join(COMMANDS) in err


def test_unknown_option_of_a_command_shows_that_commands_usage(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(["run", "m.yaml", "--clok", "realtime"], capsys)
    assert code == 2 and out == ""
    assert err.startswith("usage: onwing run "), "the usage is run's, not the top level's"
    assert "--clock CLOCK" in err
    assert err.rstrip().endswith("onwing run: error: unrecognized arguments: --clok realtime; did you mean '--clock'?"), err


def test_nested_command_reports_its_own_usage(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = _run(["robot", "show", "--tabel"], capsys)
    assert code == 2 and err.startswith("usage: onwing robot show"), err
    assert "onwing robot show: error: unrecognized arguments: --tabel" in err


def test_invalid_choice_gets_did_you_mean(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = _run(["remote", "stats"], capsys)
    assert code == 2 and err.startswith("usage: onwing remote")
    assert "invalid choice: 'stats'" in err and "did you mean 'status'?" in err


def test_missing_argument_exits_2_with_usage(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = _run(["validate"], capsys)
    assert code == 2 and err.startswith("usage: onwing validate") and "required: mission" in err


def test_help_and_version_exit_0_on_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(["--help"], capsys)
    assert code == 0 and err == "" and "commands:" in out and "plan-path" in out
    code, out, err = _run(["run", "--help"], capsys)
    assert code == 0 and err == "" and out.startswith("usage: onwing run ")
    code, out, err = _run(["--version"], capsys)
    assert code == 0 and out.strip() == f"onwing {metadata.version('onwing')}"


def test_did_you_mean_compares_options_without_their_dashes() -> None:
    opts = ["-h", "--help", "--clock", "--out", "--headless"]
    assert did_you_mean("--clok", opts) == "did you mean '--clock'?"
    assert did_you_mean("--bogus", opts) == "", "the shared '--' must not make every option look close"
    assert did_you_mean("-c", opts) == "did you mean '--clock'?"
    assert did_you_mean("valdate", ["validate", "run"]) == "did you mean 'validate'?"


def test_the_installed_entry_point_exits_2_when_bare() -> None:
    r = subprocess.run([sys.executable, "-m", "executive.cli"], capture_output=True, text=True, cwd=str(REPO), timeout=60)
    assert r.returncode == 2 and r.stdout == "" and "give a command" in r.stderr
