"""Helpers of the reliability tests (faults, crash, recover; bench_soak too): one router and one pack for
several cases, ``onwing run`` as a subprocess, and checks of a stop (summary, journal, recording,
the pack's state).

Every subprocess is stopped whatever happens and every wait has a timeout.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from executive.journal import read_journal
from skills.pack import protocol as P
from tests.support.packproc import REPO, PackClient, PackProcess, ProcessError, start_pack, start_router, stop_process
from tests.support.ports import free_port

ROBOT = REPO / "missions" / "robots" / "slender_25dof.yaml"

#: a zenoh lease of 1 s (default 10 s), so a frozen pack is dropped by the router within the test
LEASE_CONFIG = "{ transport: { link: { tx: { lease: 1000, keep_alive: 4 } } } }\n"


def mission_file(tmp: Path, tree: str, name: str, robot_id: str) -> Path:
    """A mission file with ``tree`` (YAML, indented by the caller's lines) for the shipped robot."""
    p = tmp / f"{name}.yaml"
    body = "".join(f"  {ln}\n" for ln in tree.strip().splitlines())
    p.write_text(f"mission: {name}\nrobot: {ROBOT}\npack: {{robot_id: {robot_id}}}\ntree:\n{body}", encoding="utf-8")
    return p


def wait_until(fn: Callable[[], Any], timeout_s: float, every_s: float = 0.02) -> Any:
    """Poll ``fn`` until it returns something truthy (returned) or ``timeout_s`` passes (None)."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            v = fn()
        except ProcessError:
            v = None
        if v:
            return v
        if time.monotonic() > end:
            return None
        time.sleep(every_s)


@dataclass
class Run:
    """One ``onwing run`` subprocess and its output folder."""

    proc: subprocess.Popen[str]
    out: Path
    name: str
    code: int | None = None
    stdout: str = ""
    stderr: str = ""

    def finish(self, timeout_s: float = 60.0) -> Run:
        """Wait for the run to end (kill it past ``timeout_s`` and fail)."""
        try:
            self.stdout, self.stderr = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.stdout, self.stderr = self.proc.communicate(timeout=10)
            raise AssertionError(f"onwing run did not end within {timeout_s:g} s:\n{self.stderr[-3000:]}") from None
        self.code = self.proc.returncode
        return self

    def kill(self) -> None:
        """Make sure the process is gone (SIGKILL) and reaped."""
        if self.proc.poll() is None:
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.communicate(timeout=10)

    def journal_path(self) -> Path | None:
        """The run's journal (None before it exists)."""
        js = sorted(self.out.glob(f"{self.name}-*/journal.jsonl"))
        return js[-1] if js else None

    def journal(self) -> list[dict[str, Any]]:
        """The journal's records."""
        p = self.journal_path()
        assert p is not None, f"no journal in {self.out}"
        return read_journal(p)

    def rrd_path(self) -> Path:
        """The run's recording."""
        rr = sorted(self.out.glob(f"{self.name}-*/recording.rrd"))
        assert rr, f"no recording in {self.out}"
        return rr[-1]

    def summary_reason(self) -> str:
        """The reason on the summary's outcome line."""
        for ln in self.stdout.splitlines():
            if ln.startswith("outcome"):
                return ln.split(None, 1)[1] if " " in ln else ""
        raise AssertionError(f"no outcome line in the summary:\n{self.stdout}\n{self.stderr[-2000:]}")


def start_run(mission: Path, out: Path, port: int, robot_id: str, *, clock: str = "realtime", extra: Sequence[str] = ()) -> Run:
    """``onwing run MISSION --connect tcp/127.0.0.1:PORT`` as a subprocess (headless, recorded)."""
    cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--headless", "--out", str(out)]
    cmd += ["--connect", f"tcp/127.0.0.1:{port}", "--id", robot_id, "--clock", clock, *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, cwd=str(REPO))
    return Run(proc, out, mission.stem)


def _recording_texts(rrd: Path) -> list[str]:
    from executive.recording import read_recording

    c = read_recording(rrd)
    out: list[str] = []
    for ent in c.entities:
        out += [str(v) for v in c.column(ent, "TextLog:text") if v is not None]
    return out


def reason_everywhere(run: Run, expect: str) -> str:
    """Check the stop's reason (containing ``expect``) is in the summary, the journal and the recording; returns it."""
    summary = run.summary_reason()
    assert summary.startswith("HALTED: "), f"not halted: {summary}"
    reason = summary[len("HALTED: ") :]
    assert expect in reason, f"{expect!r} not in the reason {reason!r}"
    recs = run.journal()
    outcome = [r for r in recs if r["kind"] == "outcome"]
    assert outcome and outcome[-1]["outcome"] == "halted" and outcome[-1]["reason"] == reason, outcome
    assert any(r["kind"] == "safety" and r["reason"] == reason for r in recs), "no safety record with the reason in the journal"
    texts = _recording_texts(run.rrd_path())
    assert any(reason[:60] in t for t in texts), f"the reason is not in the recording's log: {texts[-5:]}"
    return reason


def safety_record(run: Run) -> dict[str, Any]:
    """The journal's safety record (the moment the executive decided to stop)."""
    recs = [r for r in run.journal() if r["kind"] == "safety"]
    assert recs, "no safety record"
    return recs[0]


def no_motion_after_stop(run: Run) -> None:
    """No setpoint and no spindle-on was accepted after the safety layer decided to stop."""
    recs = run.journal()
    i = next(k for k, r in enumerate(recs) if r["kind"] == "safety")
    for r in recs[i + 1 :]:
        if r["kind"] == "cmd" and r.get("ok"):
            assert r["command"] != "setpoint", f"setpoint sent after the stop: {r}"
            assert not (r["command"] == "spindle" and r.get("on")), f"spindle switched on after the stop: {r}"


def holds(
    c: PackClient, states: Sequence[str], timeout_s: float = 10.0, ref: P.Telemetry | None = None, tol_mm: float = 0.5
) -> P.Telemetry:
    """Wait until the pack is in one of ``states`` with the spindle commanded off, then check the
    arm holds its shape: two snapshots 0.3 s apart agree within 0.05 mm on every spool and the
    drum, and (with ``ref``) the shape is ``ref``'s within ``tol_mm``. Returns the later snapshot."""
    t1 = wait_until(lambda: (t := c.state()).state in states and not t.spindle_on and t, timeout_s)
    assert t1, f"the pack did not reach {states} with the spindle off within {timeout_s:g} s: {c.state().state}"
    time.sleep(0.3)
    t2 = c.state()
    assert t2.state in states and not t2.spindle_on, (t2.state, t2.spindle_on)
    assert t2.spindle_rpm <= max(t1.spindle_rpm, 1.0), "the spindle is not slowing down"
    moved = max(abs(a - b) for a, b in zip(t1.spool_pos_mm, t2.spool_pos_mm))
    assert moved < 0.05 and abs(t1.drum_feed_mm - t2.drum_feed_mm) < 0.05, f"the arm moves while held ({moved:.3f} mm)"
    if ref is not None:
        d = max(abs(a - b) for a, b in zip(ref.spool_pos_mm, t2.spool_pos_mm))
        assert d < tol_mm and abs(ref.drum_feed_mm - t2.drum_feed_mm) < tol_mm, f"the shape changed by {d:.2f} mm of spool"
    return t2


def settle_pack(c: PackClient) -> None:
    """Clear injected faults and latches and leave the pack holding (between cases)."""
    with contextlib.suppress(ProcessError):
        c.send("fault", kind="clear")
    ack = wait_until(lambda: (a := c.send("reset")).ok or a.state == "hold" and a, 5.0, 0.05)
    assert ack, f"the pack would not reset: {c.send('reset').error}"
    c.send("hold")


@dataclass
class PackEnv:
    """A router and a realtime pack with fault injection (1 s zenoh lease), shared by several cases.

    :meth:`ensure` restarts the pack if a case killed it.
    """

    tmp: Path
    robot_id: str = "flt"
    clock: str = "realtime"
    extra: tuple[str, ...] = ()
    port: int = field(default_factory=free_port)
    stack: contextlib.ExitStack = field(default_factory=contextlib.ExitStack)
    router: Any = None
    pack: PackProcess | None = None
    extra_procs: list[subprocess.Popen[Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.lease_file = self.tmp / "lease.json5"
        self.lease_file.write_text(LEASE_CONFIG, encoding="utf-8")

    def start(self) -> PackEnv:
        self.router = self.stack.enter_context(start_router(self.port))
        self.ensure()
        return self

    def ensure(self) -> PackProcess:
        """The pack, started again if it is not running."""
        if self.pack is None or self.pack.proc.poll() is not None:
            self.pack = self.stack.enter_context(
                start_pack(
                    self.port,
                    self.robot_id,
                    clock=self.clock,
                    fault_injection=True,
                    extra_args=["--zenoh-config", str(self.lease_file), *self.extra],
                )
            )
        return self.pack

    def restart_router(self, down_s: float = 0.5) -> None:
        """SIGKILL the router, wait ``down_s``, start a new one on the same port."""
        self.router.kill()
        self.router.wait(10)
        time.sleep(down_s)
        cmd = [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/127.0.0.1:{self.port}", "--quiet"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(REPO))
        self.extra_procs.append(proc)
        self.router = proc

    def client(self) -> PackClient:
        return PackClient(self.port, self.robot_id)

    def close(self) -> None:
        for p in self.extra_procs:
            stop_process(p)
        self.stack.close()


@contextlib.contextmanager
def pack_env(tmp: Path, **kwargs: Any) -> Iterator[PackEnv]:
    """A started :class:`PackEnv`, closed whatever happens."""
    env = PackEnv(tmp, **kwargs)
    try:
        yield env.start()
    finally:
        env.close()
