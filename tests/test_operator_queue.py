"""The operator queue: commands from any thread, applied in order by the loop, with a verdict for the waiter."""

from __future__ import annotations

import math
import signal
import threading
import time

import pytest

from executive.operator_queue import MAX_NUDGE_RAD, OperatorQueue, OperatorRequest, nudge_problem


def _loop(q: OperatorQueue, seen: list[OperatorRequest], stop: threading.Event, verdict: tuple[bool, str] = (True, "")) -> None:
    """A stand-in tick loop: drains every 5 ms until told to stop."""

    def apply(req: OperatorRequest) -> tuple[bool, str]:
        seen.append(req)
        return verdict

    while not stop.is_set():
        q.drain(apply, stop.is_set)
        time.sleep(0.005)


def test_request_waits_for_the_loops_verdict() -> None:
    q = OperatorQueue()
    seen: list[OperatorRequest] = []
    stop = threading.Event()
    t = threading.Thread(target=_loop, args=(q, seen, stop, (False, "not paused")), daemon=True)
    t.start()
    try:
        assert q.request("resume", operator="alice", wait_s=5.0) == (False, "not paused")
    finally:
        stop.set()
        t.join(5)
    assert [(r.cmd, r.who) for r in seen] == [("resume", "alice")]


def test_request_without_a_loop_times_out_and_unknown_commands_are_not_queued() -> None:
    q = OperatorQueue()
    t0 = time.monotonic()
    ok, err = q.request("pause", wait_s=0.1)
    assert not ok and err == "pause: the executive did not handle the command within 0.1 s"
    took = time.monotonic() - t0
    assert took < 2.0, f"the 0.1 s wait ended after {took:.2f} s: the bound is 2 s (0.1 s and margin for a loaded machine)"
    assert q.request("bogus") == (False, "unknown command 'bogus': use one of pause, resume, step, abort, nudge")
    applied: list[str] = []
    assert q.drain(lambda r: (applied.append(r.cmd), (True, ""))[1], lambda: False) == 1
    assert applied == ["pause"], "the timed-out pause is still applied (late); 'bogus' never reached the loop"


def test_drain_applies_in_order_sets_verdicts_and_stops_when_told() -> None:
    q = OperatorQueue()
    reqs = [q.post(c, operator="bob") for c in ("pause", "step", "abort", "resume")]
    assert not any(r.done.is_set() for r in reqs)
    order: list[str] = []

    def apply(r: OperatorRequest) -> tuple[bool, str]:
        order.append(r.cmd)
        return (r.cmd != "step", "" if r.cmd != "step" else "refused")

    n = q.drain(apply, lambda: "abort" in order)  # the run ended on the abort: the rest waits
    assert n == 3 and order == ["pause", "step", "abort"]
    assert [(r.ok, r.error, r.done.is_set()) for r in reqs[:3]] == [(True, "", True), (False, "refused", True), (True, "", True)]
    assert not reqs[3].done.is_set(), "a command left when the loop stopped gets no verdict"
    assert q.drain(apply, lambda: False) == 1 and order[-1] == "resume"


def test_nudge_angles_travel_with_the_request() -> None:
    q = OperatorQueue()
    r = q.post("nudge", yaw_rad=0.1, pitch_rad=-0.05)
    got: list[tuple[float, float]] = []
    q.drain(lambda x: (got.append((x.yaw_rad, x.pitch_rad)), (True, ""))[1], lambda: False)
    assert got == [(0.1, -0.05)] and r.ok and r.done.is_set()


def test_ctrl_c_pauses_then_aborts_until_resumed() -> None:
    q = OperatorQueue()
    cmds: list[tuple[str, str]] = []

    def take() -> None:
        q.drain(lambda r: (cmds.append((r.cmd, r.who)), (True, ""))[1], lambda: False)

    q.interrupt()
    take()
    q.interrupt()
    take()
    q.clear_interrupts()
    q.interrupt()
    take()
    assert cmds == [("pause", "Ctrl-C"), ("abort", "Ctrl-C"), ("pause", "Ctrl-C")]


@pytest.mark.skipif(not hasattr(signal, "SIGUSR1"), reason="needs SIGUSR1")
def test_post_from_a_signal_handler_while_the_loop_drains() -> None:
    q = OperatorQueue()
    old = signal.signal(signal.SIGUSR1, lambda *_: q.post("abort", operator="SIGUSR1"))
    try:
        applied: list[str] = []

        def apply(r: OperatorRequest) -> tuple[bool, str]:
            applied.append(r.cmd)
            if r.cmd == "pause":
                signal.raise_signal(signal.SIGUSR1)  # the handler runs here, inside drain, on this thread
            return True, ""

        q.post("pause")
        q.drain(apply, lambda: False)
    finally:
        signal.signal(signal.SIGUSR1, old)
    assert applied == ["pause", "abort"], "the command posted by the handler is applied in the same drain"


def test_nudge_problem_names_what_is_wrong() -> None:
    assert nudge_problem(0.1, -0.1) == ""
    assert nudge_problem(math.nan, 0.0) == "nudge angles must be finite"
    assert nudge_problem(0.0, math.inf) == "nudge angles must be finite"
    assert nudge_problem(0.0, 0.0) == "nudge needs a non-zero --yaw-deg or --pitch-deg"
    assert nudge_problem(MAX_NUDGE_RAD, 0.0) == ""
    assert nudge_problem(0.0, -(MAX_NUDGE_RAD + 0.01)) == "nudge of (0.0, -20.6) deg exceeds 20 deg per axis"
