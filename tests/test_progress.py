"""The run's progress on stderr: phases, the running skill, insertion, times, the estimate, compiles."""

from __future__ import annotations

import io
import time
import types
from pathlib import Path

import pytest

from executive import progress as P
from skills.models import codegen


class _Clock:
    """A stand-in for the ``time`` module the progress reads (monotonic under the test's control)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return time.time()


def _status(tick: int, sim_s: float, *path: str, state: str = "running") -> types.SimpleNamespace:
    return types.SimpleNamespace(tick=tick, sim_time_s=sim_s, active_path=list(path), state=state)


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("ONWING_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_plain_lines_name_the_phase_then_the_skill_insertion_and_times(cache: Path) -> None:
    """Without a terminal: a line at each phase and skill change, and one every ``every_s`` seconds."""
    out = io.StringIO()
    metrics = {"insertion_mm": 412.35, "drift_mm": 1.234}
    prog = P.RunProgress("demo", "mission: text", stream=out, live=False, every_s=0.2, metrics=lambda: metrics).start()
    try:
        prog.phase("starting the simulated pack")
        time.sleep(0.6)
        prog.update(_status(1, 0.04, "root", "navigate", "follow"))
        time.sleep(0.6)
    finally:
        prog.stop("aborted", 0.04)
    text = out.getvalue()
    assert "onwing run: starting the simulated pack" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("onwing run: follow"))
    assert "insertion 412.4 mm" in line and "drift 1.23 mm" in line and "mission 0 s" in line and "wall " in line
    assert "left: not known (first run of this mission)" in line
    assert text.count("onwing run: follow") >= 2, "no periodic line after the skill's first"
    assert not list(cache.glob("timings/*.json")), "an aborted run must not become the next run's timeline"


def test_the_estimate_comes_from_the_last_run_at_this_runs_rate(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A finished run's timeline, lined up with the running skill, at this run's wall-per-mission-second."""
    clock = _Clock()
    monkeypatch.setattr(P, "time", clock)
    first = P.RunProgress("demo", "same text", stream=io.StringIO(), live=False)
    first.update(_status(1, 0.0, "root", "uncoil"))
    first.update(_status(2, 100.0, "root", "follow"))
    first.stop("succeeded", 300.0)
    saved = P.Timeline.load(P.timings_path("demo", "same text"))
    assert saved is not None and saved.starts == [("root/uncoil", 0.0), ("root/follow", 100.0)] and saved.end_s == 300.0

    second = P.RunProgress("demo", "same text", stream=io.StringIO(), live=False)
    second.update(_status(1, 0.0, "root", "uncoil"))
    assert second.left_s() is None, "no rate yet"
    clock.now += 10.0
    second.update(_status(100, 100.0, "root", "follow"))  # the follow starts at 100 s, as before
    clock.now += 5.0
    second.update(_status(150, 150.0, "root", "follow"))  # 0.1 s of wall a second of mission time
    left = second.left_s()
    assert left is not None and left == pytest.approx(150.0 * 0.1)
    assert "left ~15 s" in second._line(second._status, clock.now)

    changed = P.RunProgress("demo", "other text", stream=io.StringIO(), live=False)
    assert changed._history is None, "a changed mission file starts a new timeline"


def test_a_compile_shows_which_function_n_of_n_and_its_time() -> None:
    now = 50.0
    jobs = [
        codegen.CompileJob("fk_small", Path("a.so"), 10, "-O2", state="done", queued_s=1.0, started_s=1.0, finished_s=3.0),
        codegen.CompileJob("tip_follow_gn", Path("b.so"), 900_000, "-O1", state="compiling", queued_s=2.0, started_s=20.0),
        codegen.CompileJob("mach_pose_jac", Path("c.so"), 50, "-O2", state="queued", queued_s=2.5),
    ]
    what, done, total = P._compile_text(jobs, [("sbend_ends_12", "hw_sim", time.time() - 7.0)], now)
    assert (done, total) == (1, 3)
    assert what.startswith("tip_follow_gn 30 s") and "sbend_ends_12 for hw_sim 7 s" in what


def test_format_duration_reads_as_an_operator_would() -> None:
    assert P.format_duration(42.4) == "42 s"
    assert P.format_duration(185) == "3 min 05 s"
    assert P.format_duration(3720) == "1 h 02 min"
    assert P.format_duration(-3) == "0 s"


def test_closing_keeps_the_timeline_and_goes_on_naming_the_phases(cache: Path) -> None:
    """After the last tick the lines go on (closing, compacting, the report) until stop."""
    out = io.StringIO()
    prog = P.RunProgress("demo", "closing text", stream=out, live=False, every_s=0.2).start()
    try:
        prog.update(_status(1, 0.0, "root", "uncoil"))
        prog.update(_status(2, 12.0, "root", "retract"))
        prog.closing("succeeded", 20.0)
        assert P.Timeline.load(P.timings_path("demo", "closing text")) is not None
        prog.update(_status(3, 20.04, "root", "retract"))  # a late status does not bring the tick line back
        prog.phase("writing the report")
        time.sleep(0.7)
    finally:
        prog.stop("succeeded", 20.0)
    tail = out.getvalue().split("onwing run: closing the run", 1)[1]
    assert "onwing run: writing the report" in tail
    assert "retract" not in tail.split("onwing run: writing the report", 1)[1]


def test_a_run_reports_its_own_compiles_not_an_earlier_runs(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A second run in one process (the tests, a script) does not print the first run's compiles as its own."""
    earlier = codegen.CompileJob("fk_earlier", Path("e.so"), 10, "-O2", state="done", queued_s=1.0, started_s=1.0, finished_s=2.0)
    jobs = [earlier]
    monkeypatch.setattr(codegen, "jobs", lambda: list(jobs))
    out = io.StringIO()
    prog = P.RunProgress("demo", "mission: text", stream=out, live=False, every_s=0.2).start()
    try:
        now = time.monotonic()
        jobs.append(codegen.CompileJob("fk_this_run", Path("t.so"), 10, "-O2", state="done", queued_s=now, started_s=now, finished_s=now))
        time.sleep(1.2)
    finally:
        prog.stop("aborted", 0.0)
    text = out.getvalue()
    assert "compiled fk_this_run (1 of 1)" in text, text  # positive control: this run's compile is said
    assert "fk_earlier" not in text, text
