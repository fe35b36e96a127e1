"""What skills may use of the world outside the tree: the pack link, the clock, the event sink.

Skills receive these objects through py_trees' ``setup(**kwargs)`` (keys ``link``, ``clock``,
``events``, ``arm``, ``world``, ``executor``) and never import the executive or the
simulator. These Protocols say what the objects provide; the executive's ``PackLink``,
``MissionClock`` and recorder implement them, and tests may pass fakes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from skills.pack.protocol import Ack, CameraFrame, Telemetry

__all__ = ["PackLinkLike", "ClockLike", "EventSinkLike", "LinkError", "SetpointRefused"]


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
