"""The executive's link to one actuation pack: the one object that owns the Zenoh session.

:class:`PackLink` (implements :class:`skills.pack.link.PipelinedLinkLike`: the skills'
:class:`~skills.pack.link.PackLinkLike` plus what the tick loop needs) opens a client session
to explicit endpoints (multicast scouting off, see :mod:`skills.pack.netconfig`), and:

- sends commands as queries (JSON, :mod:`skills.pack.protocol`) with a timeout, and refuses to
  send when the pack's liveliness token (``onwing/@v1/<id>/alive/pack``) is absent: a
  :class:`~skills.pack.link.LinkError` says why;
- receives telemetry (msgpack), keeps the newest frame and checks it: sequence gaps,
  time going backwards, and frames that stop coming while the link is up (``stale``);
- follows the liveliness token (gone in ~2 ms when the pack process dies);
- asks the pack what arm it drives (:meth:`PackLink.describe`; its describe token says the
  counts at once) and checks every frame against the pack's own counts of spools and cables;
- sends heartbeats so the pack's watchdog stays quiet: in lockstep they ride on the tick's
  ``advance``; otherwise :meth:`PackLink.maybe_heartbeat` starts a process of their own
  (:mod:`executive.heartbeat`: no interpreter lock, collector, tree, journal or recorder to
  wait for) that sends one every :data:`HEARTBEAT_PERIOD_S` for as long as the tick loop
  keeps calling it (:data:`LOOP_LEASE_S`): a tick loop that hangs stops them, and the pack
  holds. Until that process has its first ack (or where it cannot run: a borrowed session),
  the heartbeats come from this process (the tick thread, then a thread of their own);
- latches a watchdog trip it sees in the pack's telemetry (:attr:`PackLink.watchdog_trip`):
  the arm was held because no command reached the pack in time (a cut link, a late
  executive), and the safety layer stops the run rather than resume the motion;
- ends every wait for a reply at once when the pack's token disappears (a ``LinkError``
  "pack lost: ..."), instead of waiting out the query's timeout;
- in lockstep, with :attr:`PackLink.batch_setpoints` on (the executive's tick loop turns it on),
  carries the tick's setpoint and a heartbeat on the tick's ``advance`` (one round trip per
  tick, protocol §3), and can send the advance before the tick's recording is done and collect
  the reply afterwards (:meth:`PackLink.advance_begin` / :meth:`PackLink.advance_end`).

It declares nothing the executive serves (the remote-control queryables live in
:mod:`executive.remote` and borrow :attr:`PackLink.session`).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from skills.models.arm import Arm
from skills.pack import netconfig
from skills.pack import protocol as P
from skills.pack.link import CommandHook, LinkError, SetpointRefused

__all__ = [
    "PackLink",
    "TelemetryHealth",
    "open_session",
    "run_problems",
    "robot_design_sha256",
    "LinkError",
    "SetpointRefused",
    "PACK_LOST",
]


def open_session(config: dict[str, Any], config_file: str | None = None) -> zenoh.Session:
    """Open a Zenoh session from a :mod:`skills.pack.netconfig` dict, optionally over a JSON5 file.

    ``config_file`` (zenoh's format, e.g. ``deploy/secure/clients/executive.json5``) carries the
    credentials, TLS and the like; the dict's endpoints are set over it.

    Raises:
        LinkError: the file is invalid, or the session cannot be opened (nothing listens at
            the endpoint, credentials refused).
    """
    try:
        conf = netconfig.zenoh_config(config, base_file=config_file) if config_file else zenoh.Config.from_json5(json.dumps(config))
    except ValueError as exc:
        raise LinkError(str(exc)) from None
    try:
        return zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh raises a plain ZError
        eps = config.get("connect", {}).get("endpoints") or config.get("listen", {}).get("endpoints")
        raise LinkError(f"cannot open a Zenoh session ({config.get('mode')} {eps}): {netconfig.zenoh_error_text(exc)}") from None


def robot_design_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a robot file's arm as designed, as a pack's description gives it
    (:meth:`skills.models.arm.Arm.design_sha256`: a calibrated file names its design's arm)."""
    return Arm.load(path).design_sha256()


def run_problems(link: PackLink, robot_name: str, sections: int, robot_file: str | Path) -> list[str]:
    """Why a mission for this robot must not run on the pack ``link`` reached (empty: it may).

    Another executive already serving the robot id is one reason; the others are what differs
    between the pack and the mission's robot: the pack describes itself (:meth:`PackLink.describe`);
    a pack that does not (an older one) is taken as the shipped 24-spool arm and matches a
    12-section robot only.

    Raises:
        LinkError: the pack's description is an error or does not decode.
    """
    out = []
    if list(link.session.liveliness().get(link.keys.alive_exec, timeout=1.0)):
        out.append(f"robot {link.robot_id!r} already has an executive (its token {link.keys.alive_exec} is up): one executive per robot")
    desc = link.describe()
    if desc is None:
        if sections != P.DEFAULT_COUNTS.sections:
            out.append(
                f"the pack does not describe itself (an older pack, taken as the shipped arm of {P.DEFAULT_COUNTS.spools} spools); "
                f"the mission's robot has {2 * sections} spools ({sections} sections)"
            )
        return out
    return out + P.description_mismatch(desc, robot_name, sections, robot_design_sha256(robot_file))


@dataclass
class TelemetryHealth:
    """What the link has seen of the telemetry stream."""

    frames: int = 0
    bad_frames: int = 0
    seq_gaps: int = 0
    seq_backwards: int = 0
    time_backwards: int = 0
    last_error: str = ""
    #: times the pack's watchdog held the arm (a frame with ``watchdog_ok`` false after one with it true)
    watchdog_holds: int = 0


_truth_decoder = msgspec.msgpack.Decoder(P.Truth)
#: how long a heartbeat waits for its reply, s (the watchdog's period is 0.2 s)
HEARTBEAT_TIMEOUT_S = 0.25
#: clock plumbing, journaled only when it fails
_QUIET_COMMANDS = frozenset({"advance", "heartbeat", "state"})
_frame_decoder = msgspec.msgpack.Decoder(P.CameraFrame)
#: how every "the pack went away while we waited" error begins
PACK_LOST = "pack lost"
#: a query that ended without a reply waits this long for the pack's token to say it is gone, s
LOSS_SETTLE_S = 0.1
#: off lockstep, how long a setpoint waits for its reply, s: the pack answers within ms; longer
#: means the link or the pack has stopped (its watchdog holds the arm after 200 ms anyway)
REALTIME_SETPOINT_TIMEOUT_S = 0.5
#: the heartbeat thread stops when the tick loop has not called maybe_heartbeat for this long, s
LOOP_LEASE_S = 1.0
#: the heartbeat thread's period at most, s: a quarter of the pack's 200 ms watchdog, so that a
#: stall of the process of up to ~150 ms does not let the watchdog hold the arm
HEARTBEAT_PERIOD_S = 0.05
#: the heartbeat thread's nice value where the process may raise a thread's priority (root,
#: CAP_SYS_NICE); elsewhere it keeps the process's own
HEARTBEAT_NICE = -10
#: a reply slower than this is reported (on_link_event), s of wall time
SLOW_REPLY_S = 0.5
#: how long describe() waits for the pack's description, s
DESCRIBE_TIMEOUT_S = 2.0
#: how long wait_alive() waits for the describe token once the pack's token is there, s
DESCRIBE_TOKEN_WAIT_S = 0.5


class PackLink:
    """Client link to the pack ``robot_id`` through a Zenoh router.

    Args:
        connect: router endpoint(s), e.g. ``tcp/127.0.0.1:7447``.
        robot_id: the pack's id.
        command_timeout_s: how long a command waits for its reply.
        advance_timeout_s: how long a lockstep ``advance`` may take.
        session: an already open session to use instead (not closed by :meth:`close`).
        zenoh_config_file: a zenoh JSON5 client config (credentials, TLS) the endpoints are set over.

    Raises:
        LinkError: the session cannot be opened.
    """

    def __init__(
        self,
        connect: str | Sequence[str] | None,
        robot_id: str = "r1",
        *,
        command_timeout_s: float = 2.0,
        advance_timeout_s: float = 10.0,
        session: zenoh.Session | None = None,
        zenoh_config_file: str | None = None,
    ) -> None:
        self.robot_id = robot_id
        self.keys = P.Keys(robot_id)
        self.command_timeout_s = command_timeout_s
        self.advance_timeout_s = advance_timeout_s
        self._own_session = session is None
        if session is None:
            if connect is None:
                raise LinkError("no endpoint to connect to")
            self.session = open_session(netconfig.client_config(connect), zenoh_config_file)
        else:
            self.session = session
        self._lock = threading.Lock()
        self._seq = 0
        self._alive = False
        self._alive_changed = threading.Condition(self._lock)
        self._latest: P.Telemetry | None = None
        self._latest_wall = 0.0
        self._latest_pub: P.Telemetry | None = None  # newest frame from the publication (not from acks)
        self._latest_pub_wall = 0.0
        self._truth: P.Truth | None = None
        self._truth_new = False
        self._tel_new = False
        self._pack_time_s: float | None = None
        self.health = TelemetryHealth()
        self.commands_sent = 0
        self.last_ack: P.Ack | None = None
        self._last_heartbeat_wall = 0.0
        self._last_heartbeat_sim = -1e9
        self._closed = False
        #: called as on_command(name, fields, ack or None, error) after every command except
        #: successful advance/heartbeat/state (the executive journals them)
        self.on_command: CommandHook | None = None
        #: wall time (monotonic) of the last command that failed at the link level
        self.last_failure_wall = -1e9
        #: lockstep: hold each setpoint until the tick's advance carries it (see the module docstring)
        self.batch_setpoints = False
        self._pending_sp: P.Setpoint | None = None
        #: a carried setpoint's refusal, raised by the next setpoint() call (then cleared)
        self.setpoint_refusal: str | None = None
        self._inflight: Any = None  # (handler, advance message, setpoint message or None, what, timeout)
        self._tokens: set[Any] = set()  # cancellation tokens of the queries waiting for a reply
        #: the pack's spools and cables (from its describe token or reply; the shipped arm's until then)
        self.counts: P.Counts = P.DEFAULT_COUNTS
        self._described = False  # the describe token (or reply) gave the counts
        #: the pack's description, once :meth:`describe` got it
        self.description: P.PackDescription | None = None
        #: a watchdog trip seen in the pack's telemetry that interrupted motion or the spindle (the
        #: text says when), else None
        self.watchdog_trip: str | None = None
        self._wd_fed_seen = False
        #: called as on_link_event(level, text) on the calling thread for what an operator should hear
        #: of the link (a slow reply); the executive journals and prints it
        self.on_link_event: Any = None
        self._hb_thread: threading.Thread | None = None
        self._hb_proc: subprocess.Popen[bytes] | None = None
        self._hb_ready = False
        self._hb_lines = b""
        self._hb_stats: dict[str, Any] | None = None
        self._connect = [connect] if isinstance(connect, str) else list(connect or [])
        self._config_file = zenoh_config_file
        self._hb_period_s = 0.1
        self._loop_seen = 0.0
        self._hb_failure: str | None = None
        self._hb_stop = threading.Event()
        #: heartbeats the thread sent, the failed ones, and the gaps between the sends, s
        self.heartbeats_sent = 0
        self.heartbeat_failures = 0
        self.heartbeat_gaps_s: list[float] = []
        #: the heartbeat thread's nice value (None: it could not be raised; the process's own)
        self.heartbeat_nice: int | None = None
        self._subs: list[Any] = []
        try:
            self._subs.append(self.session.declare_subscriber(self.keys.telemetry, self._on_telemetry))
            self._subs.append(self.session.declare_subscriber(self.keys.truth, self._on_truth))
            self._subs.append(self.session.liveliness().declare_subscriber(self.keys.alive_pack_all, self._on_alive, history=True))
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ callbacks (zenoh threads)
    def _on_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key != self.keys.alive_pack:  # the describe token: the pack's counts
            fields = P.describe_token_fields(key)
            if fields is not None and sample.kind == zenoh.SampleKind.PUT:
                _rid, sections, spools, cables, _sha = fields
                if spools == 2 * sections and cables == 4 * sections and 1 <= sections <= 64:
                    with self._alive_changed:
                        self.counts = P.Counts(spools, cables)
                        self._described = True
                        self._alive_changed.notify_all()
            return
        with self._alive_changed:
            self._alive = sample.kind == zenoh.SampleKind.PUT
            tokens = list(self._tokens) if not self._alive else []
            self._alive_changed.notify_all()
        for tok in tokens:  # the pack is gone: end every wait for its replies now
            with contextlib.suppress(Exception):
                tok.cancel()

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            t = P.decode_telemetry(sample.payload.to_bytes(), self.counts)
        except P.ProtocolError as exc:
            with self._lock:
                self.health.bad_frames += 1
                self.health.last_error = str(exc)
            return
        now = time.monotonic()
        with self._lock:
            h = self.health
            prev = self._latest_pub
            if prev is not None:
                if t.seq > prev.seq + 1:
                    h.seq_gaps += t.seq - prev.seq - 1
                elif t.seq <= prev.seq:
                    h.seq_backwards += 1
                    h.last_error = f"telemetry seq went from {prev.seq} to {t.seq}"
                if t.sim_time_s < prev.sim_time_s:
                    h.time_backwards += 1
                    h.last_error = f"telemetry time went back from {prev.sim_time_s:.4f} s to {t.sim_time_s:.4f} s"
            h.frames += 1
            if prev is not None and prev.watchdog_ok and not t.watchdog_ok and t.seq > prev.seq:
                h.watchdog_holds += 1
            if prev is None or (t.seq > prev.seq and t.sim_time_s >= prev.sim_time_s):
                # only a new frame counts as fresh: a repeated (frozen) one does not
                self._latest_pub, self._latest_pub_wall = t, now
                self._take(t, now)

    def _take(self, t: P.Telemetry, now: float) -> None:
        if self._latest is None or t.sim_time_s >= self._latest.sim_time_s:
            self._latest, self._latest_wall = t, now
            self._tel_new = True
            # a trip that interrupted motion or the spindle (what the pack latches): the frame
            # before it was fed and tracking (ok) or spinning
            busy, self._wd_fed_seen = self._wd_fed_seen, t.watchdog_ok and (t.state == "ok" or t.spindle_on)
            if not t.watchdog_ok and busy and self.watchdog_trip is None:
                self.watchdog_trip = (
                    f"the pack's watchdog held the arm (pack time {t.sim_time_s:.3f} s, last command it took seq {t.last_cmd_seq}): "
                    "no command reached it in time (the link was cut, or the executive was late)"
                )
        if self._pack_time_s is None or t.sim_time_s > self._pack_time_s:
            self._pack_time_s = t.sim_time_s

    def _on_truth(self, sample: zenoh.Sample) -> None:
        try:
            tr = _truth_decoder.decode(sample.payload.to_bytes())
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        with self._lock:
            self._truth = tr
            self._truth_new = True

    # ------------------------------------------------------------------ state
    def alive(self) -> bool:
        """True while the pack's liveliness token is present."""
        with self._lock:
            return self._alive and not self._closed

    def wait_alive(self, timeout_s: float) -> bool:
        """Wait until the pack's token appears; True if it did within ``timeout_s``.

        The pack declares its describe token first; if that has not arrived with the pack's
        token, wait for it up to :data:`DESCRIBE_TOKEN_WAIT_S` more (an older pack has none),
        so that the first reply is checked against the pack's own counts.
        """
        deadline = time.monotonic() + timeout_s
        with self._alive_changed:
            while not self._alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._alive_changed.wait(min(left, 0.1))
            end = time.monotonic() + DESCRIBE_TOKEN_WAIT_S
            while not self._described and time.monotonic() < end:
                self._alive_changed.wait(0.01)
            return True

    def latest(self) -> P.Telemetry | None:
        """The newest telemetry frame (from the publication or an ack), None before the first."""
        with self._lock:
            return self._latest

    def take_new_telemetry(self) -> P.Telemetry | None:
        """The newest frame if it arrived since the last call, else None (for the recorder)."""
        with self._lock:
            if not self._tel_new:
                return None
            self._tel_new = False
            return self._latest

    def take_new_truth(self) -> P.Truth | None:
        """The newest simulator truth frame if new since the last call."""
        with self._lock:
            if not self._truth_new:
                return None
            self._truth_new = False
            return self._truth

    def pack_time_s(self) -> float | None:
        """The newest pack time seen (telemetry or ack), s."""
        with self._lock:
            return self._pack_time_s

    def telemetry_lag(self, lockstep: bool) -> float | None:
        """How far the telemetry publication lags, s (None before the first frame).

        Lockstep: pack time (from acks) minus the newest published frame's time (sim s).
        Otherwise: wall seconds since the newest published frame arrived.
        """
        with self._lock:
            if self._latest_pub is None:
                return None
            if lockstep:
                return (self._pack_time_s or 0.0) - self._latest_pub.sim_time_s
            return time.monotonic() - self._latest_pub_wall

    def telemetry_sim_lag(self) -> float | None:
        """Pack time (the newest of acks and frames) minus the newest published frame's time, s."""
        with self._lock:
            if self._latest_pub is None:
                return None
            return (self._pack_time_s or 0.0) - self._latest_pub.sim_time_s

    # ------------------------------------------------------------------ commands
    def _next_seq(self) -> int:
        with self._lock:
            self._seq += 1
            return self._seq

    def _send(self, key: str, payload: bytes, timeout_s: float, what: str) -> tuple[Any, Any]:
        """Send a query; returns (reply handler, cancellation token). Raises LinkError."""
        if self._closed:
            raise LinkError(f"{what}: the link is closed")
        tok = zenoh.CancellationToken()
        with self._lock:
            # registered before the liveliness check: a token that disappears from here on cancels it
            alive = self._alive
            if alive:
                self._tokens.add(tok)
        if not alive:
            raise LinkError(f"{what} not sent: no pack is listening as {self.robot_id!r} (its liveliness token is absent)")
        try:
            handler = self.session.get(key, payload=payload, timeout=timeout_s, cancellation_token=tok)
        except Exception as exc:  # noqa: BLE001 - zenoh errors are plain exceptions
            self._forget(tok)
            raise LinkError(f"{what}: query failed: {exc}") from None
        self.commands_sent += 1
        return handler, tok

    def _forget(self, tok: Any) -> None:
        with self._lock:
            self._tokens.discard(tok)

    def _receive(self, handler: Any, tok: Any, key: str, timeout_s: float, what: str) -> bytes:
        """Wait for a query's (first) reply. Raises LinkError (pack lost, timeout, error reply)."""
        try:
            r = next(handler, None)
        except Exception as exc:  # noqa: BLE001
            r = None
            if not tok.is_cancelled:
                self._forget(tok)
                raise LinkError(f"{what}: query failed: {exc}") from None
        finally:
            self._forget(tok)
        if r is None or tok.is_cancelled:
            if tok.is_cancelled or self._gone_within(LOSS_SETTLE_S):
                raise LinkError(f"{what}: {PACK_LOST}: its liveliness token disappeared while the command waited for its reply")
            raise LinkError(f"{what}: the pack did not answer (no queryable at {key})")
        if r.ok is None:
            err = r.err.payload.to_bytes().decode("utf-8", "replace") if r.err is not None else "?"
            if err.strip().lower() == "timeout":
                if self._gone_within(LOSS_SETTLE_S):
                    raise LinkError(f"{what}: {PACK_LOST}: its liveliness token disappeared while the command waited for its reply")
                raise LinkError(f"{what}: the pack did not answer within {timeout_s:g} s")
            raise LinkError(f"{what}: the pack replied with an error: {err}")
        return r.ok.payload.to_bytes()

    def _gone_within(self, wait_s: float) -> bool:
        """True if the pack's token is gone, or goes within ``wait_s`` (a query that ended with
        no reply: zenoh ends it when the pack's session closes, just before the token goes)."""
        deadline = time.monotonic() + wait_s
        with self._alive_changed:
            while self._alive and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._alive_changed.wait(left)
            return True

    def _query(self, key: str, payload: bytes, timeout_s: float, what: str) -> bytes:
        t0 = time.monotonic()
        handler, tok = self._send(key, payload, timeout_s, what)
        try:
            return self._receive(handler, tok, key, timeout_s, what)
        finally:
            self._maybe_slow(what, time.monotonic() - t0)

    def _maybe_slow(self, what: str, took_s: float) -> None:
        """Tell the operator (on_link_event) of a reply that took more than SLOW_REPLY_S."""
        fn = self.on_link_event
        if fn is None or took_s < SLOW_REPLY_S or threading.current_thread() is self._hb_thread or what.startswith("capture"):
            return  # (a capture renders its images: slow by nature, and off the tick)
        with contextlib.suppress(Exception):  # reporting must never break a command
            fn("warn", f"the pack took {took_s * 1000:.0f} ms to answer {what} (a reply takes ms: the link or the pack stalled)")

    def command(self, cmd: P.Command, timeout_s: float | None = None) -> P.Ack:
        """Send one command and return its Ack.

        Raises:
            LinkError: no pack listening, no reply in time, or ``ok`` false (the pack's reason).
        """
        name = str(type(cmd).__struct_config__.tag)
        if self._inflight is not None:
            with contextlib.suppress(LinkError):  # the safety layer judges a failed advance; this command still goes
                self.advance_end()  # a command sent while an advance is in flight goes after it
        if self._pending_sp is not None and name != "setpoint":
            self._flush_setpoint()  # the pack gets the commands in the order they were made
        try:
            raw = self._query(self.keys.pack_cmd(name), P.encode(cmd), timeout_s or self.command_timeout_s, name)
            ack = _decode_ack(raw, name, self.counts)
        except LinkError as exc:
            self.last_failure_wall = time.monotonic()
            self._journal_cmd(name, cmd, None, str(exc))
            raise
        self._journal_cmd(name, cmd, ack, "")
        self._took_ack(ack)
        if not ack.ok:
            raise LinkError(f"pack refused {name}: {ack.error}")
        return ack

    def _took_ack(self, ack: P.Ack) -> None:
        now = time.monotonic()
        with self._lock:
            self.last_ack = ack
            if self._pack_time_s is None or ack.sim_time_s > self._pack_time_s:
                self._pack_time_s = ack.sim_time_s
            if ack.telemetry is not None:
                self._take(ack.telemetry, now)

    def _flush_setpoint(self) -> None:
        """Send a held setpoint on its own (another command is about to go out)."""
        sp, self._pending_sp = self._pending_sp, None
        if sp is not None:
            try:
                self.command(sp)
            except LinkError as exc:  # the command that follows still goes; the skill hears of it next
                self.setpoint_refusal = str(exc)

    def _journal_cmd(self, name: str, cmd: P.Command, ack: P.Ack | None, error: str) -> None:
        fn = self.on_command
        if fn is None or (name in _QUIET_COMMANDS and ack is not None and ack.ok):
            return
        fields = {f: getattr(cmd, f) for f in cmd.__struct_fields__ if f not in ("schema",)}
        with contextlib.suppress(Exception):  # journaling must never break a command
            fn(name, fields, ack, error)

    def setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> P.Ack:
        """Position targets for the 24 spools (mm) and the drum feed (mm).

        With :attr:`batch_setpoints` (lockstep) the setpoint is held for the tick's ``advance``
        (which the pack refuses whole if it refuses the setpoint); the Ack returned is then
        provisional (``ok`` true, the pack's last known state), and a refusal is raised by the
        next call. A second setpoint in the same tick replaces the first.

        Raises:
            LinkError: no pack listening, no reply in time, a refusal (of this setpoint, or
                of the previous one an advance carried).
        """
        if self.setpoint_refusal is not None:
            why, self.setpoint_refusal = self.setpoint_refusal, None
            raise LinkError(why)
        sp = P.Setpoint(schema=P.SCHEMA, seq=self._next_seq(), spools_mm=[float(x) for x in spools_mm], drum_feed_mm=float(drum_feed_mm))
        if not self.batch_setpoints:
            return self.command(sp, min(self.command_timeout_s, REALTIME_SETPOINT_TIMEOUT_S))
        if self._inflight is not None:
            self.advance_end()
        if self._closed:
            raise LinkError("setpoint: the link is closed")
        if not self.alive():
            raise LinkError(f"setpoint not sent: no pack is listening as {self.robot_id!r} (its liveliness token is absent)")
        if self._pending_sp is not None:
            self._journal_cmd("setpoint", self._pending_sp, None, "replaced by a later setpoint in the same tick (not sent)")
        self._pending_sp = sp
        last = self.last_ack
        return P.Ack(
            schema=P.SCHEMA,
            seq=sp.seq,
            ok=True,
            error="",
            sim_time_s=self._pack_time_s or 0.0,
            state=last.state if last is not None else "ok",
        )

    def spindle(self, on: bool, rpm: float = 0.0) -> P.Ack:
        """Switch the spindle (rpm)."""
        return self.command(P.Spindle(schema=P.SCHEMA, seq=self._next_seq(), on=bool(on), rpm=float(rpm)))

    def hold(self) -> P.Ack:
        """Hold the arm where it is; spindle off."""
        return self.command(P.Hold(schema=P.SCHEMA, seq=self._next_seq()))

    def estop(self, reason: str = "") -> P.Ack:
        """Emergency stop (latched)."""
        return self.command(P.EStop(schema=P.SCHEMA, seq=self._next_seq(), reason=reason))

    def reset(self) -> P.Ack:
        """Clear a latched e-stop or fault."""
        return self.command(P.Reset(schema=P.SCHEMA, seq=self._next_seq()))

    def heartbeat(self) -> P.Ack:
        """Feed the pack's watchdog."""
        # a short timeout: a frozen pack must not block the tick loop for the full command timeout
        # (a heartbeat that times out only warns; the safety layer then sees the telemetry stale)
        ack = self.command(P.Heartbeat(schema=P.SCHEMA, seq=self._next_seq()), min(self.command_timeout_s, HEARTBEAT_TIMEOUT_S))
        self._last_heartbeat_wall = time.monotonic()
        self._last_heartbeat_sim = ack.sim_time_s
        return ack

    def maybe_heartbeat(self, period_s: float = 0.1) -> P.Ack | None:
        """Keep the pack's watchdog fed; the tick loop calls it every iteration.

        In lockstep (:attr:`batch_setpoints`) send a heartbeat if ``period_s`` has passed on
        the wall or the pack's clock (the tick's advance usually carries one). Otherwise the
        first call starts the heartbeat thread (one heartbeat every ``period_s`` of wall time,
        whatever the tick loop is doing) and every call renews its lease (:data:`LOOP_LEASE_S`);
        it returns None, and raises a heartbeat failure the thread saw since the last call.

        Raises:
            LinkError: the heartbeat (lockstep) or one of the thread's failed.
        """
        if not self.batch_setpoints:
            self._loop_seen = time.monotonic()
            if self._hb_proc is None and self._hb_thread is None and not self._closed:
                self._hb_period_s = min(period_s, HEARTBEAT_PERIOD_S)
                self._start_heartbeats()
            if self._hb_proc is not None:
                self._tend_heartbeat_process()
                if not self._hb_ready and not self._hb_thread_running():
                    # until the process's first ack (it takes a second or two to start and open
                    # its session) a thread of this process sends them: never the tick thread,
                    # whose first ticks may take hundreds of ms
                    self._start_heartbeat_thread()
            with self._lock:
                why, self._hb_failure = self._hb_failure, None
            if why is not None:
                raise LinkError(why)
            return None
        pt = self.pack_time_s()
        due_wall = time.monotonic() - self._last_heartbeat_wall >= period_s
        due_sim = pt is not None and pt - self._last_heartbeat_sim >= period_s
        if due_wall or due_sim:
            return self.heartbeat()
        return None

    def start_heartbeat_process(self, period_s: float = HEARTBEAT_PERIOD_S) -> bool:
        """Off lockstep, start the heartbeat process now (before the skills are set up), so that it
        has opened its session and sends from the first tick on; it sends only once the tick loop
        calls :meth:`maybe_heartbeat`. True if the process started."""
        if self.batch_setpoints or self._hb_proc is not None or self._hb_thread is not None or self._closed:
            return self._hb_proc is not None
        self._hb_period_s = min(period_s, HEARTBEAT_PERIOD_S)
        self._start_heartbeats()
        return self._hb_proc is not None

    def _start_heartbeats(self) -> None:
        """The heartbeat process (a thread of this process where it cannot run: a borrowed session)."""
        if self._connect and self._own_session:
            cmd = [sys.executable, "-m", "executive.heartbeat", "--id", self.robot_id]
            for ep in self._connect:
                cmd += ["--connect", ep]
            if self._config_file:
                cmd += ["--zenoh-config", str(self._config_file)]
            cmd += ["--period-s", f"{self._hb_period_s:g}", "--lease-s", f"{LOOP_LEASE_S:g}", "--timeout-s", f"{HEARTBEAT_TIMEOUT_S:g}"]
            env = dict(os.environ)
            repo = str(Path(__file__).resolve().parents[1])
            env["PYTHONPATH"] = os.pathsep.join([repo, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
            try:
                self._hb_proc = subprocess.Popen(
                    cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, preexec_fn=_die_with_parent
                )
            except OSError:
                self._hb_proc = None
            else:
                assert self._hb_proc.stdin is not None and self._hb_proc.stdout is not None
                os.set_blocking(self._hb_proc.stdin.fileno(), False)
                os.set_blocking(self._hb_proc.stdout.fileno(), False)
                return
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        self._hb_thread.start()

    def _tend_heartbeat_process(self) -> None:
        """Renew the heartbeat process's lease (a byte on its stdin) and read what it said."""
        proc = self._hb_proc
        assert proc is not None and proc.stdin is not None and proc.stdout is not None
        with contextlib.suppress(BlockingIOError, BrokenPipeError, OSError):
            os.write(proc.stdin.fileno(), b".")
        self._read_heartbeat_lines()
        if proc.poll() is not None and self._hb_ready and not self._closed:
            # it ended (it could not open its session?): heartbeats from a thread of this process
            self._hb_failure = f"the heartbeat process ended (exit {proc.returncode}): heartbeats now come from the executive's process"
            self._hb_ready = False
        if proc.poll() is not None and not self._hb_thread_running() and not self._closed:
            self._start_heartbeat_thread()

    def _hb_thread_running(self) -> bool:
        return self._hb_thread is not None and self._hb_thread.is_alive()

    def _start_heartbeat_thread(self) -> None:
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        self._hb_thread.start()

    def _read_heartbeat_lines(self) -> None:
        proc = self._hb_proc
        if proc is None or proc.stdout is None:
            return
        try:
            data = os.read(proc.stdout.fileno(), 65536)
        except (BlockingIOError, OSError):
            data = b""
        self._take_heartbeat_output(data)

    def _take_heartbeat_output(self, data: bytes, last: bool = False) -> None:
        """The heartbeat process's lines: ready, fail <why>, stats <json>."""
        self._hb_lines += data + (b"\n" if last else b"")
        *lines, self._hb_lines = self._hb_lines.split(b"\n")
        for raw in lines:
            line = raw.decode("utf-8", "replace").strip()
            if line == "ready":
                self._hb_ready = True
            elif line.startswith("fail "):
                self.heartbeat_failures += 1
                self.last_failure_wall = time.monotonic()
                with self._lock:
                    self._hb_failure = line[5:]
            elif line.startswith("stats "):
                with contextlib.suppress(ValueError):
                    self._hb_stats = json.loads(line[6:])

    def _stop_heartbeat_process(self) -> None:
        proc, self._hb_proc = self._hb_proc, None
        if proc is None:
            return
        with contextlib.suppress(OSError):
            assert proc.stdin is not None
            proc.stdin.close()  # it sends its stats and exits
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=2.0)
        if proc.stdout is not None:
            with contextlib.suppress(OSError, ValueError):
                os.set_blocking(proc.stdout.fileno(), True)
                self._take_heartbeat_output(proc.stdout.read() or b"", last=True)
            with contextlib.suppress(OSError):
                proc.stdout.close()

    def _heartbeat_loop(self) -> None:
        """The heartbeat thread: one heartbeat every period on a fixed schedule, while the tick
        loop's lease lasts. It does not wait for the replies (a callback takes them), so a slow
        reply never delays the next heartbeat; heartbeats go at real-time priority, express (not
        batched). It journals nothing (the tick thread does, from maybe_heartbeat)."""
        period = self._hb_period_s
        self.heartbeat_nice = _raise_priority(HEARTBEAT_NICE)
        nxt = time.monotonic()
        last_sent: float | None = None
        key = self.keys.pack_cmd("heartbeat")
        timeout = min(self.command_timeout_s, HEARTBEAT_TIMEOUT_S)
        while not self._closed and not self._hb_stop.is_set():
            proc = self._hb_proc
            if proc is not None and self._hb_ready and proc.poll() is None:
                return  # the heartbeat process has taken over
            now = time.monotonic()
            if nxt > now:
                if self._hb_stop.wait(nxt - now):
                    return
                now = time.monotonic()
            nxt = max(nxt + period, now)  # late (a stall): the next one a full period on, no burst
            if now - self._loop_seen > LOOP_LEASE_S or not self.alive():
                last_sent = None  # the tick loop stopped (or no pack): let the pack's watchdog act
                continue
            if last_sent is not None:
                self.heartbeat_gaps_s.append(now - last_sent)
                if len(self.heartbeat_gaps_s) > 100_000:
                    del self.heartbeat_gaps_s[:50_000]
            last_sent = now
            msg = P.Heartbeat(schema=P.SCHEMA, seq=self._next_seq())
            state = {"answered": False}
            try:
                self.session.get(
                    key,
                    zenoh.handlers.Callback(self._hb_reply(state), self._hb_done(state, msg.seq)),
                    payload=P.encode(msg),
                    timeout=timeout,
                    priority=zenoh.Priority.REAL_TIME,
                    express=True,
                )
                self.heartbeats_sent += 1
                self.commands_sent += 1
            except Exception as exc:  # noqa: BLE001 - zenoh errors are plain exceptions
                self._hb_failed(f"heartbeat: query failed: {exc}")

    def _hb_failed(self, why: str) -> None:
        self.heartbeat_failures += 1
        self.last_failure_wall = time.monotonic()
        with self._lock:
            self._hb_failure = why

    def _hb_reply(self, state: dict[str, bool]) -> Any:
        def on_reply(r: Any) -> None:
            state["answered"] = True
            if r.ok is None:
                err = r.err.payload.to_bytes().decode("utf-8", "replace") if r.err is not None else "?"
                if err.strip().lower() == "timeout":
                    self._hb_failed(f"heartbeat: the pack did not answer within {HEARTBEAT_TIMEOUT_S:g} s")
                else:
                    self._hb_failed(f"heartbeat: the pack replied with an error: {err}")
                return
            try:
                ack = _decode_ack(r.ok.payload.to_bytes(), "heartbeat", self.counts)
            except LinkError as exc:
                self._hb_failed(str(exc))
                return
            self._took_ack(ack)
            self._last_heartbeat_wall = time.monotonic()
            self._last_heartbeat_sim = ack.sim_time_s
            if not ack.ok:
                self._hb_failed(f"pack refused heartbeat: {ack.error}")

        return on_reply

    def _hb_done(self, state: dict[str, bool], seq: int) -> Any:
        def on_done() -> None:
            if not state["answered"] and not self._closed and self.alive():
                self._hb_failed(f"heartbeat {seq}: no reply (no queryable answered)")

        return on_done

    @property
    def heartbeats_by_process(self) -> bool:
        """True while the heartbeat process sends the heartbeats (it has had its first ack)."""
        proc = self._hb_proc
        return proc is not None and self._hb_ready and proc.poll() is None

    def stop_heartbeats(self) -> None:
        """Stop the heartbeats (the run is over: the pack's watchdog may hold the arm from now)."""
        self._hb_stop.set()
        self._stop_heartbeat_process()
        hb = self._hb_thread
        if hb is not None and hb is not threading.current_thread():
            hb.join(timeout=HEARTBEAT_TIMEOUT_S + 0.5)

    def heartbeat_timing(self) -> dict[str, Any]:
        """The heartbeat thread's figures: sent, failed, the gaps between sends (median, p99, worst, ms)."""
        gaps = sorted(self.heartbeat_gaps_s)

        def q(f: float) -> float:
            return round(gaps[min(len(gaps) - 1, int(f * len(gaps)))] * 1e3, 2) if gaps else 0.0

        if self._hb_stats is not None:  # the heartbeat process's own figures (it sent them)
            return {"by": "process", "period_ms": round(self._hb_period_s * 1e3, 1), **self._hb_stats}
        return {
            "by": "thread",
            "sent": self.heartbeats_sent,
            "failed": self.heartbeat_failures,
            "period_ms": round(self._hb_period_s * 1e3, 1),
            "nice": self.heartbeat_nice,
            "gap_median_ms": q(0.5),
            "gap_p99_ms": q(0.99),
            "gap_worst_ms": round(gaps[-1] * 1e3, 2) if gaps else 0.0,
        }

    def take_arm_as_it_is(self) -> bool:
        """Send ``hold`` if the pack's newest telemetry shows a watchdog hold (it refuses setpoints
        after one that interrupted motion until a hold: ``docs/protocol.md`` §4); True if it did.
        For a new run or a recovery, which decide afresh what the arm does."""
        t = self.latest()
        if t is None or t.state != "hold" or t.watchdog_ok or t.last_cmd_seq < 0:
            return False
        self.hold()
        return True

    def describe(self, timeout_s: float = DESCRIBE_TIMEOUT_S) -> P.PackDescription | None:
        """Ask the pack what it drives (``pack/describe``); its counts then check every frame.

        Returns:
            The description, or None if no pack answered (an older pack that does not describe
            itself: it is taken as the shipped 24-spool arm, :data:`skills.pack.protocol.DEFAULT_COUNTS`).

        Raises:
            LinkError: the pack answered with an error or with a description that does not decode.
        """
        try:
            replies = list(self.session.get(self.keys.describe, timeout=timeout_s))
        except Exception as exc:  # noqa: BLE001 - zenoh errors are plain exceptions
            raise LinkError(f"describe: query failed: {exc}") from None
        if not replies:
            return None
        r = replies[0]
        if r.ok is None:
            err = r.err.payload.to_bytes().decode("utf-8", "replace") if r.err is not None else "?"
            if err.strip().lower() == "timeout":
                return None
            raise LinkError(f"describe: the pack replied with an error: {err}")
        try:
            desc = P.decode_description(r.ok.payload.to_bytes())
        except P.ProtocolError as exc:
            raise LinkError(f"describe: {exc}") from None
        if desc.robot_id != self.robot_id:
            raise LinkError(f"describe: the pack that answered as {self.robot_id!r} calls itself {desc.robot_id!r}")
        with self._lock:
            self.description = desc
            self.counts = desc.counts
            self._described = True
        return desc

    def advance(self, dt_s: float) -> P.Ack:
        """Lockstep only: advance the pack's simulated time by ``dt_s`` (reply when done).

        Raises:
            SetpointRefused: the setpoint it carried was refused (nothing happened).
            LinkError: anything else.
        """
        self.advance_begin(dt_s)
        return self.advance_end()

    def advance_begin(self, dt_s: float) -> None:
        """Send the ``advance`` (with the held setpoint and a heartbeat, if batching) without
        waiting; :meth:`advance_end` collects the reply. Raises LinkError if it cannot be sent."""
        if self._inflight is not None:
            self.advance_end()
        sp, self._pending_sp = self._pending_sp, None
        seq = self._next_seq()
        if self.batch_setpoints:
            msg = P.Advance(
                schema=P.SCHEMA,
                seq=seq,
                dt_s=float(dt_s),
                spools_mm=None if sp is None else sp.spools_mm,
                drum_feed_mm=None if sp is None else sp.drum_feed_mm,
                heartbeat=True,
            )
        else:
            msg = P.Advance(schema=P.SCHEMA, seq=seq, dt_s=float(dt_s))
        key = self.keys.pack_cmd("advance")
        try:
            # (not a declared Querier: with one, the secured deployment's test (access control) stalled)
            handler, tok = self._send(key, P.encode(msg), self.advance_timeout_s, "advance")
        except LinkError as exc:
            self.last_failure_wall = time.monotonic()
            self._journal_advance(sp, msg, None, str(exc))
            raise
        self._inflight = (handler, tok, msg, sp)

    def _journal_advance(self, sp: Any, msg: Any, ack: P.Ack | None, error: str) -> None:
        """Journal an advance, and the setpoint it carried (if any) first, with their outcome."""
        if sp is not None:
            self._journal_cmd("setpoint", sp, ack, error)
        self._journal_cmd("advance", msg, ack, error)

    def advance_end(self) -> P.Ack:
        """Wait for the reply of the advance :meth:`advance_begin` sent.

        Raises:
            SetpointRefused: the setpoint it carried was refused (nothing happened; the next
                ``setpoint`` call raises the refusal for the skill).
            LinkError: no advance in flight, pack lost, no reply in time, refused.
        """
        if self._inflight is None:
            raise LinkError("advance: none in flight")
        handler, tok, msg, sp = self._inflight
        self._inflight = None
        t0 = time.monotonic()  # the wait for the reply (the executive recorded the tick since it went out)
        key = self.keys.pack_cmd("advance")
        try:
            ack = _decode_ack(self._receive(handler, tok, key, self.advance_timeout_s, "advance"), "advance", self.counts)
        except LinkError as exc:
            self.last_failure_wall = time.monotonic()
            self._journal_advance(sp, msg, None, str(exc))
            self._maybe_slow("advance", time.monotonic() - t0)
            raise
        self._maybe_slow("advance", time.monotonic() - t0)
        self._journal_advance(sp, msg, ack, "")
        self._took_ack(ack)
        if not ack.ok:
            if sp is not None:
                self.setpoint_refusal = f"pack refused setpoint: {ack.error}"
                raise SetpointRefused(self.setpoint_refusal)
            raise LinkError(f"pack refused advance: {ack.error}")
        if msg.heartbeat:
            self._last_heartbeat_wall = time.monotonic()
            self._last_heartbeat_sim = ack.sim_time_s
        return ack

    @property
    def advance_in_flight(self) -> bool:
        """True between :meth:`advance_begin` and :meth:`advance_end`."""
        return self._inflight is not None

    def state(self) -> P.Ack:
        """Ask for the latest telemetry (in ``Ack.telemetry``)."""
        return self.command(P.StateQuery(schema=P.SCHEMA, seq=self._next_seq()))

    def inject_fault(self, kind: str, index: int = 0, value: float = 0.0, duration_s: float = 0.0) -> P.Ack:
        """Tests only: ask a pack started with ``--fault-injection`` to inject a fault."""
        msg = P.FaultInject(schema=P.SCHEMA, seq=self._next_seq(), kind=kind, index=index, value=value, duration_s=duration_s)
        raw = self._query(self.keys.fault, P.encode(msg), self.command_timeout_s, "fault")
        try:
            ack = P.decode_ack(raw, self.counts)
        except P.ProtocolError as exc:
            raise LinkError(f"fault: {exc}") from None
        if not ack.ok:
            raise LinkError(f"pack refused fault injection: {ack.error}")
        return ack

    def capture(self, camera: str, timeout_s: float = 5.0) -> P.CameraFrame:
        """Capture one image from ``camera`` (blocking: call it off the tick)."""
        raw = self._query(
            self.keys.camera(camera), P.encode(P.CameraRequest(schema=P.SCHEMA, seq=self._next_seq())), timeout_s, f"capture {camera}"
        )
        try:
            frame = _frame_decoder.decode(raw)
        except (msgspec.ValidationError, msgspec.DecodeError):
            try:
                ack = P.decode_ack(raw, self.counts)
            except P.ProtocolError:
                raise LinkError(f"capture {camera}: the reply is neither a camera frame nor an ack") from None
            raise LinkError(f"capture {camera} refused: {ack.error}") from None
        if frame.schema != P.SCHEMA:
            raise LinkError(f"capture {camera}: frame schema {frame.schema} is not {P.SCHEMA}")
        return frame

    def true_profile(self, blade: str, timeout_s: float = 5.0) -> P.BladeProfile:
        """Simulator only: the blade's true leading-edge profile (``pack/truth/profile``), for the
        executive's truth figures; a real pack does not serve the key (LinkError). Never given to
        a skill: the skills' link Protocol has no such method."""
        raw = self._query(
            self.keys.truth_profile,
            P.encode(P.ProfileRequest(schema=P.SCHEMA, seq=self._next_seq(), blade=blade)),
            timeout_s,
            f"true profile of {blade}",
        )
        try:
            return P.decode_blade_profile(raw)
        except P.ProtocolError as exc:
            try:
                ack = P.decode_ack(raw)
            except P.ProtocolError:
                raise LinkError(f"true profile of {blade}: {exc}") from None
            raise LinkError(f"true profile of {blade} refused: {ack.error}") from None

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Undeclare everything and close the session (if this link opened it). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._hb_stop.set()
        self._stop_heartbeat_process()
        with self._lock:
            tokens = list(self._tokens)
        for tok in tokens:
            with contextlib.suppress(Exception):
                tok.cancel()
        self._inflight = None
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self._subs.clear()
        hb = self._hb_thread
        if hb is not None and hb is not threading.current_thread():
            hb.join(timeout=HEARTBEAT_TIMEOUT_S + 0.5)
        if self._own_session:
            with contextlib.suppress(Exception):
                self.session.close()

    def __enter__(self) -> PackLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _die_with_parent() -> None:
    """In the heartbeat process (Linux): SIGTERM when the executive dies, even by SIGKILL."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, 15)  # PR_SET_PDEATHSIG, SIGTERM


def _raise_priority(nice: int) -> int | None:
    """Give the calling thread ``nice`` (Linux: per thread) if the process may; the value, or None."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
        return nice
    except (OSError, AttributeError):  # not permitted, or not Linux: the thread keeps the process's
        return None


def _decode_ack(raw: bytes, name: str, counts: P.Counts = P.DEFAULT_COUNTS) -> P.Ack:
    """The pack's reply to command ``name``, validated against the pack's counts (a malformed reply is a LinkError)."""
    try:
        return P.decode_ack(raw, counts)
    except P.ProtocolError as exc:
        raise LinkError(f"{name}: {exc}") from None
