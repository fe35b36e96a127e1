"""The motion bases (``skills/behaviours/motion.py``) against the in-process fake pack.

The streamer's interpolation at the feed speed and its pause; and, through tip_follow with
the solvers replaced by small fakes, what every stepped motion skill shares: pause holds and
resume carries on, a link error becomes a failure (never an exception out of ``update``), a
step that never comes fails after its bound, and the lockstep executor lets the work finish
before the pack steps. Each skill's own behaviour is in ``tests/test_skill_<skill>.py``.
"""

from __future__ import annotations

import sys
import threading
import time
import types
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import MotionStreamer, Waypoint
from skills.behaviours.tip_follow import TipFollow
from skills.models.arm import Arm
from skills.models.cables import spool_positions
from tests.support.fakes import FakeLink, LockstepExecutor, tick_tree
from tests.support.motion import FakeFollower, FakeStep, motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


# --------------------------------------------------------------------- streamer
def test_streamer_interpolates_at_feed_speed(arm: Arm) -> None:
    link = FakeLink()
    q = arm.zero_q()
    st = MotionStreamer(arm, link, Waypoint(0.0, q, np.zeros(24)))
    q1 = q.copy()
    q1[11, 0] = 0.01
    st.push(Waypoint(2.0, q1, spool_positions(arm, q1)))
    feeds = [st.step(0.02)[1] for _ in range(60)]
    # 2 mm at 2 mm/s: 1 s = 50 ticks, linear in between
    assert feeds[24] == pytest.approx(0.5 * 2.0 * 25 / 25 * 0.02 * 25 / 0.5, rel=1e-6)
    assert feeds[49] == pytest.approx(2.0)
    assert st.idle and feeds[-1] == pytest.approx(2.0)
    assert np.allclose(link.setpoints[-1][1], spool_positions(arm, q1))


def test_streamer_pause_freezes(arm: Arm) -> None:
    link = FakeLink()
    st = MotionStreamer(arm, link, Waypoint(0.0, arm.zero_q(), np.zeros(24)))
    st.push(Waypoint(4.0, arm.zero_q(), np.zeros(24)))
    st.step(0.5)
    st.pause()
    f = [st.step(0.5)[1] for _ in range(4)]
    assert f == pytest.approx([1.0] * 4)
    st.resume()
    assert st.step(0.5)[1] == pytest.approx(2.0)


# --------------------------------------------------------------------- stepped motion (through tip_follow)
def test_pause_holds_and_resume_carries_on(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_10.yaml")
    t.setup(**kw)
    for _ in range(50):
        t.tick_once()
        link.advance(0.02)
        clock.t += 0.02
    t.on_pause()
    f_paused = link.feed_target
    clock.t += 30.0  # time passes while paused (no ticks)
    link.advance(1.0)
    assert link.feed_target == f_paused
    t.on_resume()
    t.tick_once()
    assert link.setpoints[-1][2] == pytest.approx(f_paused, abs=1e-9)  # no jump after the pause
    clock.t += 0.02
    t.tick_once()
    assert link.setpoints[-1][2] == pytest.approx(f_paused + 0.04, abs=1e-9)
    assert tick_tree(t, link, clock) == S.SUCCESS


def test_link_error_becomes_a_failure(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_10.yaml")
    t.setup(**kw)
    t.tick_once()
    link.is_alive = False
    t.tick_once()
    assert t.status == S.FAILURE
    assert "pack link: no pack answers" in t.failure_reason


class _StuckFollower(FakeFollower):
    """Computes ``good`` steps, then blocks in ``next`` until ``release`` is set (a hung solver)."""

    good = 3
    release = threading.Event()
    delay_s = 0.0

    def next(self) -> FakeStep | None:
        if self.calls >= self.good:
            self.release.wait(30.0)
        time.sleep(self.delay_s)
        return super().next()


def test_a_step_that_never_comes_fails_after_the_bound(
    arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys.modules["skills.solvers.tip_follower"], "TipFollower", _StuckFollower)
    _StuckFollower.release = threading.Event()
    pool = ThreadPoolExecutor(max_workers=1)
    try:
        link, clock, _ev, kw = _env(arm, executor=pool)
        t = TipFollow("nav", path_file="p_40.yaml")
        t.step_timeout_s = 0.3
        t.setup(**kw)
        t0 = time.monotonic()
        status = tick_tree(t, link, clock, max_ticks=10_000_000)
        wall = time.monotonic() - t0
    finally:
        _StuckFollower.release.set()
        pool.shutdown(wait=True)
    assert status == S.FAILURE
    assert "step 4 was not computed within 0.3 s (the solver is stuck); the arm holds at 6.0 mm of feed" in t.failure_reason
    # a reaction time: the bound is 0.3 s of wall time (the behaviour), 5 s the margin for a loaded machine
    assert 0.3 <= wall < 5.0
    # the arm went through the 3 steps it was given and stopped there
    assert link.feed_target == pytest.approx(6.0)
    assert max(f for _t, _s, f in link.setpoints) == pytest.approx(6.0)


def test_lockstep_executor_lets_the_work_finish_before_the_pack_steps(
    arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a solver that takes 20 ms of wall per step, on a worker thread: the fake pack's advance
    # waits for it (as the real pack's round trip gives it the time), so the arm never waits
    # for a step and 40 mm take the 20 s the drum needs, exactly
    monkeypatch.setattr(sys.modules["skills.solvers.tip_follower"], "TipFollower", _StuckFollower)
    monkeypatch.setattr(_StuckFollower, "good", 10**9)
    monkeypatch.setattr(_StuckFollower, "delay_s", 0.02)
    pool = LockstepExecutor(max_workers=1)
    try:
        link, clock, _ev, kw = _env(arm, executor=pool)
        link.executor = pool
        t = TipFollow("nav", path_file="p_40.yaml")
        t.setup(**kw)
        pending: list[int] = []
        status = tick_tree(t, link, clock, on_tick=lambda i: pending.append(t.streamer.pending if t.streamer else 0))
    finally:
        pool.shutdown(wait=True)
    assert status == S.SUCCESS, t.failure_reason
    assert clock.t == pytest.approx(20.0, abs=0.5)
    assert min(pending[1:-60]) >= 1  # the FIFO never ran dry while moving
    assert pool.drains_timed_out == 0
