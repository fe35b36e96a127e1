"""MissionClock: modes, the tick schedule, paused time excluded."""

from __future__ import annotations

import pytest

from executive.clock import MissionClock, parse_clock_mode


@pytest.mark.parametrize(
    ("text", "mode", "factor"), [("lockstep", "lockstep", 0.0), ("realtime", "realtime", 1.0), ("x4", "x4", 4.0), ("X2.5", "x2.5", 2.5)]
)
def test_parse(text: str, mode: str, factor: float) -> None:
    assert parse_clock_mode(text) == (mode, factor)


@pytest.mark.parametrize("bad", ["", "fast", "x0", "x-2", "x2000", "4x"])
def test_parse_rejects_with_the_accepted_forms(bad: str) -> None:
    with pytest.raises(ValueError, match="lockstep, realtime or xN"):
        parse_clock_mode(bad)


def test_lockstep_follows_the_pack_time() -> None:
    t = [None]
    c = MissionClock("lockstep", 50, source=lambda: t[0])
    assert c.now() == 0.0 and c.tick_period_s == pytest.approx(0.02)
    c.advanced(0.02)
    assert c.now() == pytest.approx(0.02), "own count until the pack reports a time"
    t[0] = 12.5
    assert c.now() == 12.5
    assert c.wait_next_tick() == 0.0, "lockstep never sleeps: the pack's advance paces the loop"


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


@pytest.mark.parametrize(("mode", "factor"), [("realtime", 1.0), ("x4", 4.0)])
def test_realtime_and_xn_pace_on_the_wall(mode: str, factor: float) -> None:
    w = FakeWall()
    c = MissionClock(mode, 50, wall=w, sleep=w.sleep)
    for _ in range(10):
        c.wait_next_tick()
        w.t += 0.001  # the tick's own work
    assert w.slept[-1] == pytest.approx(0.02 / factor - 0.001)
    assert c.now() == pytest.approx((w.t - 100.0) * factor), "without a pack time: wall time x factor"


def test_late_loop_reanchors_instead_of_bursting() -> None:
    w = FakeWall()
    c = MissionClock("realtime", 50, wall=w, sleep=w.sleep)
    c.wait_next_tick()
    w.t += 1.0  # a stall
    late = c.wait_next_tick()
    assert late > 0.9 and c.late_ticks == 1
    w.slept.clear()
    c.wait_next_tick()
    assert w.slept == [pytest.approx(0.02)], "the next tick is one period after the stall, not at once"


def test_pause_excludes_paused_time_in_every_mode() -> None:
    pack = [10.0]
    c = MissionClock("realtime", 50, source=lambda: pack[0])
    pack[0] = 11.0
    c.pause()
    pack[0] = 50.0
    assert c.paused and c.now() == pytest.approx(11.0), "frozen while paused"
    c.resume()
    assert c.now() == pytest.approx(11.0)
    pack[0] = 52.0
    assert c.now() == pytest.approx(13.0)
