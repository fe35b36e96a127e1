"""Faults done for real: router, pack and ``onwing run`` as subprocesses on loopback.

Each case runs a short mission (uncoil a little, spindle on, wait or keep feeding) on one
realtime pack with fault injection (its zenoh lease cut to 1 s), does the fault and checks
that the run ends halted with the reason in its summary, its journal and its recording, that
the spindle is off and that the arm holds its shape (the pack's telemetry; where the pack
itself is dead, that no motion was commanded after the stop). The pack is restarted when a case
killed it. Reaction times are printed (``pytest -s``); they are not asserted beyond hang guards.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from skills.pack.protocol import Telemetry
from tests.support.faults import (
    PackEnv,
    holds,
    mission_file,
    no_motion_after_stop,
    pack_env,
    reason_everywhere,
    safety_record,
    settle_pack,
    start_run,
    wait_until,
)
from tests.support.packproc import decode_msgpack

pytestmark = pytest.mark.timeout(240)

TICK_S = 0.02  # the missions' tick period (50 Hz)
REACTIONS: list[tuple[str, float | None, float]] = []  # (case, sim ms, wall ms)


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[PackEnv]:
    with pack_env(tmp_path_factory.mktemp("faults")) as e:
        yield e
    if REACTIONS:
        print(
            "\nreaction (fault -> the executive decides to stop; executive SIGKILL: its last command or the kill -> the pack holds; wall ms from the kill): case, sim ms, wall ms"
        )
        for case, sim_ms, wall_ms in REACTIONS:
            print(f"  {case:<22} {'-' if sim_ms is None else f'{sim_ms:6.1f}'} {wall_ms:7.1f}")


def _wait_tree(feed_mm: float, spindle: bool = True) -> str:
    sp = '\n    - spindle: {"on": true, rpm: 5000}' if spindle else ""
    return f"""sequence:
  children:
    - uncoil: {{feed_mm: {feed_mm:.1f}}}{sp}
    - wait: {{duration_s: 600}}"""


def _moving_tree(feed_mm: float, spindle: bool) -> str:
    sp = f'\n    - uncoil: {{feed_mm: {feed_mm - 19.0:.1f}}}\n    - spindle: {{"on": true, rpm: 5000}}' if spindle else ""
    return f"""sequence:
  children:{sp}
    - uncoil: {{feed_mm: {feed_mm:.1f}}}
    - wait: {{duration_s: 600}}"""


def _begin(env: PackEnv, tmp: Path, name: str, tree_fn: Any, *args: Any) -> tuple[Any, Any, float]:
    """Ensure the pack, settle it, write the mission and start ``onwing run``; returns (client, run, start feed)."""
    env.ensure()
    c = env.client()
    settle_pack(c)
    feed0 = c.state().drum_feed_mm
    m = mission_file(tmp, tree_fn(feed0 + args[0], *args[1:]), name, env.robot_id)
    return c, start_run(m, tmp / "runs", env.port, env.robot_id), feed0


def _spinning(c: Any, run: Any) -> Any:
    t = wait_until(lambda: (s := c.state()).spindle_rpm > 4000 and s.state == "ok" and s, 90, 0.05)
    assert t, f"the mission did not spin up:\n{run.proc.poll()} {run.proc.stdout.read() if run.proc.poll() is not None else ''}"
    return t


def _reaction(case: str, run: Any, t_wall: float, t_sim: float | None) -> None:
    rec = safety_record(run)
    # the journal's time is that of the tick being checked: the decision is made by the end of that tick
    sim_ms = (rec["sim_time_s"] + TICK_S - t_sim) * 1000 if t_sim is not None else None
    wall_ms = (rec["wall_time"] - t_wall) * 1000
    REACTIONS.append((case, sim_ms, wall_ms))
    assert wall_ms < 5000, (
        f"{case}: the executive took {wall_ms:.0f} ms (wall) to stop: the bound is 5 s, a hang guard (reactions are tens to hundreds of ms; the sim-time bounds are per case)"
    )


# ---------------------------------------------------------------------------------------------- injected faults
FAULTS = [
    # kind, index, value, expected in the reason, pack state after, shape kept (vs before)
    ("encoder_jump", 5, 5.0, "pack fault", "fault", False),
    ("snap_cable", 9, 0.0, "cable 9", "fault", True),
    ("over_tension", 7, 500.0, "cable 7", "fault", True),
    ("freeze_telemetry", 0, 0.0, "telemetry stale", "hold", True),
    ("drop_telemetry", 0, 0.0, "telemetry stale", "hold", True),
]


@pytest.mark.parametrize(("kind", "index", "value", "expect", "state", "same_shape"), FAULTS, ids=[f[0] for f in FAULTS])
def test_injected_fault_halts_the_run_spindle_off_arm_held(
    env: PackEnv, tmp_path: Path, kind: str, index: int, value: float, expect: str, state: str, same_shape: bool
) -> None:
    c, run, _f0 = _begin(env, tmp_path, f"f_{kind}", _wait_tree, 1.0)
    try:
        before = _spinning(c, run)
        t_wall = time.time()
        ack = c.send("fault", kind=kind, index=index, value=value)
        assert ack.ok, ack.error
        run.finish(60)
        assert run.code == 1, run.stderr[-2000:]
        reason = reason_everywhere(run, expect)
        assert "Traceback" not in run.stderr
        _reaction(kind, run, t_wall, ack.sim_time_s)
        no_motion_after_stop(run)
        if state == "hold":  # telemetry faults: let the frames through again to read the pack's state
            c.send("fault", kind="clear")
        holds(c, [state], ref=before if same_shape else None)
        if state == "fault":
            assert reason.startswith(("pack fault", "tension over limit")), reason
    finally:
        run.kill()
        c.close()


def test_motor_stall_mid_navigation(env: PackEnv, tmp_path: Path) -> None:
    c, run, f0 = _begin(env, tmp_path, "f_stall", _moving_tree, 20.0, False)
    try:
        assert wait_until(lambda: c.state().drum_feed_mm > f0 + 1.0, 90, 0.02), run.stderr
        t_wall = time.time()
        ack = c.send("fault", kind="stall", index=24)
        assert ack.ok, ack.error
        run.finish(60)
        assert run.code == 1, run.stderr[-2000:]
        reason = reason_everywhere(run, "pack fault")
        assert "24" in reason or "drum" in reason, reason
        _reaction("stall (drum, moving)", run, t_wall, ack.sim_time_s)
        no_motion_after_stop(run)
        holds(c, ["fault"])
    finally:
        run.kill()
        c.close()


def test_estop_from_a_remote_client_latches_until_reset(env: PackEnv, tmp_path: Path) -> None:
    c, run, _f0 = _begin(env, tmp_path, "f_estop", _wait_tree, 1.0)
    try:
        before = _spinning(c, run)
        remote = env.client()  # the operator's e-stop button: its own session
        try:
            t_wall = time.time()
            ack = remote.send("estop", reason="e-stop pressed on the operator console")
        finally:
            remote.close()
        assert ack.ok and ack.state == "estop", ack
        run.finish(60)
        assert run.code == 1
        reason_everywhere(run, "e-stop")
        _reaction("e-stop (remote)", run, t_wall, ack.sim_time_s)
        no_motion_after_stop(run)
        t = holds(c, ["estop"], ref=before)
        # latched: motion and the spindle are refused, a heartbeat does not clear it
        assert not c.setpoint(t.spool_pos_mm, t.drum_feed_mm).ok
        assert not c.send("spindle", on=True, rpm=1000.0).ok
        c.send("heartbeat")
        assert c.state().state == "estop"
        r = c.send("reset")
        assert r.ok and r.state == "hold", r
    finally:
        run.kill()
        c.close()


# ---------------------------------------------------------------------------------------------- process faults
def test_executive_sigkill_the_pack_watchdog_holds_and_stops_the_spindle(env: PackEnv, tmp_path: Path) -> None:
    c, run, _f0 = _begin(env, tmp_path, "f_execkill", _wait_tree, 1.0)
    sub = c.subscribe("telemetry")
    try:
        before = _spinning(c, run)
        t_kill_sim = c.state().sim_time_s  # the pack's time just before the kill
        t_kill = time.monotonic()
        run.proc.send_signal(signal.SIGKILL)
        t = wait_until(lambda: (s := c.state()).state == "hold" and not s.spindle_on and s, 10, 0.005)
        wall_ms = (time.monotonic() - t_kill) * 1000
        assert t, "the pack's watchdog did not hold the arm"
        assert not t.watchdog_ok
        run.kill()
        frames = []
        while (smp := sub.try_recv()) is not None:
            frames.append(decode_msgpack(smp.payload.to_bytes(), Telemetry))
        trip = next(f for f in frames if f.sim_time_s >= t_kill_sim and f.state == "hold" and not f.spindle_on)
        # The executive may still have sent a command between the state read and the kill: time
        # the watchdog from the last command the pack took (the seq it acknowledged last), first
        # seen in the frame at the end of the period it arrived in. The test's own state queries
        # do not feed the watchdog.
        i_fed = next(i for i, f in enumerate(frames) if f.last_cmd_seq == trip.last_cmd_seq)
        fed = frames[i_fed]
        period_ms = 1000.0 / 500.0  # the pack's telemetry period (500 Hz): the watchdog is checked at least this often
        sim_ms = (trip.sim_time_s - fed.sim_time_s) * 1000
        REACTIONS.append(("executive SIGKILL (from its last command)", sim_ms, wall_ms))
        REACTIONS.append(("executive SIGKILL (from the kill)", (trip.sim_time_s - t_kill_sim) * 1000, wall_ms))
        # no command or heartbeat for 200 ms of pack time: hold, within one period (1e-6 ms: float time)
        assert sim_ms <= 200.0 + period_ms + 1e-6, (
            f"the watchdog held {sim_ms:.1f} ms of pack time after the last command (seq {trip.last_cmd_seq}); expected 200"
        )
        if i_fed > 0 and frames[i_fed - 1].seq == fed.seq - 1:  # the frame before is there: the command came after it
            assert sim_ms >= 200.0 - period_ms - 1e-6, f"the watchdog tripped {sim_ms:.1f} ms after the last command, before 200"
        holds(c, ["hold"], ref=before)
    finally:
        sub.undeclare()
        run.kill()
        c.close()


def test_pack_frozen_longer_than_its_lease(env: PackEnv, tmp_path: Path) -> None:
    c, run, _f0 = _begin(env, tmp_path, "f_sigstop", _wait_tree, 1.0)
    pid = env.ensure().proc.pid
    try:
        before = _spinning(c, run)
        t_wall = time.time()
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(1.5)  # the lease is 1 s: the router drops the pack's session
        finally:
            os.kill(pid, signal.SIGCONT)
        run.finish(60)
        assert run.code == 1, run.stderr[-2000:]
        reason = reason_everywhere(run, "")
        assert reason.startswith(("telemetry stale", "pack gone")), reason
        _reaction("pack SIGSTOP", run, t_wall, None)
        no_motion_after_stop(run)
        assert wait_until(lambda: c.state(), 15, 0.1), "the pack did not come back after SIGCONT"
        holds(c, ["hold"], ref=before)
    finally:
        run.kill()
        c.close()


def test_router_killed_and_restarted(env: PackEnv, tmp_path: Path) -> None:
    c, run, _f0 = _begin(env, tmp_path, "f_router", _wait_tree, 1.0)
    try:
        before = _spinning(c, run)
        t_wall = time.time()
        env.restart_router(down_s=0.5)
        run.finish(60)
        assert run.code == 1, run.stderr[-2000:]
        reason = reason_everywhere(run, "pack gone")
        _reaction("router SIGKILL", run, t_wall, None)
        no_motion_after_stop(run)
        assert wait_until(lambda: c.state(), 20, 0.1), "the pack is not reachable after the router restarted"
        t = holds(c, ["hold"], ref=before)
        assert not t.watchdog_ok, "the pack's watchdog should have held the arm while the router was down"
        assert reason
    finally:
        run.kill()
        c.close()


@pytest.mark.parametrize("phase", ["navigation", "blend"])
def test_pack_sigkill_mid_motion(env: PackEnv, tmp_path: Path, phase: str) -> None:
    c, run, f0 = _begin(env, tmp_path, f"f_packkill_{phase}", _moving_tree, 20.0, phase == "blend")
    try:
        moving = wait_until(lambda: (s := c.state()).drum_feed_mm > f0 + 1.0 and (phase != "blend" or s.spindle_rpm > 4000), 90, 0.02)
        assert moving, f"not moving: {c.state()}\n{run.proc.poll()} {run.proc.stdout.read() if run.proc.poll() is not None else ''}"
        t_wall = time.time()
        env.ensure().proc.kill()
        run.finish(60)
        assert run.code == 1, run.stderr[-2000:]
        reason_everywhere(run, "pack gone")
        _reaction(f"pack SIGKILL ({phase})", run, t_wall, None)
        no_motion_after_stop(run)
    finally:
        run.kill()
        c.close()
