"""The executive's heartbeat, in a process of its own: ``python -m executive.heartbeat``.

Off lockstep the pack's watchdog holds the arm when no command reached it for 200 ms. A
heartbeat sent from the executive's own process waits for that process's interpreter: its
global interpreter lock, held for long stretches by the recorder's shape estimates and the
tree's work, and its garbage collector. Measured at load 5-9 on this 2-core machine, a thread
there went 270-360 ms without running (``docs/safety.md``, "On time under load"). This process
has nothing else to do: it opens a Zenoh session of its own (the executive's config and
credentials), and sends one heartbeat every ``--period-s`` (real-time priority, express) without
waiting for the replies, at nice -10 where the process may.

It sends only while the executive's tick loop lives: the executive writes a byte to its stdin
every loop iteration (:class:`executive.packlink.PackLink` does, from ``maybe_heartbeat``); when
none came for ``--lease-s`` it stops sending (a hung tick loop: the pack then holds the arm), and
when stdin closes (the executive ended or died) it exits. It writes to stdout ``ready`` after its
first acknowledged heartbeat, ``fail <why>`` for a heartbeat that failed, and, at exit, ``stats
<json>`` (sent, failed, the gaps between sends: median, p99, worst, ms). Its heartbeats are
numbered from :data:`SEQ_BASE`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import sys
import threading
import time
from typing import Any

import zenoh

from skills.pack import netconfig
from skills.pack import protocol as P

__all__ = ["main"]

NICE = -10
#: this process numbers its heartbeats from here, so that the pack's ``last_cmd_seq`` tells them
#: from the executive's own commands (numbered from 1 by its link)
SEQ_BASE = 1_000_000_000


def _say(text: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


def _stats(gaps: list[float], sent: int, failed: int) -> dict[str, Any]:
    g = sorted(gaps)

    def q(f: float) -> float:
        return round(g[min(len(g) - 1, int(f * len(g)))] * 1e3, 2) if g else 0.0

    return {
        "sent": sent,
        "failed": failed,
        "gap_median_ms": q(0.5),
        "gap_p99_ms": q(0.99),
        "gap_worst_ms": round(g[-1] * 1e3, 2) if g else 0.0,
    }


def run(session: Any, robot_id: str, period_s: float, lease_s: float, timeout_s: float) -> dict[str, Any]:
    """Send heartbeats until stdin closes; the stats."""
    key = P.Keys(robot_id).pack_cmd("heartbeat")
    fd = sys.stdin.fileno()
    os.set_blocking(fd, False)
    seen = -1e9  # nothing sent before the tick loop's first byte (the executive may start this early)
    sent = failed = 0
    gaps: list[float] = []
    last: float | None = None
    ready = threading.Event()
    lock = threading.Lock()

    def on_reply(r: Any) -> None:
        nonlocal failed
        if r.ok is not None:
            try:
                ack = P.decode_ack(r.ok.payload.to_bytes())  # a heartbeat's Ack carries no telemetry
            except P.ProtocolError as exc:
                with lock:
                    failed += 1
                _say(f"fail heartbeat: {exc}")
                return
            if not ack.ok:
                with lock:
                    failed += 1
                _say(f"fail pack refused heartbeat: {ack.error}")
            elif not ready.is_set():
                ready.set()
                _say("ready")
            return
        err = r.err.payload.to_bytes().decode("utf-8", "replace") if r.err is not None else "?"
        with lock:
            failed += 1
        if err.strip().lower() == "timeout":
            _say(f"fail heartbeat: the pack did not answer within {timeout_s:g} s")
        else:
            _say(f"fail heartbeat: the pack replied with an error: {err}")

    nxt = time.monotonic()
    seq = SEQ_BASE
    while True:
        now = time.monotonic()
        wait = max(0.0, nxt - now)
        r, _w, _x = select.select([fd], [], [], wait)
        if r:
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                data = b"."
            if not data:
                break  # the executive closed the pipe (ended or died)
            seen = time.monotonic()
            continue
        now = time.monotonic()
        nxt = max(nxt + period_s, now)
        if now - seen > lease_s:
            last = None  # the tick loop stopped: no heartbeats, the pack's watchdog acts
            continue
        if last is not None:
            gaps.append(now - last)
            if len(gaps) > 200_000:
                del gaps[:100_000]
        last = now
        seq += 1
        body = P.encode(P.Heartbeat(schema=P.SCHEMA, seq=seq))
        try:
            session.get(
                key, zenoh.handlers.Callback(on_reply), payload=body, timeout=timeout_s, priority=zenoh.Priority.REAL_TIME, express=True
            )
            sent += 1
        except Exception as exc:  # noqa: BLE001 - zenoh errors are plain exceptions
            with lock:
                failed += 1
            _say(f"fail heartbeat: query failed: {exc}")
    with lock:
        return _stats(gaps, sent, failed)


def main(argv: list[str] | None = None) -> int:
    """Parse the options, open the session, send until stdin closes."""
    ap = argparse.ArgumentParser(prog="python -m executive.heartbeat", description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", required=True, metavar="ENDPOINT")
    ap.add_argument("--id", required=True, dest="robot_id")
    ap.add_argument("--zenoh-config", default=None, metavar="FILE")
    ap.add_argument("--period-s", type=float, default=0.05)
    ap.add_argument("--lease-s", type=float, default=1.0)
    ap.add_argument("--timeout-s", type=float, default=0.25)
    a = ap.parse_args(argv)
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, 0, NICE)
    try:
        conf = netconfig.zenoh_config(netconfig.client_config(a.connect), a.zenoh_config)
        session = zenoh.open(conf)
    except (ValueError, zenoh.ZError) as exc:
        _say(f"fail cannot open a Zenoh session: {netconfig.zenoh_error_text(exc)}")
        return 2
    try:
        stats = run(session, a.robot_id, a.period_s, a.lease_s, a.timeout_s)
    finally:
        session.close()
    _say("stats " + json.dumps(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
