"""What skills may use of the world outside the tree: the pack link, the clock, the event sink.

Skills receive these objects through py_trees' ``setup(**kwargs)`` (keys ``link``, ``clock``,
``events``, ``arm``, ``world``, ``executor``) and never import the executive or the
simulator. These Protocols say what the objects provide; the executive's ``PackLink``,
``MissionClock`` and recorder implement them, and tests may pass fakes.

The executive's tick loop needs more of a link than a skill does: :class:`TickLinkLike` (the
lockstep ``advance``, the watchdog's heartbeat, the simulator's truth frames) of every link, and
:class:`PipelinedLinkLike` of a link that can carry the tick's setpoint on its ``advance`` and
send the advance before collecting the reply (the executive's ``PackLink``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from skills.pack.protocol import Ack, CameraFrame, Telemetry, Truth

__all__ = [
    "PackLinkLike",
    "TickLinkLike",
    "PipelinedLinkLike",
    "CommandHook",
    "ClockLike",
    "EventSinkLike",
    "LinkError",
    "SetpointRefused",
]

#: called after a command: (command name, its fields, the pack's Ack or None, the link-level error or "")
CommandHook = Callable[[str, Mapping[str, object], Ack | None, str], None]


class LinkError(RuntimeError):
    """The pack could not be reached or refused a command; the message says why."""


class SetpointRefused(LinkError):
    """Lockstep: the setpoint a tick's ``advance`` carried was refused, so that advance did not
    happen either (the pack changed nothing); the link raises the refusal again from the next
    ``setpoint`` call, for the skill that sent it."""


@runtime_checkable
class PackLinkLike(Protocol):
    """The executive's connection to one actuation pack."""

    robot_id: str

    def latest(self) -> Telemetry | None:
        """The newest telemetry frame received (None before the first)."""
        ...

    def alive(self) -> bool:
        """True while the pack's liveliness token is present."""
        ...

    def setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> Ack:
        """Send position targets for the 24 spools (mm) and the drum feed (mm).

        Raises:
            LinkError: no pack listening, timeout, or a refused command.
        """
        ...

    def spindle(self, on: bool, rpm: float = 0.0) -> Ack:
        """Switch the spindle (rpm)."""
        ...

    def hold(self) -> Ack:
        """Hold the arm where it is; spindle off."""
        ...

    def capture(self, camera: str, timeout_s: float = 5.0) -> CameraFrame:
        """Capture one image from ``camera`` (blocking: call it off the tick)."""
        ...


@runtime_checkable
class TickLinkLike(PackLinkLike, Protocol):
    """What the executive's tick loop needs of any link, besides what the skills use."""

    def advance(self, dt_s: float) -> Ack | None:
        """Lockstep: advance the pack's time by ``dt_s`` and return when it has (never called otherwise).

        Raises:
            SetpointRefused: the setpoint the advance carried was refused (nothing happened).
            LinkError: the pack could not be reached or refused.
        """
        ...

    def maybe_heartbeat(self, period_s: float = 0.1) -> Ack | None:
        """Feed the pack's watchdog if ``period_s`` has passed since the last command that did."""
        ...

    def take_new_truth(self) -> Truth | None:
        """The simulator's newest truth frame if one came since the last call (a real pack sends none)."""
        ...

    def telemetry_lag(self, lockstep: bool) -> float | None:
        """How far the telemetry lags, s (None before the first frame): lockstep, the pack's time minus
        the newest frame's (sim s); otherwise the wall time since the newest frame arrived."""
        ...

    def telemetry_sim_lag(self) -> float | None:
        """The pack's newest time (acks and frames) minus the newest frame's time, s (None before one)."""
        ...


@runtime_checkable
class PipelinedLinkLike(TickLinkLike, Protocol):
    """A link that carries the tick's setpoint on the lockstep ``advance`` (one round trip per
    tick) and can send the advance before collecting its reply, so the pack steps while the
    executive records the tick (``docs/protocol.md`` §3); it reports every command it sends."""

    #: hold each setpoint for the next advance (the executive turns it on in lockstep)
    batch_setpoints: bool
    #: the refusal of a setpoint an advance carried, until the next ``setpoint`` call raises it
    setpoint_refusal: str | None
    #: wall time (``time.monotonic``) of the last command that failed at the link level
    last_failure_wall: float
    #: called after every command but successful clock plumbing (the executive journals them)
    on_command: CommandHook | None

    def advance_begin(self, dt_s: float) -> None:
        """Send the ``advance`` (with the held setpoint and a heartbeat) without waiting.

        Raises:
            LinkError: it could not be sent.
        """
        ...

    def advance_end(self) -> Ack:
        """Wait for the reply of the advance :meth:`advance_begin` sent.

        Raises:
            SetpointRefused: the setpoint it carried was refused (nothing happened).
            LinkError: none in flight, pack lost, no reply in time, refused.
        """
        ...


@runtime_checkable
class ClockLike(Protocol):
    """Mission time: the pack's simulated or real time, in seconds."""

    def now(self) -> float:
        """Current mission time, s."""
        ...

    @property
    def tick_period_s(self) -> float:
        """Period of the tick loop, s."""
        ...


@runtime_checkable
class EventSinkLike(Protocol):
    """Where skills report what they did (the recorder and the journal)."""

    def event(self, level: str, text: str) -> None:
        """A log line (level: debug, info, warn, error)."""
        ...

    def image(self, camera: str, frame: CameraFrame) -> None:
        """A captured camera image."""
        ...

    def points(self, name: str, points_mm: np.ndarray, *, static: bool = False) -> None:
        """A named 3-D polyline or point set in the base frame (a plan, a cutter path...)."""
        ...

    def scalar(self, name: str, value: float) -> None:
        """A named time series value at the current tick."""
        ...
