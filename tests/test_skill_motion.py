"""Motion skills against the in-process fake pack: streaming, guards, pause, record, retract.

The solvers are replaced by small fakes here (their own tests cover them), so these tests
check what the skills do with what the solvers give: interpolation at the feed speed, one
step computed at a time, guards failing before a bad step is sent, the insertion record,
retract along it, and never an exception out of ``update``.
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

from skills.behaviours.hold import Hold
from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY, MotionStreamer, Waypoint, spools_for
from skills.behaviours.retract import Retract
from skills.behaviours.spindle import SpindleSkill
from skills.behaviours.tip_follow import TipFollow
from skills.behaviours.uncoil import Uncoil
from skills.behaviours.wait import Wait
from skills.models.arm import Arm
from skills.models.cables import spool_positions
from tests.support.fakes import FakeLink, LockstepExecutor, setup_tree, tick_tree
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


# --------------------------------------------------------------------- simple skills
def test_hold_holds_for_its_duration(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=100.0)
    b = _bb()
    q = arm.zero_q()
    q[5, 1] = 0.2
    b.set(Q_KEY, q)
    b.set(FEED_KEY, 100.0)
    h = Hold("hold", duration_s=1.0)
    h.setup(**kw)
    assert tick_tree(h, link, clock) == S.SUCCESS
    assert clock.t == pytest.approx(1.0)
    assert all(f == pytest.approx(100.0) for _t, _s, f in link.setpoints)
    assert np.allclose(link.setpoints[-1][1], spools_for(arm, q, 100.0))


def test_wait_uses_the_mission_clock(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    w = Wait("wait", duration_s=3.0)
    w.setup(**kw)
    assert tick_tree(w, link, clock) == S.SUCCESS
    assert clock.t == pytest.approx(3.0)
    assert link.setpoints == []


def test_spindle_waits_for_speed_and_refuses_over_limit(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    sp = SpindleSkill("spin", on=True, rpm=8000.0)
    sp.setup(**kw)
    assert tick_tree(sp, link, clock) == S.SUCCESS
    assert link.spindle_rpm >= 0.95 * 8000 and clock.t > 0.3
    bad = SpindleSkill("spin2", on=True, rpm=20000.0)
    bad.setup(**kw)
    assert tick_tree(bad, link, clock) == S.FAILURE
    assert "above the spindle's limit" in bad.failure_reason


def test_spindle_times_out_when_it_does_not_spin(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    link.spinup_s = 1e9  # never gets there
    sp = SpindleSkill("spin", on=True, rpm=8000.0, timeout_s=1.0)
    sp.setup(**kw)
    assert tick_tree(sp, link, clock) == S.FAILURE
    assert "not 8000 rpm" in sp.failure_reason


def test_uncoil_feeds_out_and_records(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    u = Uncoil("uncoil", feed_mm=20.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock) == S.SUCCESS, u.failure_reason
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(20.0)
    assert [f for f, _q in b.get(RECORD_KEY)] == pytest.approx([0.0, 5.0, 10.0, 15.0, 20.0])
    assert fake_solvers.sbend_calls == pytest.approx([5.0, 10.0, 15.0, 20.0])
    # 20 mm at 2 mm/s = 10 s
    assert clock.t == pytest.approx(10.0, abs=0.5)
    assert link.feed == pytest.approx(20.0, abs=0.05 + 1e-9)


def test_uncoil_fails_on_exit_residual_and_stops_before(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=890.0)
    b = _bb()
    b.set(Q_KEY, arm.zero_q())
    b.set(FEED_KEY, 890.0)
    u = Uncoil("uncoil", feed_mm=920.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock) == S.FAILURE
    assert "exit residual exit_angle_rad" in u.failure_reason and "900.0 mm" in u.failure_reason
    assert max(f for _t, _s, f in link.setpoints) <= 895.0 + 1e-9


def test_tip_follow_streams_one_step_at_a_time(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_40.yaml")
    t.setup(**kw)
    pending: list[int] = []
    status = tick_tree(t, link, clock, on_tick=lambda i: pending.append(t.streamer.pending if t.streamer else 0))
    assert status == S.SUCCESS, t.failure_reason
    assert max(pending) <= TipFollow.lookahead  # one step computed at a time, a few ahead at most
    f = FakeFollower.instances[-1]
    assert f.calls == 20
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(40.0)
    assert len(b.get(RECORD_KEY)) == 21
    assert ev.scalars["drift_mm"][0] == pytest.approx(0.5)
    assert clock.t == pytest.approx(20.0, abs=0.5)


def test_tip_follow_drift_guard_fails_before_the_step(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    FakeFollower.drift_at = 10.0
    t = TipFollow("nav", path_file="p_40.yaml", drift_limit_mm=10.0)
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "drift 20.0 mm at 10.0 mm of insertion exceeds the 10 mm bound" in t.failure_reason
    assert max(f for _t, _s, f in link.setpoints) <= 8.0 + 1e-9


def test_tip_follow_tension_guard(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_40.yaml")
    t.setup(**kw)

    def over(i: int) -> None:
        if i == 100:
            link.extra_tension_n[13] = 200.0

    assert tick_tree(t, link, clock, on_tick=over) == S.FAILURE
    assert "cable 13 (section 4) tension" in t.failure_reason


def test_tip_follow_needs_one_source(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav")
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "exactly one of" in t.failure_reason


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


def test_retract_retraces_the_record_with_spindle_off(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    root = py_trees.composites.Sequence(
        "m", memory=True, children=[Uncoil("u", feed_mm=10.0), TipFollow("t", path_file="p_16.yaml"), Retract("r")]
    )
    setup_tree(root, **kw)
    link.spindle(True, 5000.0)
    assert tick_tree(root, link, clock, max_ticks=20000) == S.SUCCESS, py_trees.display.unicode_tree(root, show_status=True)
    assert link.commands[-1] == "spindle False 0"
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(0.0)
    assert np.allclose(b.get(Q_KEY), 0.0)
    # on the way out the feeds visited are the recorded ones in reverse
    feeds = [f for _t, _s, f in link.setpoints]
    peak = int(np.argmax(feeds))
    out = feeds[peak:]
    assert all(a >= b_ - 1e-9 for a, b_ in zip(out, out[1:]))
    assert link.feed == pytest.approx(0.0, abs=0.05)
    assert len(b.get(RECORD_KEY)) == 1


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


def test_retract_refuses_without_record_when_bent(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=300.0)
    b = _bb()
    q = arm.zero_q()
    q[3, 0] = 0.3
    b.set(Q_KEY, q)
    b.set(FEED_KEY, 300.0)
    r = Retract("r")
    r.setup(**kw)
    assert tick_tree(r, link, clock) == S.FAILURE
    assert "no insertion record" in r.failure_reason


# --------------------------------------------------------------------- endoscope
def test_apply_nudge_turns_the_heading() -> None:
    from skills.behaviours.endoscope import apply_nudge

    h = apply_nudge(np.array([1.0, 0.0, 0.0]), np.radians(90.0), 0.0)
    assert h == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    h = apply_nudge(np.array([1.0, 0.0, 0.0]), 0.0, np.radians(30.0))
    assert h == pytest.approx([np.cos(np.radians(30)), 0.0, -0.5], abs=1e-12)


def test_endoscope_consumes_nudges_and_advances(arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    from skills.behaviours.endoscope import NUDGE_KEY, Endoscope

    headings: list[np.ndarray] = []
    orig = FakeFollower.extend_straight

    def spy(self: FakeFollower, heading: np.ndarray, length_mm: float) -> None:
        headings.append(np.asarray(heading).copy())
        orig(self, heading, length_mm)

    monkeypatch.setattr(FakeFollower, "extend_straight", spy)
    link, clock, _ev, kw = _env(arm)
    b = py_trees.blackboard.Client(name="remote")
    b.register_key(key=NUDGE_KEY, access=py_trees.common.Access.WRITE)
    b.register_key(key="endoscope_heading", access=py_trees.common.Access.WRITE)
    b.set(NUDGE_KEY, None)
    e = Endoscope("scope", length_mm=30.0, advance_mm=10.0)
    e.setup(**kw)

    def nudge(i: int) -> None:
        if i == 100:  # during the first advance
            b.set(NUDGE_KEY, {"yaw_rad": float(np.radians(10.0)), "pitch_rad": 0.0, "seq": 1})

    assert tick_tree(e, link, clock, on_tick=nudge) == S.SUCCESS, e.failure_reason
    assert e.n_nudges == 1 and b.get(NUDGE_KEY) is None
    assert len(headings) == 3
    assert headings[0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    yaw = np.degrees(np.arctan2(headings[-1][1], headings[-1][0]))
    assert yaw == pytest.approx(10.0, abs=1e-6)
    assert _bb().get(FEED_KEY) == pytest.approx(30.0)


def test_endoscope_rejects_a_malformed_nudge(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    from skills.behaviours.endoscope import NUDGE_KEY, Endoscope

    link, clock, _ev, kw = _env(arm)
    b = py_trees.blackboard.Client(name="remote")
    b.register_key(key=NUDGE_KEY, access=py_trees.common.Access.WRITE)
    b.set(NUDGE_KEY, {"yaw_rad": "left"})
    e = Endoscope("scope", length_mm=30.0)
    e.setup(**kw)
    assert tick_tree(e, link, clock) == S.FAILURE
    assert "yaw_rad and pitch_rad numbers" in e.failure_reason


def test_uncoil_with_the_real_sbend_solver(arm: Arm) -> None:
    """Straight until two sections are out of the guide, then the S-bend cancels the exit error."""
    from skills.models.drum import exit_error
    from skills.solvers.sbend import exit_residuals, sbend_sections

    link, clock, _ev, kw = _env(arm)
    u = Uncoil("uncoil", feed_mm=120.0, step_mm=10.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock, max_ticks=20000) == S.SUCCESS, u.failure_reason
    b = _bb()
    rec = b.get(RECORD_KEY)
    straight = [q for f, q in rec if f < 100.0 - 1e-9]
    assert all(np.allclose(q, 0.0) for q in straight)
    q_end = b.get(Q_KEY)
    assert np.abs(q_end).max() > 1e-4  # the S-bend is there
    res = exit_residuals(arm, 120.0, q_end, sbend_sections(arm, 120.0)[1])
    before = exit_error(arm, 120.0)
    assert max(res["dx_mm"], res["dz_mm"]) < 0.05 < max(abs(before.dy_mm), abs(before.dz_mm))
