"""A fleet on a mesh of two routers: command -> ack round trip and telemetry loss with N robots.

Router A and router B (``onwing router --connect`` A); N realtime packs (``python -m hw_sim
--clock realtime``, 500 Hz telemetry each) are clients of A; the measuring client is a client of
B, so every message crosses the router link. For each N (default 1, 4, 8), for ``--seconds``:

- it subscribes to every pack's telemetry and counts the frames and the sequence gaps (frames
  published and never received: the loss), and the frame rate received per pack;
- it sends heartbeats (the command an executive sends most) to the packs in turn, one at a
  time, each waiting for its ack: the round trip's median, p99 and worst.

Also, with ``--missions 4``: four lockstep missions at once (``onwing run --connect``, four
packs, two on each router, each executive on the other router from its pack), their outcome,
wall time and navigation figures against the same mission run alone.

    python bench/bench_fleet.py                        # 1, 4, 8 robots, 20 s each
    python bench/bench_fleet.py --robots 1 4 8 --seconds 30 --missions 4

Not a test. The load average during each step is printed (the machine is shared).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from executive.embedded import free_port, stop_process  # noqa: E402
from skills.pack import netconfig  # noqa: E402
from skills.pack import protocol as P  # noqa: E402

ENV = dict(os.environ, PYTHONPATH=str(REPO))


@contextlib.contextmanager
def _procs() -> Iterator[list[subprocess.Popen[bytes]]]:
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield procs
    finally:
        for p in reversed(procs):
            stop_process(p)


def _router(procs: list[Any], port: int, connect: int | None = None) -> None:
    cmd = [sys.executable, "-m", "executive.cli", "router", "--quiet", "--listen", f"tcp/127.0.0.1:{port}"]
    if connect is not None:
        cmd += ["--connect", f"tcp/127.0.0.1:{connect}"]
    procs.append(subprocess.Popen(cmd, cwd=str(REPO), env=ENV))


def _pack(procs: list[Any], port: int, rid: str, clock: str, log: Path) -> None:
    cmd = [sys.executable, "-m", "hw_sim", "--id", rid, "--connect", f"tcp/127.0.0.1:{port}", "--clock", clock]
    if clock == "lockstep":
        cmd += ["--telemetry-hz", "25"]
    procs.append(subprocess.Popen(cmd, cwd=str(REPO), env=ENV, stdout=log.open("wb"), stderr=subprocess.STDOUT))


def _session(port: int, timeout_s: float = 60.0) -> zenoh.Session:
    """A client session of the router on ``port``, waiting for the router to come up (a loaded machine)."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(netconfig.zenoh_config(netconfig.client_config([netconfig.loopback_endpoint(port)])))
        except zenoh.ZError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)


