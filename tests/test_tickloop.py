"""The tick loop against an in-process fake pack: pause/resume/step/abort, nudge, safety layer."""

from __future__ import annotations

import threading
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from executive import tree as T
from executive.clock import MissionClock
from executive.journal import Journal, read_journal
from executive.mission import load_mission
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from skills.pack.link import LinkError, PipelinedLinkLike
from tests.support.missions import FakeLink, TForever, TMove, write_mission
from tests.support.packproc import rest_spools

pytestmark = pytest.mark.usefixtures("test_registry")


def make(tmp: Path, tree: str, *, journal: Journal | None = None, extra: str = "") -> tuple[Executive, FakeLink]:
    m = load_mission(write_mission(tmp, tree, extra=extra), load_models=False)
    link = FakeLink()
    clock = MissionClock("lockstep", 50, source=link.pack_time_s)
    ex = Executive(
        T.build_tree(m.root),
        link,
        clock,
        safety=SafetyMonitor(SafetyLimits(tension_limit_n=120.0), lockstep=True),
        journal=journal,
        blackboard=m.blackboard,
    )
    assert ex.setup()
    return ex, link


def node(ex: Executive, path: str):  # noqa: ANN201 - a test skill
    return T.node_paths(ex.root)[path]


MOVE = "sequence: {name: main, children: [{t_ok: {}}, {t_move: {duration_s: 1.0}}]}"


def test_unpaused_run_reference(tmp_path: Path) -> None:
    ex, _ = make(tmp_path, MOVE)
    r = ex.run(max_ticks=1000)
    assert r.outcome == "succeeded" and r.exit_code == 0
    assert r.ticks == 51  # t_ok and t_move start on tick 1 (t = 0); t_move ends at t = 1.0 s
    assert r.results["moved_s"] == "1"


def test_pause_keeps_state_and_resume_continues_where_it_stopped(tmp_path: Path) -> None:
    ex, link = make(tmp_path, MOVE)
    for _ in range(20):
        ex.iterate()
    mover: TMove = node(ex, "main/t_move")
    t0, setpoints, statuses, now = mover.t0, mover.setpoints, T.statuses(ex.root), ex.clock.now()
    ex.post("pause")
    ex.iterate()
    assert ex.state == "paused" and mover.hooks == ["pause"]
    assert link.names()[-1] == "hold", "the pack is told to hold on pause"
    ticks = ex.tick_count
    for _ in range(30):
        ex.iterate()
    assert ex.tick_count == ticks and mover.setpoints == setpoints, "no ticks while paused"
    assert T.statuses(ex.root) == statuses, "every node keeps its state"
    assert ex.clock.now() == pytest.approx(now) and link.t == pytest.approx(now), "lockstep time does not move while paused"
    ex.post("resume")
    r = ex.run(max_ticks=1000)
    assert mover.hooks == ["pause", "resume"]
    assert mover.t0 == t0, "the skill was not re-initialised"
    assert r.outcome == "succeeded" and r.ticks == 51, "same result as the run without a pause"
    assert r.results["moved_s"] == "1"


def test_step_ticks_once_while_paused(tmp_path: Path) -> None:
    ex, link = make(tmp_path, MOVE)
    for _ in range(5):
        ex.iterate()
    ex.post("pause")
    ex.iterate()
    n = ex.tick_count
    ok_step = []
    ex.post("step")
    ex.iterate()
    ok_step.append(ex.tick_count)
    ex.post("step")
    ex.iterate()
    ok_step.append(ex.tick_count)
    assert ok_step == [n + 1, n + 2] and ex.state == "paused"
    assert link.t == pytest.approx((n + 2) * 0.02)
    mover: TMove = node(ex, "main/t_move")
    assert mover.hooks[-1] == "pause" and link.names()[-1] == "hold", "after a step the arm holds again"


def test_abort_halts_tree_and_holds(tmp_path: Path) -> None:
    ex, link = make(tmp_path, "sequence: {children: [{t_forever: {}}]}")
    for _ in range(3):
        ex.iterate()
    ex.post("abort", operator="alice")
    r = ex.run()
    assert r.outcome == "aborted" and r.exit_code == 1 and "alice" in r.reason
    f: TForever = node(ex, "sequence/t_forever")
    assert f.status == Status.INVALID and f.terminated == Status.INVALID, "running skill halted"
    assert link.names()[-2:] == ["spindle", "hold"] and link.commands[-2][1] == (False, 0.0)


