"""The executive killed mid-insertion: nothing recorded is lost, and ``onwing recover`` brings the arm out.

One scenario, shared by the tests below: a router and a lockstep pack are started on their own;
``onwing run --connect`` runs a mission that uncoils and then tip-follows the IPC path; the
executive is SIGKILLed while tip-following. The journal and the Rerun recording must both open
and hold every tick up to the crash; then ``onwing recover --journal ... --yes`` must take the
arm back to feed 0 through the setpoints the journal recorded, in reverse.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from executive.recording import read_recording
from executive.remote import send_command
from skills.pack.protocol import Telemetry
from tests.support.faults import mission_file, start_run, wait_until
from tests.support.packproc import REPO, PackClient, decode_msgpack, start_pack, start_router
from tests.support.ports import free_port

pytestmark = pytest.mark.timeout(1200)

RID = "crash"
PATH = REPO / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"
TREE = f"""sequence:
  children:
    - uncoil: {{feed_mm: 10.0}}
    - tip_follow: {{path_file: {PATH}, drift_limit_mm: 10.0}}
    - wait: {{duration_s: 600}}"""
KILL_AT_FEED_MM = 24.0


@pytest.fixture(scope="module")
def crashed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("crash")
    port = free_port()
    with start_router(port), start_pack(port, RID, clock="lockstep"), PackClient(port, RID) as c:
        run = start_run(mission_file(tmp, TREE, "crashrun", RID), tmp / "runs", port, RID, clock="lockstep")
        try:
            # set-up compiles the solvers' C code on a fresh cache (minutes on a loaded machine): wait for it first
            started = wait_until(lambda: (j := run.journal_path()) is not None and '"kind":"start"' in j.read_text(), 900, 0.2)
            assert started, f"the run did not start:\n{run.proc.poll()} {run.stderr[-3000:]}"
            t = wait_until(lambda: (s := c.state()).drum_feed_mm > KILL_AT_FEED_MM and s, 180, 0.02)
            assert t, f"the run did not reach {KILL_AT_FEED_MM} mm:\n{run.proc.poll()} {run.stderr[-3000:]}"
            st1 = send_command(c.session, RID, "status", timeout_s=5)
            t1 = time.monotonic()
            time.sleep(0.3)
            st2 = send_command(c.session, RID, "status", timeout_s=5)
            t2 = time.monotonic()
            run.proc.send_signal(signal.SIGKILL)
            run.proc.wait(10)
            assert st1 is not None and st2 is not None and st2.status is not None and st1.status is not None
            assert st2.status.active_path and "tip_follow" in st2.status.active_path[-1], st2.status.active_path
            rate = (st2.status.tick - st1.status.tick) / (t2 - t1)
            yield {"port": port, "run": run, "client": c, "status_tick": st2.status.tick, "ticks_per_s": rate, "tmp": tmp}
        finally:
            run.kill()


def test_journal_and_recording_hold_every_tick_up_to_the_crash(crashed: dict[str, Any]) -> None:
    run = crashed["run"]
    assert run.proc.returncode == -signal.SIGKILL
    k = crashed["status_tick"]  # a tick the executive had finished before it was killed
    recs = run.journal()
    assert not any(r["kind"] == "outcome" for r in recs), "a killed run has no outcome record"
    sp_ticks = sorted({r["tick"] for r in recs if r["kind"] == "cmd" and r["command"] == "setpoint"})
    # a motion skill sends one setpoint per tick: the journal has every tick from the first move to the crash
    assert sp_ticks == list(range(sp_ticks[0], sp_ticks[-1] + 1)), "ticks missing from the journal"
    assert sp_ticks[-1] >= k, f"the journal ends at tick {sp_ticks[-1]}, the executive had done {k}"
    c = read_recording(run.rrd_path())
    assert not c.has_footer  # the writer was killed
    ticks = c.ticks()
    assert ticks == list(range(1, ticks[-1] + 1)), "ticks missing from the recording"
    # the recording flushes every 100 ms of wall time: at most that much (and the tick in flight) is lost
    allowed = int(np.ceil(crashed["ticks_per_s"] * 0.1)) + 2
    assert ticks[-1] >= k - allowed, f"the recording ends at tick {ticks[-1]}, {k - ticks[-1]} before the last status (allowed {allowed})"
    assert ticks[-1] <= sp_ticks[-1] + 1
    feed = [v for _t, v in c.rows("metrics/insertion_mm", "Scalars:scalars")]
    assert feed and max(np.ravel(feed)) > KILL_AT_FEED_MM - 5


def _recover(port: int, journal: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", "recover", "--journal", str(journal), "--connect", f"tcp/127.0.0.1:{port}", *extra],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=180,
        stdin=subprocess.DEVNULL,
    )


def test_recover_retracts_along_the_recorded_path(crashed: dict[str, Any]) -> None:
    c: PackClient = crashed["client"]
    port, run = crashed["port"], crashed["run"]
    journal = run.journal_path()
    before = c.state()
    assert before.drum_feed_mm > KILL_AT_FEED_MM
    p = _recover(port, journal)  # no --yes and no terminal: refused, nothing moves
    assert p.returncode == 1 and "confirm with --yes" in p.stderr, p.stderr
    assert "insertion" in p.stdout and "shape" in p.stdout and "last steps" in p.stdout and "tip_follow" in p.stdout, p.stdout
    assert abs(c.state().drum_feed_mm - before.drum_feed_mm) < 0.01
    p = _recover(port, journal, "--yes", "--drift-limit-mm", "0.01")  # the drift bound: the body is ~1 mm off the way-in path
    assert p.returncode == 1 and "off the way-in path" in p.stderr, p.stderr
    assert abs(c.state().drum_feed_mm - before.drum_feed_mm) < 0.01
    sub = c.subscribe("telemetry")
    try:
        p = _recover(port, journal, "--yes")
        assert p.returncode == 0, p.stdout + p.stderr
        assert "done" in p.stdout and "the arm holds" in p.stdout
        frames = []
        while (s := sub.try_recv()) is not None:
            frames.append(decode_msgpack(s.payload.to_bytes(), Telemetry))
    finally:
        with contextlib.suppress(Exception):
            sub.undeclare()
    after = c.state()
    assert after.drum_feed_mm < 0.5 and after.state == "hold", (after.drum_feed_mm, after.state)
    # along the recorded path: every frame's spools match a recorded setpoint at (nearly) the same feed
    sps = [
        (r["drum_feed_mm"], np.asarray(r["spools_mm"]))
        for r in run.journal()
        if r["kind"] == "cmd" and r["command"] == "setpoint" and r["ok"]
    ]
    sp_feed = np.array([f for f, _s in sps])
    sp_spools = np.array([s for _f, s in sps])
    frames = [f for f in frames if f.sim_time_s > before.sim_time_s]
    assert len(frames) > 50, "no telemetry seen during the retraction"
    worst = 0.0
    for f in frames:
        near = np.abs(sp_feed - f.drum_feed_mm) < 1.0
        assert near.any(), f"feed {f.drum_feed_mm:.1f} mm is not on the recorded way in"
        worst = max(worst, float(np.min(np.max(np.abs(sp_spools[near] - np.asarray(f.spool_pos_mm)), axis=1))))
    assert worst < 1.0, f"a spool was {worst:.2f} mm off every recorded setpoint near its feed"
    feeds = np.array([f.drum_feed_mm for f in frames])
    assert np.all(np.diff(feeds) < 0.05), "the drum went back in during the retraction"