def _wait_alive(s: zenoh.Session, rids: list[str], timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        up = {str(r.ok.key_expr).split("/")[2] for r in s.liveliness().get("onwing/@v1/*/alive/pack", timeout=1.0) if r.ok}
        if set(rids) <= up:
            return
        time.sleep(0.5)
    raise SystemExit(f"packs did not come up within {timeout_s:g} s")


def step(n: int, seconds: float, tmp: Path) -> dict[str, Any]:
    """N realtime packs behind router A, measured from a client of router B."""
    pa, pb = free_port(), free_port()
    rids = [f"f{i}" for i in range(n)]
    with _procs() as procs:
        _router(procs, pa)
        time.sleep(0.5)
        _router(procs, pb, pa)
        for rid in rids:
            _pack(procs, pa, rid, "realtime", tmp / f"{rid}.log")
        with contextlib.closing(_session(pb)) as s:
            _wait_alive(s, rids, 120.0)
            counts: dict[str, list[int]] = {rid: [0, 0, -1] for rid in rids}  # frames, gaps, last seq
            lock = threading.Lock()

            def on_tel(rid: str) -> Any:
                def cb(sample: zenoh.Sample) -> None:
                    t = P.decode_telemetry(sample.payload.to_bytes())
                    with lock:
                        c = counts[rid]
                        if c[2] >= 0 and t.seq > c[2] + 1:
                            c[1] += t.seq - c[2] - 1
                        c[0] += 1
                        c[2] = t.seq

                return cb

            subs = [s.declare_subscriber(P.Keys(rid).telemetry, on_tel(rid)) for rid in rids]
            time.sleep(2.0)  # settle
            with lock:
                for c in counts.values():
                    c[0] = c[1] = 0
            rtts: list[float] = []
            loads: list[float] = []
            t0 = time.monotonic()
            seq = 0
            while time.monotonic() - t0 < seconds:
                for rid in rids:
                    seq += 1
                    body = P.encode(P.Heartbeat(schema=P.SCHEMA, seq=seq))
                    t1 = time.perf_counter()
                    replies = list(s.get(P.Keys(rid).pack_cmd("heartbeat"), payload=body, timeout=2.0))
                    rtt = time.perf_counter() - t1
                    if replies and replies[0].ok is not None:
                        rtts.append(rtt)
                    time.sleep(0.01)
                if len(rtts) % 50 == 0:
                    loads.append(os.getloadavg()[0])
            elapsed = time.monotonic() - t0
            with lock:
                frames = sum(c[0] for c in counts.values())
                gaps = sum(c[1] for c in counts.values())
            for sub in subs:
                sub.undeclare()
    rtts.sort()
    return {
        "robots": n,
        "rtt_median_ms": round(statistics.median(rtts) * 1e3, 3),
        "rtt_p99_ms": round(rtts[min(len(rtts) - 1, int(0.99 * len(rtts)))] * 1e3, 3),
        "rtt_worst_ms": round(rtts[-1] * 1e3, 3),
        "commands": len(rtts),
        "frames": frames,
        "lost": gaps,
        "loss_pct": round(100.0 * gaps / max(frames + gaps, 1), 4),
        "frames_per_s_per_pack": round(frames / elapsed / n, 1),
        "load": round(statistics.median(loads or [os.getloadavg()[0]]), 1),
    }


MISSION = """mission: {name}
robot: {robot}
pack: {{robot_id: {rid}}}
tick_hz: 25
tree:
  sequence:
    children:
      - uncoil: {{feed_mm: 20.0}}
      - tip_follow: {{path_file: {path}, drift_limit_mm: 10.0}}
      - hold: {{duration_s: 0.5}}
"""

PATH = """name: fleet_arc
description: the first arc and line of the Trent path (bench/bench_fleet.py)
segments:
  - arc: {angle_deg: 19, length_mm: 132, toward: [0, 0, 1]}
  - line: {length_mm: 60}
"""


def missions(k: int, tmp: Path) -> dict[str, Any]:
    """One mission alone, then k at once (k packs, on two routers); outcome, wall, navigation."""
    pa, pb = free_port(), free_port()
    (tmp / "fleet_arc.yaml").write_text(PATH)
    robot = REPO / "missions" / "robots" / "slender_25dof.yaml"
    rids = [f"m{i}" for i in range(k)]
    solo = "solo"  # the mission alone runs on a pack of its own (it leaves its arm out)
    with _procs() as procs:
        _router(procs, pa)
        time.sleep(0.5)
        _router(procs, pb, pa)
        for i, rid in enumerate([*rids, solo]):
            _pack(procs, pa if i % 2 == 0 else pb, rid, "lockstep", tmp / f"{rid}.log")
        with contextlib.closing(_session(pa)) as s:
            _wait_alive(s, [*rids, solo], 120.0)

        def start(rid: str, tag: str) -> tuple[subprocess.Popen[str], float]:
            i = [*rids, solo].index(rid)
            m = tmp / f"{tag}_{rid}.yaml"
            m.write_text(MISSION.format(name=f"{tag}_{rid}", robot=robot, rid=rid, path=tmp / "fleet_arc.yaml"))
            port = pb if i % 2 == 0 else pa  # the executive on the other router from its pack
            cmd = [sys.executable, "-m", "executive.cli", "run", str(m), "--headless", "--out", str(tmp / tag)]
            cmd += ["--connect", f"tcp/127.0.0.1:{port}", "--id", rid]
            return subprocess.Popen(
                cmd, cwd=str(REPO), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            ), time.monotonic()

        def result(p: subprocess.Popen[str], t0: float) -> dict[str, Any]:
            out, err = p.communicate(timeout=3600)
            nav = next((ln.split(None, 1)[1] for ln in out.splitlines() if ln.strip().startswith("navigation")), "")
            outcome = next((ln.split(None, 1)[1] for ln in out.splitlines() if ln.startswith("outcome")), err[-300:])
            return {"outcome": outcome, "wall_s": round(time.monotonic() - t0, 1), "navigation": nav}

        alone = result(*start(solo, "alone"))
        loads: list[float] = []
        started = [start(rid, "together") for rid in rids]
        done: list[dict[str, Any]] = []
        for p, t0 in started:
            while p.poll() is None:
                loads.append(os.getloadavg()[0])
                time.sleep(2.0)
            done.append(result(p, t0))
    return {"alone": alone, "together": done, "same_navigation": all(d["navigation"] == alone["navigation"] for d in done), "load": loads}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--missions", type=int, default=0, help="also run this many lockstep missions at once (e.g. 4)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="fleet-"))
    out: dict[str, Any] = {"steps": []}
    for n in args.robots:
        r = step(n, args.seconds, tmp)
        out["steps"].append(r)
        if not args.json:
            print(
                f"{n} robot(s), load {r['load']}: heartbeat round trip across the mesh median {r['rtt_median_ms']} ms, "
                f"p99 {r['rtt_p99_ms']} ms, worst {r['rtt_worst_ms']} ms ({r['commands']} commands); telemetry "
                f"{r['frames']} frames, {r['lost']} lost ({r['loss_pct']} %), {r['frames_per_s_per_pack']} frames/s a pack",
                flush=True,
            )
    if args.missions:
        m = missions(args.missions, tmp)
        out["missions"] = m
        if not args.json:
            print(f"alone: {m['alone']}")
            for i, d in enumerate(m["together"]):
                print(f"together {i}: {d}")
            loads = sorted(m["load"])
            print(f"same navigation figures as alone: {m['same_navigation']}; load median {loads[len(loads) // 2] if loads else 0:.1f}")
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
