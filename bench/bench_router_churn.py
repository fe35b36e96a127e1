"""Router memory under session churn: ``onwing router --malloc bounded`` against ``system``.

Each of ``--sessions`` client sessions does what one mission's executive does through the
router, in small: subscribes to the pack's telemetry, declares its liveliness token and its
command queryable, queries six camera-sized (300 kB) replies and receives 1800 telemetry
frames, then closes. The router's private memory (``RssAnon``) is sampled every tenth of the
run; the two allocator settings run one after the other in the same run (a fresh router each), the order
alternating with ``--repeat``. Also the median wall time of one session (the cost, if any, of
fewer arenas). Prints figures; asserts nothing.

Run: ``python bench/bench_router_churn.py [--sessions 100] [--repeat 1]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.support.packproc import open_client_session, status_mb, stop_process, wait_port  # noqa: E402
from tests.support.ports import free_port  # noqa: E402

FRAME = bytes(640 * 480)  # one camera frame's pixels
TELEMETRY = bytes(600)


def run(malloc: str, sessions: int) -> tuple[list[tuple[int, float]], float]:
    """(session count, router private MB) samples and the median session wall time (s)."""
    port = free_port()
    cmd = [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/127.0.0.1:{port}", "--quiet", "--malloc", malloc]
    proc = subprocess.Popen(cmd, cwd=str(REPO))
    samples: list[tuple[int, float]] = []
    walls: list[float] = []
    try:
        wait_port(port, 10.0, proc)
        pack = open_client_session(port)
        try:
            queryable = pack.declare_queryable("churn/pack/cam", lambda q: q.reply("churn/pack/cam", FRAME))
            telemetry = pack.declare_publisher("churn/pack/telemetry")
            time.sleep(0.3)
            samples.append((0, status_mb(proc.pid).get("private_mb", float("nan"))))
            for i in range(sessions):
                t0 = time.perf_counter()
                ex = open_client_session(port)
                try:
                    ex.declare_subscriber("churn/pack/telemetry", lambda s: None)
                    ex.liveliness().declare_token("churn/alive/exec")
                    ex.declare_queryable("churn/exec/cmd/**", lambda q: None)
                    for _ in range(6):
                        for _reply in ex.get("churn/pack/cam", timeout=5.0):
                            pass
                        for _ in range(300):
                            telemetry.put(TELEMETRY)
                finally:
                    ex.close()
                walls.append(time.perf_counter() - t0)
                if (i + 1) % max(1, sessions // 10) == 0:
                    time.sleep(0.3)  # let the router drop the session
                    samples.append((i + 1, status_mb(proc.pid).get("private_mb", float("nan"))))
            queryable.undeclare()
        finally:
            pack.close()
    finally:
        stop_process(proc)
    return samples, statistics.median(walls)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    if not sys.platform.startswith("linux"):
        print("bench_router_churn reads /proc: Linux only")
        return 0
    for r in range(args.repeat):
        order = ("system", "bounded") if r % 2 == 0 else ("bounded", "system")
        for malloc in order:
            samples, wall = run(malloc, args.sessions)
            tenth = next((mb for n, mb in samples if n >= max(1, args.sessions // 10)), samples[-1][1])
            start, last = samples[0][1], samples[-1][1]
            print(
                f"--malloc {malloc:7s}: private {start:5.2f} MB at start, {tenth:5.2f} after {args.sessions // 10} sessions, "
                f"{last:5.2f} after {args.sessions} (+{100 * (last / tenth - 1):.1f} % after the first tenth, "
                f"+{100 * (last / start - 1):.1f} % from the start); session median {1000 * wall:.0f} ms"
            )
            print("    " + "  ".join(f"{n}:{mb:.2f}" for n, mb in samples))
    return 0


if __name__ == "__main__":
    sys.exit(main())
