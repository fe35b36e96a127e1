"""The executive's link to the turning tool (``skills.pack.turning``) over a Zenoh session.

:class:`TurningLink` shares the pack link's session: it follows the tool's liveliness token
(``alive/turning``) and telemetry, and sends its commands as queries that are answered at once
(a turn goes on after the reply; the telemetry says when it is done). Skills use it through
``skills.pack.link.TurningLinkLike`` (``setup(turning=...)``). A query to a tool whose token is
gone is not sent: the :class:`~skills.pack.link.LinkError` says the tool is lost.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any

import msgspec
import zenoh

from skills.pack import turning as T
from skills.pack.link import LinkError
from skills.pack.protocol import SCHEMA, ProtocolError

__all__ = ["TurningLink", "TURNING_LOST"]

TURNING_LOST = "turning tool lost"
_encode = msgspec.json.Encoder().encode


class TurningLink:
    """The turning tool of robot ``robot_id`` on an open Zenoh ``session``.

    Args:
        session: the executive's session (the pack link's).
        robot_id: the robot id of the key expressions.
        timeout_s: how long a command waits for its reply.
    """

    def __init__(self, session: Any, robot_id: str, timeout_s: float = 2.0) -> None:
        self.session = session
        self.keys = T.TurningKeys(robot_id)
        self.timeout_s = float(timeout_s)
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._alive = False
        self._latest: T.TurningTelemetry | None = None
        self._seq = 0
        self.bad_frames = 0
        self._subs: list[Any] = [
            session.declare_subscriber(self.keys.telemetry, self._on_telemetry),
            session.liveliness().declare_subscriber(self.keys.alive, self._on_alive, history=True),
        ]

    # ------------------------------------------------------------------ callbacks (zenoh threads)
    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self._changed:
            self._alive = sample.kind == zenoh.SampleKind.PUT
            self._changed.notify_all()

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            t = T.decode_turning_telemetry(sample.payload.to_bytes())
        except ProtocolError:
            with self._lock:
                self.bad_frames += 1
            return
        with self._changed:
            if self._latest is None or t.seq > self._latest.seq:
                self._latest = t
            self._changed.notify_all()

    # ------------------------------------------------------------------ state
    def alive(self) -> bool:
        """True while the turning tool's liveliness token is present."""
        with self._lock:
            return self._alive

    def wait_alive(self, timeout_s: float) -> bool:
        """Wait until the tool's token is there (True) or ``timeout_s`` passes (False)."""
        with self._changed:
            return self._changed.wait_for(lambda: self._alive, timeout_s)

    def latest(self) -> T.TurningTelemetry | None:
        """The newest telemetry received (None before the first)."""
        with self._lock:
            return self._latest

    # ------------------------------------------------------------------ commands
    def _command(self, name: str, msg: msgspec.Struct) -> T.TurnAck:
        what = f"turning tool {name}"
        if not self.alive():
            raise LinkError(f"{what} not sent: {TURNING_LOST} (its liveliness token {self.keys.alive} is absent)")
        try:
            replies = self.session.get(
                self.keys.cmd(name) if name != "fault" else self.keys.fault, payload=_encode(msg), timeout=self.timeout_s
            )
            r = next(iter(replies), None)
        except Exception as exc:  # noqa: BLE001 - zenoh errors are plain exceptions
            raise LinkError(f"{what}: query failed: {exc}") from None
        if r is None or r.ok is None:
            if not self.alive():
                raise LinkError(f"{what}: {TURNING_LOST} (its liveliness token went while the command waited)")
            raise LinkError(f"{what}: the turning tool did not answer within {self.timeout_s:g} s")
        try:
            ack = T.decode_turn_ack(r.ok.payload.to_bytes())
        except ProtocolError as exc:
            raise LinkError(f"{what}: {exc}") from None
        if ack.telemetry is not None:
            with self._lock:
                if self._latest is None or ack.telemetry.seq >= self._latest.seq:
                    self._latest = ack.telemetry
        return ack

    def _next(self) -> int:
        with self._lock:
            self._seq += 1
            return self._seq

    def turn_to(self, angle_rad: float, speed_rad_s: float) -> T.TurnAck:
        """Turn the rotor to ``angle_rad`` at ``speed_rad_s`` (raises LinkError)."""
        return self._command(
            "turn_to", T.TurnTo(schema=SCHEMA, seq=self._next(), angle_rad=float(angle_rad), speed_rad_s=float(speed_rad_s))
        )

    def turn_by(self, delta_rad: float, speed_rad_s: float) -> T.TurnAck:
        """Turn the rotor by ``delta_rad`` at ``speed_rad_s`` (raises LinkError)."""
        return self._command(
            "turn_by", T.TurnBy(schema=SCHEMA, seq=self._next(), delta_rad=float(delta_rad), speed_rad_s=float(speed_rad_s))
        )

    def stop(self) -> T.TurnAck:
        """Stop the rotor where it is; clears a latched fault (raises LinkError)."""
        return self._command("stop", T.TurnStop(schema=SCHEMA, seq=self._next()))

    def state(self) -> T.TurnAck:
        """The tool's telemetry in the reply (raises LinkError)."""
        return self._command("state", T.TurnState(schema=SCHEMA, seq=self._next()))

    def inject_fault(self, kind: str, value: float = 0.0) -> T.TurnAck:
        """Tests only: a fault in the simulated tool (``--fault-injection``)."""
        return self._command("fault", T.TurnFault(schema=SCHEMA, seq=self._next(), kind=kind, value=float(value)))

    def close(self) -> None:
        """Drop the subscriptions (the session stays the pack link's)."""
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self._subs = []