def test_commands_refused_with_reason_and_change_nothing(tmp_path: Path) -> None:
    ex, _ = make(tmp_path, "sequence: {children: [{t_forever: {}}]}")
    result: dict[str, tuple[bool, str]] = {}
    t = threading.Thread(target=lambda: ex.run(max_ticks=100000, max_wall_s=20), daemon=True)
    t.start()
    try:
        result["resume"] = ex.request("resume")
        result["step"] = ex.request("step")
        result["bogus"] = ex.request("bogus")
        result["nudge"] = ex.request("nudge", yaw_rad=0.01)
        assert ex.state == "running"
        result["pause"] = ex.request("pause")
        assert ex.state == "paused"
        result["pause2"] = ex.request("pause")
        result["resume2"] = ex.request("resume")
        assert ex.state == "running"
    finally:
        ex.post("abort")
        t.join(10)
    assert not t.is_alive()
    assert result["resume"] == (False, "not paused (state running): nothing to resume")
    assert not result["step"][0] and "pause first" in result["step"][1]
    assert not result["bogus"][0] and "unknown command" in result["bogus"][1]
    assert not result["nudge"][0] and "endoscope" in result["nudge"][1]
    assert result["pause"] == (True, "") and result["pause2"] == (True, "") and result["resume2"] == (True, "")
    assert ex.request("pause", wait_s=0.5)[0] is False, "nothing is accepted after the end"


def test_nudge_goes_to_the_blackboard_for_the_endoscope_skill(tmp_path: Path) -> None:
    ex, _ = make(tmp_path, "sequence: {children: [{t_endoscope: {}}]}")
    ex.iterate()
    ex.post("nudge")  # yaw = pitch = 0: refused
    ex.iterate()
    req_ok = []
    for yaw, pitch in ((0.05, -0.02), (1.0, 0.0)):
        r = ex.post("nudge", yaw_rad=yaw, pitch_rad=pitch)
        ex.iterate()
        assert r.done.is_set()
        req_ok.append((r.ok, r.error))
    assert req_ok[0] == (True, "")
    assert not req_ok[1][0] and "exceeds" in req_ok[1][1]
    endo = node(ex, "sequence/t_endoscope")
    assert endo.got == [{"yaw_rad": 0.05, "pitch_rad": -0.02, "seq": 1}]


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        ("gone", "pack gone"),
        ("fault", "pack fault: stall on spool 3"),
        ("estop", "e-stop: operator button"),
        ("tension", "tension over limit: cable 0 at 150.0 N (limit 120 N)"),
    ],
)
def test_safety_layer_halts_with_reason(tmp_path: Path, fault: str, reason: str) -> None:
    ex, link = make(tmp_path, "sequence: {children: [{t_forever: {}}]}")
    for _ in range(10):
        ex.iterate()
    if fault == "gone":
        link.is_alive = False
    elif fault == "fault":
        link.state_, link.faults = "fault", ["stall on spool 3"]
    elif fault == "estop":
        link.state_, link.faults = "estop", ["operator button"]
    else:
        link.tension = 150.0
    link._publish()
    r = ex.run(max_ticks=100)
    assert r.outcome == "halted" and r.reason.startswith(reason), r.reason
    assert r.ticks == 10, "stopped before the next tick"
    f = node(ex, "sequence/t_forever")
    assert f.terminated == Status.INVALID, "tree halted"
    if fault != "gone":
        assert link.names()[-2:] == ["spindle", "hold"]


def test_stale_telemetry_detected_within_200ms_of_sim_time(tmp_path: Path) -> None:
    ex, link = make(tmp_path, "sequence: {children: [{t_forever: {}}]}")
    for _ in range(10):
        ex.iterate()
    frozen_at = link.t
    link.freeze = True
    r = ex.run(max_ticks=1000)
    assert r.outcome == "halted" and r.reason.startswith("telemetry stale"), r.reason
    assert link.t - frozen_at <= 0.2 + 0.02 + 1e-9


