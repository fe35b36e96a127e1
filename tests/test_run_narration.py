"""What happens during ``onwing run`` is said on stderr (operator commands, refusals, skills
starting and ending, the pack's watchdog holds), and after an abort the summary says where the
arm was left, the command that retracts it, and what had succeeded before."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from executive import tree as T
from executive.commands.run_cmd import _where_the_arm_is
from executive.journal import RunFolder, read_journal
from tests.support.missions import ROBOT
from tests.support.ports import free_port
from tests.support.remote import remote, wait_for

REPO = Path(__file__).resolve().parents[1]


def test_operator_commands_skills_and_the_abort_are_said_and_the_summary_says_where_the_arm_is(tmp_path: Path) -> None:
    m = tmp_path / "said.yaml"
    m.write_text(
        f"mission: said\nrobot: {ROBOT}\npack: {{robot_id: said}}\n"
        "tree:\n  sequence: {children: [{uncoil: {feed_mm: 20.0}}, {wait: {duration_s: 3600}}]}\n"
    )
    port = free_port()
    out = tmp_path / "runs"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "executive.cli",
            "run",
            str(m),
            "--headless",
            "--no-record",
            "--out",
            str(out),
            "--listen",
            f"tcp/127.0.0.1:{port}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=str(REPO),
    )
    try:

        def active() -> list[str]:
            r = remote(port, "status", "--id", "said", "--json", "--timeout", "5")
            return json.loads(r.stdout)["status"]["active_path"] if r.returncode == 0 else []

        assert wait_for(lambda: active()[-1:] == ["wait"], 300), "the uncoil ended and the wait began"
        assert remote(port, "pause", "--id", "said", "--operator", "carol").returncode == 0
        n = remote(port, "nudge", "--id", "said", "--operator", "carol", "--yaw-deg", "3")
        assert n.returncode == 1, "no endoscope skill runs: refused"
        assert remote(port, "abort", "--id", "said", "--operator", "carol").returncode == 0
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 1, stderr
    said = [ln for ln in stderr.splitlines() if ln.startswith("onwing run: [")]
    text = "\n".join(said)
    for words in (
        "sequence/uncoil: started",
        "sequence/uncoil: succeeded",
        "sequence/wait: started",
        "operator carol: pause: the mission waits, the pack holds the arm",
        "operator carol: nudge refused: no endoscope-mode skill is running",
        "operator carol: abort",
        "error: mission aborted: aborted by carol",
    ):
        assert words in text, f"{words!r} not said:\n{stderr}"
    order = [next(i for i, ln in enumerate(said) if w in ln) for w in ("uncoil: started", "uncoil: succeeded", "pause", "abort")]
    assert order == sorted(order), "said as it happened"
    (folder,) = out.glob("said-*")
    journal = folder / "journal.jsonl"
    assert "outcome   ABORTED: aborted by carol" in stdout
    feed = [r["drum_feed_mm"] for r in read_journal(journal) if r["kind"] == "telemetry"][-1]
    assert feed == pytest.approx(20.0, abs=1.0)
    assert "arm       held by the pack at feed 20." in stdout and f"to retract it: onwing recover --journal {journal}" in stdout, stdout
    tree = stdout[stdout.index("tree ") :]
    assert "uncoil [✓]" in tree, f"the uncoil had succeeded before the abort:\n{tree}"
    assert "wait [*]" in tree, "the wait was running when the abort came"


def test_the_summary_of_a_run_that_stopped_at_home_gives_no_recover_command(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    home = _where_the_arm_is(SimpleNamespace(folder=folder, feed_mm=0.1, embedded=False))  # type: ignore[arg-type]
    assert home == ["arm       at feed 0.1 mm: out of the engine, nothing to recover"]
    deep = _where_the_arm_is(SimpleNamespace(folder=folder, feed_mm=78.4, embedded=True))  # type: ignore[arg-type]
    assert f"feed 78.4 mm (measured), in the engine; to retract it: onwing recover --journal {folder.journal}" in deep[0]
    assert "embedded simulated pack stopped with this run" in deep[1]
    unknown = _where_the_arm_is(SimpleNamespace(folder=folder, feed_mm=None, embedded=False))  # type: ignore[arg-type]
    assert "unknown" in unknown[0] and "onwing recover --journal" in unknown[0]


def test_a_watchdog_hold_is_counted_by_the_link_and_said_once() -> None:
    import py_trees

    from executive.clock import MissionClock
    from executive.runner import Executive
    from tests.support.fakes import FakeLink

    said: list[str] = []
    link = FakeLink()
    ex = Executive(py_trees.behaviours.Running(name="r"), link, MissionClock("lockstep", 50), say=said.append)
    link.health = SimpleNamespace(watchdog_holds=0)  # type: ignore[attr-defined]
    ex._tell_pack(None)
    assert said == []
    link.health.watchdog_holds = 2  # type: ignore[attr-defined]
    ex._tell_pack(None)
    assert len(said) == 1 and "its watchdog held the arm" in said[0] and "(2 times)" in said[0]
    ex._tell_pack(None)
    assert len(said) == 1, "each hold is said once"
    assert any(r["kind"] == "event" and "watchdog" in r["text"] for r in ex.journal.records), "and journalled"


def test_the_link_counts_each_watchdog_hold_in_the_telemetry() -> None:
    import threading

    import msgspec

    from executive.packlink import PackLink, TelemetryHealth
    from skills.pack import protocol as P

    link = PackLink.__new__(PackLink)  # the frame handler alone, no session
    link._lock, link.health = threading.Lock(), TelemetryHealth()
    link._latest_pub = link._latest = link._pack_time_s = None
    link._latest_pub_wall = link._latest_wall = 0.0
    link.counts = P.DEFAULT_COUNTS  # the shipped arm's, as a pack that has not described itself
    link._wd_fed_seen = link._tel_new = False
    link.watchdog_trip = None
    z = [0.0] * link.counts.spools

    def frame(seq: int, ok: bool) -> SimpleNamespace:
        t = P.Telemetry(
            P.SCHEMA, seq, 0.01 * seq, "ok" if ok else "hold", [], z, z, z, [0.0] * link.counts.cables, 0.0, 0.0, 0.0, False, ok, seq
        )
        return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: msgspec.msgpack.encode(t)))

    for seq, ok in enumerate([False, True, True, False, False, True, False], start=1):
        link._on_telemetry(frame(seq, ok))  # type: ignore[arg-type]
    assert link.health.frames == 7 and link.health.watchdog_holds == 2, "ok -> not ok twice; not before the first command"


def test_the_tree_after_a_failure_shows_what_had_succeeded(tmp_path: Path) -> None:
    from executive.clock import MissionClock
    from executive.mission import load_mission
    from executive.runner import Executive
    from tests.support.fakes import FakeLink
    from tests.support.missions import write_mission

    tree = (
        "selector: {name: mission, children: [\n"
        "  {sequence: {name: repair, children: [{wait: {name: uncoil, duration_s: 0.04}}, {check: {name: verify, expression: 'n == 2'}}]}},\n"
        "  {sequence: {name: fallback, children: [{wait: {name: retract, duration_s: 0.04}}, {check: {name: repaired, expression: 'n == 3'}}]}}]}"
    )
    m = load_mission(write_mission(tmp_path, tree, extra="blackboard: {n: 1}\n"), load_models=False)
    root = T.build_tree(m.root)
    r = Executive(root, FakeLink(), MissionClock("lockstep", 50), blackboard=m.blackboard).run(max_ticks=50)
    assert r.outcome == "failed", r.reason
    st = T.statuses(root)
    assert st["mission/repair/uncoil"] == st["mission/repair"] == "INVALID", "the selector cleared the branch it left"
    for words in ("uncoil [✓]", "verify [✕]", "repair [✕]", "retract [✓]", "repaired [✕]", "mission [✕]"):
        assert words in r.tree_text, f"{words!r} not in\n{r.tree_text}"
