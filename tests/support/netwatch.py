"""A pack's observer for the network-cut tests, run as a process inside a namespace.

``python -m tests.support.netwatch watch --connect EP --id ID --out FILE`` writes one JSON line
per telemetry frame of pack ID (wall time, seq, pack time, state, spindle, watchdog, last
command, feed, spools) and per liveliness change of its tokens, flushed as they come, until
SIGTERM. ``python -m tests.support.netwatch send --connect EP --id ID COMMAND [JSON]`` sends
one pack command and prints its Ack as JSON (exit 1 without a reply). The tests run these in
the router's namespace, where the pack is reachable while the link under test is cut.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from skills.pack import netconfig
from skills.pack import protocol as P

_CMDS: dict[str, type] = {
    "setpoint": P.Setpoint,
    "spindle": P.Spindle,
    "hold": P.Hold,
    "estop": P.EStop,
    "reset": P.Reset,
    "heartbeat": P.Heartbeat,
    "state": P.StateQuery,
    "fault": P.FaultInject,
}


def _session(endpoint: str) -> zenoh.Session:
    return zenoh.open(netconfig.zenoh_config(netconfig.client_config([endpoint])))


def watch(endpoint: str, robot_id: str, out: Path) -> int:
    """Record the pack's frames and tokens until SIGTERM."""
    keys = P.Keys(robot_id)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    f = out.open("a", encoding="utf-8")
    lock = threading.Lock()

    def line(rec: dict[str, Any]) -> None:
        with lock:
            f.write(json.dumps(rec) + "\n")
            f.flush()

    def on_tel(sample: zenoh.Sample) -> None:
        try:
            t = msgspec.msgpack.decode(sample.payload.to_bytes(), type=P.Telemetry)
        except msgspec.DecodeError:
            return
        line(
            {
                "kind": "tel",
                "wall": time.time(),
                "seq": t.seq,
                "t": t.sim_time_s,
                "state": t.state,
                "spindle_on": t.spindle_on,
                "rpm": t.spindle_rpm,
                "watchdog_ok": t.watchdog_ok,
                "last_cmd_seq": t.last_cmd_seq,
                "feed": t.drum_feed_mm,
                "spools": t.spool_pos_mm,
            }
        )

    def on_alive(sample: zenoh.Sample) -> None:
        line({"kind": "alive", "wall": time.time(), "key": str(sample.key_expr), "put": sample.kind == zenoh.SampleKind.PUT})

    s = _session(endpoint)
    try:
        subs = [
            s.declare_subscriber(keys.telemetry, on_tel),
            s.liveliness().declare_subscriber(f"{keys.root}/alive/**", on_alive, history=True),
        ]
        line({"kind": "start", "wall": time.time()})
        print("watching", flush=True)
        while not stop.wait(0.1):
            pass
        for sub in subs:
            sub.undeclare()
    finally:
        s.close()
        f.close()
    return 0


def send(endpoint: str, robot_id: str, command: str, fields: dict[str, Any], timeout_s: float) -> int:
    """Send one command; print its Ack (JSON)."""
    keys = P.Keys(robot_id)
    msg = _CMDS[command](schema=P.SCHEMA, seq=int(time.time() * 1000) % 2**31, **fields)
    key = keys.fault if command == "fault" else keys.pack_cmd(command)
    with _session(endpoint) as s:
        replies = [r for r in s.get(key, payload=P.encode(msg), timeout=timeout_s) if r.ok is not None]
    if not replies:
        print(json.dumps({"error": f"no reply from {key}"}))
        return 1
    print(replies[0].ok.payload.to_bytes().decode())
    return 0


def main(argv: list[str] | None = None) -> int:
    """The two subcommands (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m tests.support.netwatch")
    sub = ap.add_subparsers(dest="what", required=True)
    w = sub.add_parser("watch")
    w.add_argument("--connect", required=True)
    w.add_argument("--id", required=True)
    w.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("send")
    c.add_argument("--connect", required=True)
    c.add_argument("--id", required=True)
    c.add_argument("--timeout", type=float, default=5.0)
    c.add_argument("command", choices=sorted(_CMDS))
    c.add_argument("fields", nargs="?", default="{}")
    a = ap.parse_args(argv)
    if a.what == "watch":
        return watch(a.connect, a.id, a.out)
    return send(a.connect, a.id, a.command, json.loads(a.fields), a.timeout)


if __name__ == "__main__":
    sys.exit(main())