def test_exception_in_a_skill_halts_cleanly(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ex, link = make(tmp_path, "sequence: {children: [{t_forever: {}}]}")

    def boom(self: TForever) -> Status:
        raise ZeroDivisionError("bad maths")

    monkeypatch.setattr(TForever, "update", boom)
    r = ex.run(max_ticks=10)
    assert r.outcome == "halted" and "ZeroDivisionError: bad maths" in r.reason
    assert link.names()[-1] == "hold"


def test_failure_reason_and_results(tmp_path: Path) -> None:
    ex, _ = make(tmp_path, "sequence: {children: [{t_write: {key: defect, value: 0.4}}, {t_fail: {ticks: 2}}]}")
    r = ex.run(max_ticks=10)
    assert r.outcome == "failed" and r.exit_code == 1
    assert r.reason == "t_fail: told to fail"
    assert r.results == {"defect": "0.4"}
    assert "[✕]" in r.tree_text


def test_journal_records_transitions_commands_and_outcome(tmp_path: Path) -> None:
    j = Journal(tmp_path / "run.jsonl")
    ex, _ = make(tmp_path, MOVE, journal=j)
    for _ in range(3):
        ex.iterate()
    ex.post("pause", operator="bob")
    ex.iterate()
    lines = read_journal(tmp_path / "run.jsonl")  # flushed every tick: readable while running
    assert any(r["kind"] == "pause" and r["operator"] == "bob" for r in lines)
    ex.post("resume")
    ex.run(max_ticks=1000)
    j.close()
    recs = read_journal(tmp_path / "run.jsonl")
    kinds = [r["kind"] for r in recs]
    assert kinds[0] == "start" and kinds[-1] == "outcome"
    assert recs[-1]["outcome"] == "succeeded"
    trans = [r for r in recs if r["kind"] == "tree"]
    assert trans[0]["changes"]["main/t_ok"] == "SUCCESS"
    assert any(r["changes"].get("main/t_move") == "SUCCESS" for r in trans)
    assert all(b["tick"] >= a["tick"] for a, b in zip(recs, recs[1:]))
    assert any(r["kind"] == "blackboard" and "moved_s" in r["changes"] for r in recs)


class _Recorder:
    """Records the calls the tick loop makes; can be told to break."""

    def __init__(self, break_on: str | None = None) -> None:
        self.calls: list[str] = []
        self.break_on = break_on

    def __getattr__(self, name: str):  # noqa: ANN204
        def call(*args: object, **kwargs: object) -> None:
            self.calls.append(name)
            if name == self.break_on:
                raise RuntimeError("disk full")

        return call


def test_recorder_gets_ticks_tree_and_telemetry(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, MOVE), load_models=False)
    link = FakeLink()
    rec = _Recorder()
    ex = Executive(T.build_tree(m.root), link, MissionClock("lockstep", 50, source=link.pack_time_s), recorder=rec)
    r = ex.run(max_ticks=100)
    assert r.outcome == "succeeded"
    assert rec.calls.count("begin_tick") == r.ticks
    assert rec.calls.count("log_tree") == r.ticks and rec.calls.count("log_telemetry") >= r.ticks - 1
    assert rec.calls.index("begin_tick") < rec.calls.index("log_tree")
    assert "event" in rec.calls, "the outcome goes to the recording's log"


def test_a_failing_recorder_never_stops_the_run(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, MOVE), load_models=False)
    link = FakeLink()
    rec = _Recorder(break_on="log_tree")
    ex = Executive(T.build_tree(m.root), link, MissionClock("lockstep", 50, source=link.pack_time_s), recorder=rec)
    r = ex.run(max_ticks=100)
    assert r.outcome == "succeeded" and r.ticks == 51
    assert rec.calls.count("log_tree") == 1, "the recorder is dropped after its first failure"
    warn = [x for x in ex.journal.records if x["kind"] == "warning"]
    assert len(warn) == 1 and "disk full" in warn[0]["text"]


def test_a_terminate_hook_that_raises_does_not_stop_the_others_halting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ex, link = make(tmp_path, "parallel: {children: [{t_move: {duration_s: 100}}, {t_forever: {}}]}")
    for _ in range(3):
        ex.iterate()

    def bad_terminate(self: TMove, new_status: Status) -> None:
        raise RuntimeError("cannot stop")

    monkeypatch.setattr(TMove, "terminate", bad_terminate)
    ex.post("abort")
    r = ex.run()
    assert r.outcome == "aborted"
    f = node(ex, "parallel/t_forever")
    assert f.terminated == Status.INVALID, "the other running skill was halted too"
    assert link.names()[-2:] == ["spindle", "hold"], "and the pack made safe"


