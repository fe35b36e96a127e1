"""The ``replay_setpoints`` skill: recorded setpoints out one per tick, as recorded, under a guard; and under the executive."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive.clock import MissionClock
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from skills.behaviours.replay_setpoints import GUARD_KEY, SETPOINTS_KEY, RecordedSetpoints, ReplaySetpoints
from skills.pack.protocol import Telemetry
from tests.support.fakes import FakeClock, FakeEvents, FakeLink, setup_tree, tick_tree


def _path(n: int = 12) -> RecordedSetpoints:
    """A way out: feed 6 mm -> 0, the first spool unwinding with it."""
    feeds = np.linspace(6.0, 0.0, n)
    return RecordedSetpoints(([0.5 * f] + [0.0] * 23, float(f)) for f in feeds)


def _put(**entries: object) -> None:
    c = py_trees.blackboard.Client(name="test")
    for k, v in entries.items():
        c.register_key(key=k, access=py_trees.common.Access.WRITE)
        c.set(k, v)


class _Guard:
    """Says stop once the measured feed is below ``stop_below_mm``; counts its checks."""

    metric = "drift_mm"

    def __init__(self, stop_below_mm: float = -1.0) -> None:
        self.stop_below_mm = stop_below_mm
        self.checked_at: list[float] = []

    def check(self, telemetry: Telemetry) -> tuple[float, str]:
        self.checked_at.append(telemetry.drum_feed_mm)
        if telemetry.drum_feed_mm < self.stop_below_mm:
            return 9.0, f"below {self.stop_below_mm:g} mm"
        return 0.5, ""


def _at_start(link: FakeLink, path: RecordedSetpoints) -> None:
    """The fake pack where the arm is at the start of the replay."""
    link.spools = np.asarray(path[0][0], dtype=float)
    link.spool_target = link.spools.copy()
    link.feed = link.feed_target = path[0][1]


def _skill(link: FakeLink, clock: FakeClock, events: FakeEvents | None = None, **params: object) -> ReplaySetpoints:
    s = ReplaySetpoints("out", **params)
    setup_tree(s, link=link, clock=clock, events=events or FakeEvents())
    return s


def test_sends_every_setpoint_once_per_tick_as_recorded_then_waits_to_reach_the_last() -> None:
    path = _path()
    _put(**{SETPOINTS_KEY: path})
    link, clock = FakeLink(tau_s=0.05, drum_speed_mm_s=50.0), FakeClock()
    _at_start(link, path)
    s = _skill(link, clock)
    ticks: list[int] = []
    status = tick_tree(s, link, clock, max_ticks=500, on_tick=ticks.append)
    assert status == Status.SUCCESS, s.failure_reason
    assert [(sp, f) for _t, sp, f in link.setpoints] == [(list(sp), f) for sp, f in path], "each setpoint once, in order, unchanged"
    assert [t for t, _sp, _f in link.setpoints] == pytest.approx([i * 0.02 for i in range(len(path))]), "one per tick"
    assert len(ticks) > len(path), "then it waited for the pack to reach the last one"
    tel = link.latest()
    assert abs(tel.drum_feed_mm) < 0.5 and abs(tel.spool_pos_mm[0]) < 0.5
    assert repr(path) == "RecordedSetpoints(12, feed 6.0..0.0 mm)"


def test_the_guard_runs_every_n_setpoints_and_at_every_settling_tick_and_fails_the_skill_with_its_reason() -> None:
    path = _path(12)
    guard = _Guard()
    _put(**{SETPOINTS_KEY: path, GUARD_KEY: guard})
    link, clock = FakeLink(tau_s=0.05, drum_speed_mm_s=50.0), FakeClock()
    _at_start(link, path)
    events = FakeEvents()
    s = _skill(link, clock, events, guard_key=GUARD_KEY, guard_every=5)
    n_ticks: list[int] = []
    assert tick_tree(s, link, clock, max_ticks=500, on_tick=n_ticks.append) == Status.SUCCESS
    settle_ticks = len(n_ticks) - len(path)
    assert len(guard.checked_at) == 3 + settle_ticks, "before setpoints 0, 5 and 10, then every tick until the last is reached"
    assert events.scalars["drift_mm"] == [0.5] * len(guard.checked_at) and s.max_guard_value == 0.5

    py_trees.blackboard.Blackboard.clear()
    guard = _Guard(stop_below_mm=3.5)
    _put(**{SETPOINTS_KEY: path, GUARD_KEY: guard})
    link, clock = FakeLink(tau_s=0.01, drum_speed_mm_s=500.0), FakeClock()
    _at_start(link, path)
    s = _skill(link, clock, guard_key=GUARD_KEY, guard_every=1)
    assert tick_tree(s, link, clock, max_ticks=500) == Status.FAILURE
    assert s.failure_reason == "below 3.5 mm"
    sent = [f for _t, _sp, f in link.setpoints]
    assert sent == [f for _sp, f in path][: len(sent)] and min(sent) >= 3.0, "nothing sent after the guard said stop"
    assert guard.checked_at[-1] < 3.5 <= guard.checked_at[-2]


@pytest.mark.parametrize(
    ("entries", "params", "reason"),
    [
        ({}, {}, "no setpoints to replay in 'replay_setpoints'"),
        ({SETPOINTS_KEY: [([0.0] * 24, 1.0), ([0.0] * 23, 0.0)]}, {}, "replay_setpoints[1] needs 24 finite spool positions"),
        ({SETPOINTS_KEY: [([0.0] * 24, float("nan"))]}, {}, "replay_setpoints[0] needs 24 finite"),
        ({SETPOINTS_KEY: [(1.0, 2.0, 3.0)]}, {}, "replay_setpoints[0] is not a (spools_mm, drum_feed_mm) pair"),
        ({SETPOINTS_KEY: [([0.0] * 24, 0.0)], "g": "not a guard"}, {"guard_key": "g"}, "'g' holds no guard"),
    ],
)
def test_bad_input_fails_with_a_clear_reason_and_sends_nothing(entries: dict[str, object], params: dict[str, object], reason: str) -> None:
    _put(**entries)
    link, clock = FakeLink(), FakeClock()
    s = _skill(link, clock, **params)
    assert tick_tree(s, link, clock, max_ticks=5) == Status.FAILURE
    assert s.failure_reason.startswith(reason), s.failure_reason
    assert link.setpoints == []


def test_a_pack_that_does_not_get_there_fails_after_the_settle_timeout() -> None:
    path = _path(3)
    _put(**{SETPOINTS_KEY: path})
    link, clock = FakeLink(drum_speed_mm_s=0.0), FakeClock()  # the drum cannot move
    _at_start(link, path)
    s = _skill(link, clock, settle_timeout_s=0.0)
    assert tick_tree(s, link, clock, max_ticks=50) == Status.FAILURE
    assert s.failure_reason == "the arm did not reach feed 0.0 mm within 0 s"


def test_refused_setpoint_fails_the_skill_with_the_packs_reason() -> None:
    path = _path(4)
    _put(**{SETPOINTS_KEY: path})
    link, clock = FakeLink(), FakeClock()
    link.refuse = "spool 0 beyond its stroke"
    s = _skill(link, clock)
    assert tick_tree(s, link, clock, max_ticks=5) == Status.FAILURE
    assert s.failure_reason == "the pack refused the setpoint: spool 0 beyond its stroke"


def test_a_one_skill_tree_under_the_executive_retracts_and_holds_or_stops_on_the_guard() -> None:
    path = _path(20)
    for guard, outcome in ((_Guard(), "succeeded"), (_Guard(stop_below_mm=2.0), "failed")):
        py_trees.blackboard.Blackboard.clear()
        link = FakeLink(tau_s=0.02, drum_speed_mm_s=100.0)
        _at_start(link, path)
        skill = ReplaySetpoints("retract_along_journal", guard_key=GUARD_KEY)
        ex = Executive(
            skill,
            link,
            MissionClock("lockstep", 50),
            safety=SafetyMonitor(SafetyLimits(tension_limit_n=120.0), lockstep=True),
            blackboard={SETPOINTS_KEY: path, GUARD_KEY: guard},
            heartbeat_s=None,
        )
        r = ex.run(max_ticks=1000)
        assert r.outcome == outcome, r.reason
        assert link.commands[-1] == "hold", "the arm holds at the end either way"
        if outcome == "failed":
            assert skill.failure_reason == "below 2 mm" and r.reason == "retract_along_journal: below 2 mm"
            assert link.latest().drum_feed_mm > 1.0
        else:
            assert abs(link.latest().drum_feed_mm) < 0.5
        assert any(rec["kind"] == "blackboard" and rec["changes"][SETPOINTS_KEY] == repr(path) for rec in ex.journal.records)
