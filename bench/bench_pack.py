"""Benchmarks of the simulated pack (prints figures; asserts nothing).

1. Command -> Ack round trip between two processes on loopback, through a router process
   (the production topology): median and p99 of a ``heartbeat`` (targets <= 1 ms / <= 5 ms),
   against a baseline measured in the same run: a bare Zenoh echo queryable in its own
   process behind the same router.
2. Telemetry: a realtime pack publishes 500 Hz frames (26 motors, 48 tensions) for
   ``--seconds`` (default 60); the subscriber checks that no sequence number is missing and
   reports the rate, the inter-arrival jitter and the pack's CPU share.
3. Lockstep cost: CPU time of one 20 ms ``advance`` in process (motors + shape + frames),
   and the wall time of an ``advance`` round trip over Zenoh.
4. Large replies through the router with Zenoh's shared-memory transport off (onwing's
   configs) against on (zenoh's default), interleaved in the same run: the round trip of a
   13 kB reply (a truth frame's size) and of a 700 kB one (a stereo capture's).

Run: ``python bench/bench_pack.py [--seconds 60] [--round-trips 5000] [--only large]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from skills.pack import netconfig as nc  # noqa: E402
from skills.pack import protocol as P  # noqa: E402
from tests.support.packproc import PackClient, start_pack, start_router, stop_process, wait_alive  # noqa: E402
from tests.support.ports import free_port  # noqa: E402

ECHO = textwrap.dedent(
    """
    import sys, threading, signal, zenoh
    from skills.pack import netconfig as nc
    s = zenoh.open(nc.zenoh_config(nc.client_config([sys.argv[1]])))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    q = s.declare_queryable("onwing/@v1/echo/pack/cmd/heartbeat", lambda q: q.reply(q.key_expr, q.payload.to_bytes()), complete=True)
    t = s.liveliness().declare_token("onwing/@v1/echo/alive/pack")
    while not stop.wait(0.05):
        pass
    s.close()
    """
)


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100.0 * len(xs)))]


def _round_trips(session: zenoh.Session, key: str, payload_fn, n: int) -> list[float]:
    querier = session.declare_querier(key, timeout=2.0)
    out = []
    try:
        for i in range(n + 100):
            payload = payload_fn(i)
            t0 = time.perf_counter()
            replies = list(querier.get(payload=payload))
            dt = time.perf_counter() - t0
            if not replies or replies[0].ok is None:
                raise RuntimeError(f"no reply from {key}")
            if i >= 100:  # warm-up
                out.append(dt * 1e3)
    finally:
        querier.undeclare()
    return out


def bench_round_trip(port: int, n: int) -> None:
    ep = nc.loopback_endpoint(port)
    echo = subprocess.Popen([sys.executable, "-c", ECHO, ep], cwd=str(REPO))
    try:
        s = zenoh.open(nc.zenoh_config(nc.client_config([ep])))
        try:
            if not wait_alive(s, "echo", 10.0, echo):
                raise RuntimeError("echo process did not come up")
            base = _round_trips(s, "onwing/@v1/echo/pack/cmd/heartbeat", lambda i: b'{"type":"heartbeat","schema":1,"seq":%d}' % i, n)
        finally:
            s.close()
    finally:
        stop_process(echo)
    with start_pack(port, "bench1"), PackClient(port, "bench1") as c:
        pack = _round_trips(c.session, c.keys.pack_cmd("heartbeat"), lambda i: P.encode(P.Heartbeat(schema=1, seq=i)), n)
        adv = _round_trips(c.session, c.keys.pack_cmd("advance"), lambda i: P.encode(P.Advance(schema=1, seq=i, dt_s=0.02)), min(n, 2000))
    bm, bp = statistics.median(base), _pct(base, 99)
    pm, pp = statistics.median(pack), _pct(pack, 99)
    print(f"round trip, {n} queries, client -> router -> process -> router -> client (loopback):")
    print(f"  baseline zenoh echo      median {bm:.3f} ms   p99 {bp:.3f} ms")
    print(f"  pack heartbeat -> Ack    median {pm:.3f} ms   p99 {pp:.3f} ms   (targets <= 1 ms / <= 5 ms; {pm / bm:.2f}x baseline)")
    am = statistics.median(adv)
    print(
        f"  pack advance(20 ms) -> Ack  median {am:.3f} ms   p99 {_pct(adv, 99):.3f} ms   (lockstep: {20.0 / am:.0f}x faster than real time)"
    )


def bench_telemetry(port: int, seconds: float) -> None:
    with start_pack(port, "bench2", clock="realtime", extra_args=["--watchdog-ms", "0"]) as pack, PackClient(port, "bench2") as c:
        sub = c.session.declare_subscriber(c.keys.telemetry, zenoh.handlers.FifoChannel(1_000_000))
        proc = psutil.Process(pack.proc.pid)
        proc.cpu_percent(None)
        seqs: list[int] = []
        arrivals: list[float] = []
        t_end = time.monotonic() + seconds
        first_sim = last_sim = None
        try:
            while time.monotonic() < t_end:
                s = sub.handler.try_recv()
                if s is None:
                    time.sleep(0.0005)
                    continue
                t = P.decode_telemetry(s.payload.to_bytes())
                arrivals.append(time.monotonic())
                seqs.append(t.seq)
                if first_sim is None:
                    first_sim = t.sim_time_s
                last_sim = t.sim_time_s
            cpu = proc.cpu_percent(None)
        finally:
            sub.undeclare()
    missing = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
    span = arrivals[-1] - arrivals[0]
    gaps = [(b - a) * 1e3 for a, b in zip(arrivals, arrivals[1:])]
    print(f"telemetry, realtime pack, {seconds:g} s:")
    print(
        f"  {len(seqs)} frames, seq {seqs[0]}..{seqs[-1]}, missing {missing}; rate {(len(seqs) - 1) / span:.1f} Hz (target 500); "
        f"sim time {last_sim - first_sim:.3f} s over {span:.3f} s wall"
    )
    print(
        f"  inter-arrival median {statistics.median(gaps):.3f} ms, p99 {_pct(gaps, 99):.3f} ms, max {max(gaps):.2f} ms; pack CPU {cpu:.0f} %"
    )


BIG_ECHO = textwrap.dedent(
    """
    import sys, threading, signal, zenoh
    from skills.pack import netconfig as nc
    shm = {"transport": {"shared_memory": {"enabled": sys.argv[2] == "on"}}}
    s = zenoh.open(nc.zenoh_config(nc.client_config([sys.argv[1]], extra=shm)))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    blobs = {}
    def reply(q):
        n = int(q.payload.to_bytes())
        q.reply(q.key_expr, blobs.setdefault(n, bytes(n)))
    q = s.declare_queryable("onwing/@v1/big/pack/cmd/echo", reply, complete=True)
    t = s.liveliness().declare_token("onwing/@v1/big/alive/pack")
    while not stop.wait(0.05):
        pass
    s.close()
    """
)


def bench_large_replies(n: int = 300, repeats: int = 3) -> None:
    """Round trips of 13 kB and 700 kB replies, shared memory off (onwing) and on (zenoh's default)."""
    import tempfile

    sizes = {"13 kB (truth frame)": 13_000, "700 kB (stereo capture)": 700_000}
    res: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as td:
        on_file = Path(td) / "router-shm-on.json5"
        on_file.write_text(nc.to_json5(nc.merge(nc.router_config(), {"transport": {"shared_memory": {"enabled": True}}})))
        for _rep in range(repeats):
            for mode in ("off", "on"):
                port = free_port()
                extra = ["--config", str(on_file)] if mode == "on" else []
                with start_router(port, extra_args=extra):
                    ep = nc.loopback_endpoint(port)
                    echo = subprocess.Popen([sys.executable, "-c", BIG_ECHO, ep, mode], cwd=str(REPO))
                    try:
                        shm = {"transport": {"shared_memory": {"enabled": mode == "on"}}}
                        s = zenoh.open(nc.zenoh_config(nc.client_config([ep], extra=shm)))
                        try:
                            if not wait_alive(s, "big", 10.0, echo):
                                raise RuntimeError("echo process did not come up")
                            for label, size in sizes.items():
                                rt = _round_trips(s, "onwing/@v1/big/pack/cmd/echo", lambda i, size=size: str(size).encode(), n)
                                res.setdefault((label, mode), []).append(statistics.median(rt))
                        finally:
                            s.close()
                    finally:
                        stop_process(echo)
    print(f"large replies through the router, {n} queries x {repeats} interleaved runs (median of each run's median):")
    for label in sizes:
        off, on = statistics.median(res[(label, "off")]), statistics.median(res[(label, "on")])
        print(f"  {label:24s} shared memory off (onwing) {off:.3f} ms   on (zenoh default) {on:.3f} ms   off/on {off / on:.2f}")


def bench_advance_cpu(n: int = 500) -> None:
    """One 20 ms lockstep advance in process, the nominal arm (the controller's own models) against the
    as-built arm (hw_sim.arm_physics), interleaved in blocks so both see the same machine load."""
    import logging

    from hw_sim.as_built import draw
    from hw_sim.sim import PackSim
    from skills.models.arm import Arm
    from skills.models.insertion import spools_for

    logging.getLogger("hw_sim").setLevel(logging.ERROR)
    arm = Arm.default()
    sims = {"nominal": PackSim(arm, feed0_mm=700.0), "as-built 0": PackSim(arm, feed0_mm=700.0, as_built=draw(arm, 0))}
    # a tip section bending to and fro at 700 mm of feed, the feed creeping: the spools of that shape
    q = arm.zero_q()
    plan = []
    for i in range(n):
        q[-2, 0] = 0.3 * (i % 50) / 50
        feed = 700.0 + i * 0.01
        plan.append((spools_for(arm, q, feed).tolist(), feed))
    costs: dict[str, list[float]] = {k: [] for k in sims}
    for block in range(0, n, 50):
        for name, sim in sims.items():
            for i in range(block, min(n, block + 50)):
                sp, feed = plan[i]
                sim.handle("setpoint", P.encode(P.Setpoint(schema=1, seq=i, spools_mm=sp, drum_feed_mm=feed)))
                t0 = time.process_time()
                sim.advance(0.02)
                costs[name].append((time.process_time() - t0) * 1e3)
    print(f"lockstep advance of 20 ms in process ({n} advances each, 10 telemetry frames + 1 shape + 1 truth each):")
    for name, sim in sims.items():
        assert sim.state == "ok", (name, sim.faults)
        med = statistics.median(costs[name])
        shape_ms = sim.stats_shape_s / n * 1e3
        print(
            f"  {name:11s} CPU median {med:.3f} ms, p99 {_pct(costs[name], 99):.3f} ms (budget 2 ms); of which shape+truth {shape_ms:.3f} ms"
        )
    ratio = statistics.median(costs["as-built 0"]) / statistics.median(costs["nominal"])
    print(
        f"  as-built / nominal: {ratio:.2f}x; the demo's ~35,000 advances on the as-built arm: about "
        f"{statistics.median(costs['as-built 0']) * 35:.0f} s of pack CPU"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="telemetry run length (default 60)")
    ap.add_argument("--round-trips", type=int, default=5000, help="queries per round-trip measurement")
    ap.add_argument(
        "--only",
        choices=["large", "advance"],
        help="run only one part: large = the shared-memory comparison, advance = the lockstep advance's CPU",
    )
    args = ap.parse_args()
    if args.only == "large":
        bench_large_replies()
        return 0
    if args.only == "advance":
        bench_advance_cpu()
        return 0
    bench_advance_cpu()
    port = free_port()
    with start_router(port):
        bench_round_trip(port, args.round_trips)
        bench_telemetry(port, args.seconds)
    bench_large_replies()
    return 0


if __name__ == "__main__":
    sys.exit(main())