class _Sender(py_trees.behaviour.Behaviour):
    """Sends a setpoint every tick; at tick ``bad_at`` one beyond the spool stroke. ``resend``:
    keeps sending afterwards (a motion skill); otherwise it succeeds on the next tick without one."""

    def __init__(self, name: str, bad_at: int, resend: bool) -> None:
        super().__init__(name)
        self.bad_at, self.resend, self.n = bad_at, resend, 0
        self.errors: list[str] = []
        self.times: list[float] = []
        self.link = None
        self.clock = None

    def setup(self, **kwargs) -> None:  # noqa: ANN003 - py_trees passes the executive's kwargs
        self.link, self.clock = kwargs.get("link"), kwargs.get("clock")

    def update(self) -> Status:
        self.n += 1
        self.times.append(self.clock.now())
        if self.n > self.bad_at and not self.resend:
            return Status.SUCCESS
        rest = rest_spools(0.0)
        spools = [250.0 if self.n == self.bad_at else rest[0]] + rest[1:]
        try:
            self.link.setpoint(spools, 0.0)
        except LinkError as exc:
            self.errors.append(str(exc))
            self.feedback_message = str(exc)
            return Status.FAILURE
        return Status.RUNNING if self.n < 20 else Status.SUCCESS


@pytest.fixture(scope="module")
def real_pack():  # type: ignore[no-untyped-def]
    from tests.support.packproc import start_pack, start_router
    from tests.support.ports import free_port

    port = free_port()
    with start_router(port), start_pack(port, "r1"):
        yield port


def _real_run(port: int, sender: _Sender) -> tuple[Executive, Journal, object]:
    from executive.packlink import PackLink

    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    assert link.wait_alive(10.0)
    link.state()
    link.reset()
    clock = MissionClock("lockstep", 25, source=link.pack_time_s)
    journal = Journal(None)
    root = py_trees.composites.Sequence("main", memory=True, children=[sender])
    ex = Executive(root, link, clock, safety=SafetyMonitor(SafetyLimits(), lockstep=True), journal=journal)
    return ex, journal, link


@pytest.mark.parametrize("resend", [True, False])
def test_lockstep_refused_setpoint_on_the_advance_reaches_the_skill(real_pack: int, resend: bool) -> None:
    sender = _Sender("sender", bad_at=3, resend=resend)
    ex, journal, link = _real_run(real_pack, sender)
    try:
        assert isinstance(link, PipelinedLinkLike) and link.batch_setpoints, "lockstep with a PackLink: setpoints ride on the advance"
        r = ex.run(max_ticks=100)
        if resend:
            assert r.outcome == "failed", r
            assert sender.errors and "pack refused setpoint: spools_mm[0] = 250" in sender.errors[0]
            assert "pack refused setpoint" in r.reason
        else:
            assert r.outcome == "halted" and "pack refused setpoint" in r.reason and "did not send another" in r.reason, r
        assert sender.times[3] == sender.times[2], "the refused tick's advance did not happen: no mission time passed"
        sps = [rec for rec in journal.records if rec["kind"] == "cmd" and rec.get("command") == "setpoint"]
        assert [rec["ok"] for rec in sps][:3] == [True, True, False], "every setpoint journaled with the pack's answer"
        assert sum(1 for rec in journal.records if rec["kind"] == "warning" and "advance did not happen" in rec["text"]) == 1
    finally:
        link.close()


def test_each_telemetry_frame_is_recorded_once(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, "sequence: {children: [{t_forever: {}}]}"), load_models=False)
    link = FakeLink()
    rec = _Recorder()
    ex = Executive(T.build_tree(m.root), link, MissionClock("lockstep", 50, source=link.pack_time_s), recorder=rec)
    assert ex.setup()
    for _ in range(5):
        ex.iterate()
    assert rec.calls.count("log_telemetry") == 5, "a new frame every tick (the fake publishes one per advance)"
    link.freeze = True  # the pack stops publishing: the same frame stays the newest
    for _ in range(5):
        ex.iterate()
    assert rec.calls.count("log_telemetry") == 6, "the last frame published (by the 5th advance) once, then nothing"
    assert link.batch_setpoints, "lockstep: the link is told to carry each setpoint on the advance"


class _PlainLink:
    """A link with the skills' and the safety layer's methods but not the pipelined advance."""

    robot_id = "r1"

    def advance(self, dt_s: float) -> None:
        return None


def test_a_link_without_the_pipelined_advance_is_refused_clearly(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, MOVE), load_models=False)
    fake = FakeLink()
    assert isinstance(fake, PipelinedLinkLike)  # the fake is a link the executive takes (positive control)
    Executive(T.build_tree(m.root), fake, MissionClock("lockstep", 50, source=fake.pack_time_s))
    with pytest.raises(TypeError, match="does not implement skills.pack.link.PipelinedLinkLike"):
        Executive(T.build_tree(m.root), _PlainLink(), MissionClock("lockstep", 50, source=fake.pack_time_s))  # type: ignore[arg-type]
