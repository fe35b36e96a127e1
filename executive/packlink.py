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
- sends heartbeats (:meth:`PackLink.maybe_heartbeat`) so the pack's watchdog stays quiet;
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
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

from skills.pack import netconfig
from skills.pack import protocol as P
from skills.pack.link import CommandHook, LinkError, SetpointRefused

__all__ = ["PackLink", "TelemetryHealth", "open_session", "LinkError", "SetpointRefused", "PACK_LOST"]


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


@dataclass
class TelemetryHealth:
    """What the link has seen of the telemetry stream."""

    frames: int = 0
    bad_frames: int = 0
    seq_gaps: int = 0
    seq_backwards: int = 0
    time_backwards: int = 0
    last_error: str = ""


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
        self._subs: list[Any] = []
        try:
            self._subs.append(self.session.declare_subscriber(self.keys.telemetry, self._on_telemetry))
            self._subs.append(self.session.declare_subscriber(self.keys.truth, self._on_truth))
            self._subs.append(self.session.liveliness().declare_subscriber(self.keys.alive_pack, self._on_alive, history=True))
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ callbacks (zenoh threads)
    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self._alive_changed:
            self._alive = sample.kind == zenoh.SampleKind.PUT
            tokens = list(self._tokens) if not self._alive else []
            self._alive_changed.notify_all()
        for tok in tokens:  # the pack is gone: end every wait for its replies now
            with contextlib.suppress(Exception):
                tok.cancel()

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            t = P.decode_telemetry(sample.payload.to_bytes())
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
            if prev is None or (t.seq > prev.seq and t.sim_time_s >= prev.sim_time_s):
                # only a new frame counts as fresh: a repeated (frozen) one does not
                self._latest_pub, self._latest_pub_wall = t, now
                self._take(t, now)

    def _take(self, t: P.Telemetry, now: float) -> None:
        if self._latest is None or t.sim_time_s >= self._latest.sim_time_s:
            self._latest, self._latest_wall = t, now
            self._tel_new = True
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
        """Wait until the pack's token appears; True if it did within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._alive_changed:
            while not self._alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._alive_changed.wait(min(left, 0.1))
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
        handler, tok = self._send(key, payload, timeout_s, what)
        return self._receive(handler, tok, key, timeout_s, what)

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
            ack = _decode_ack(self._query(self.keys.pack_cmd(name), P.encode(cmd), timeout_s or self.command_timeout_s, name), name)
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
            return self.command(sp)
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
        """Send a heartbeat if ``period_s`` has passed on the wall or the pack's clock."""
        pt = self.pack_time_s()
        due_wall = time.monotonic() - self._last_heartbeat_wall >= period_s
        due_sim = pt is not None and pt - self._last_heartbeat_sim >= period_s
        if due_wall or due_sim:
            return self.heartbeat()
        return None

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
        key = self.keys.pack_cmd("advance")
        try:
            ack = _decode_ack(self._receive(handler, tok, key, self.advance_timeout_s, "advance"), "advance")
        except LinkError as exc:
            self.last_failure_wall = time.monotonic()
            self._journal_advance(sp, msg, None, str(exc))
            raise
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
            ack = P.decode_ack(raw)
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
                ack = P.decode_ack(raw)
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
        if self._own_session:
            with contextlib.suppress(Exception):
                self.session.close()

    def __enter__(self) -> PackLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _decode_ack(raw: bytes, name: str) -> P.Ack:
    """The pack's reply to command ``name``, validated (a malformed reply is a LinkError)."""
    try:
        return P.decode_ack(raw)
    except P.ProtocolError as exc:
        raise LinkError(f"{name}: {exc}") from None
