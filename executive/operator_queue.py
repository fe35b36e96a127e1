"""Operator commands from any thread, handed to the tick loop one at a time.

Pause, resume, step, abort and nudge come from the remote-control server's thread
(:mod:`executive.remote`), from a signal handler (Ctrl-C, SIGTERM) or from a test. They are put
in an :class:`OperatorQueue`; the tick loop takes them at the start of an iteration
(:meth:`OperatorQueue.drain`) and applies each, so the tree is only ever touched from the
loop's thread. A caller of :meth:`OperatorQueue.request` waits for the loop's verdict
(accepted, or the reason it was refused); :meth:`OperatorQueue.post` does not wait and is safe
in a signal handler (the queue is a :class:`queue.SimpleQueue`, whose ``put`` is reentrant).
What each command does is the tick loop's business (:class:`executive.runner.Executive`).
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["OperatorQueue", "OperatorRequest", "COMMANDS", "MAX_NUDGE_RAD", "nudge_problem"]

#: the commands an operator may give a running mission
COMMANDS = ("pause", "resume", "step", "abort", "nudge")

#: largest single nudge, rad (about 20 deg): bigger steps are refused
MAX_NUDGE_RAD = 0.35


@dataclass
class OperatorRequest:
    """One operator command and, once the tick loop has applied it, its verdict.

    Attributes:
        cmd: one of :data:`COMMANDS`.
        yaw_rad, pitch_rad: a nudge's angles, rad.
        operator: who gave it (``alice``, ``Ctrl-C``...; empty: "operator").
        done: set once the verdict is in.
        ok: the command was accepted.
        error: why it was refused.
    """

    cmd: str
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    operator: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    error: str = ""

    @property
    def who(self) -> str:
        """The operator's name for the journal and the log."""
        return self.operator or "operator"


def nudge_problem(yaw_rad: float, pitch_rad: float) -> str:
    """Why a nudge of (yaw, pitch) rad is refused whatever runs, or "" when it may go on."""
    if not (math.isfinite(yaw_rad) and math.isfinite(pitch_rad)):
        return "nudge angles must be finite"
    if abs(yaw_rad) > MAX_NUDGE_RAD or abs(pitch_rad) > MAX_NUDGE_RAD:
        return (
            f"nudge of ({math.degrees(yaw_rad):.1f}, {math.degrees(pitch_rad):.1f}) deg exceeds "
            f"{math.degrees(MAX_NUDGE_RAD):.0f} deg per axis"
        )
    if yaw_rad == 0.0 and pitch_rad == 0.0:
        return "nudge needs a non-zero --yaw-deg or --pitch-deg"
    return ""


class OperatorQueue:
    """Operator commands waiting for the tick loop (see the module docstring)."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[OperatorRequest] = queue.SimpleQueue()
        self._interrupts = 0

    def request(
        self, cmd: str, *, yaw_rad: float = 0.0, pitch_rad: float = 0.0, operator: str = "", wait_s: float = 2.0
    ) -> tuple[bool, str]:
        """Queue a command and wait (up to ``wait_s``) for the loop to apply it.

        Returns:
            (accepted, error): error says why the command was refused, or that nobody applied it in time.
        """
        if cmd not in COMMANDS:
            return False, f"unknown command {cmd!r}: use one of {', '.join(COMMANDS)}"
        req = self.post(cmd, yaw_rad=yaw_rad, pitch_rad=pitch_rad, operator=operator)
        if not req.done.wait(wait_s):
            return False, f"{cmd}: the executive did not handle the command within {wait_s:g} s"
        return req.ok, req.error

    def post(self, cmd: str, *, yaw_rad: float = 0.0, pitch_rad: float = 0.0, operator: str = "") -> OperatorRequest:
        """Queue a command without waiting (safe in a signal handler); its verdict lands in the
        returned request once the loop has applied it."""
        req = OperatorRequest(cmd, float(yaw_rad), float(pitch_rad), operator)
        self._q.put(req)
        return req

    def interrupt(self) -> OperatorRequest:
        """Ctrl-C: the first pauses, the next (until :meth:`clear_interrupts`) aborts."""
        self._interrupts += 1
        return self.post("pause" if self._interrupts == 1 else "abort", operator="Ctrl-C")

    def clear_interrupts(self) -> None:
        """The mission resumed: the next Ctrl-C pauses again."""
        self._interrupts = 0

    def drain(self, apply: Callable[[OperatorRequest], tuple[bool, str]], stop: Callable[[], bool]) -> int:
        """Apply the waiting commands in the order given, until none is left or ``stop()`` is true.

        ``apply(request)`` does the command and returns (accepted, error); the verdict is then
        set on the request and its waiter woken. Commands left when ``stop()`` turns true stay
        queued (nobody answers them: their waiters time out). Returns how many were applied.
        """
        n = 0
        while not stop():
            try:
                req = self._q.get_nowait()
            except queue.Empty:
                break
            req.ok, req.error = apply(req)
            req.done.set()
            n += 1
        return n
