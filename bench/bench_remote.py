"""How long one ``onwing remote`` command takes, start-up included, against a running executive.

A router and a lockstep simulated pack run as subprocesses; an executive ticks a mission that
never ends in this process and serves remote control. Each round runs, one after the other
(the order rotating, so load falls on each alike):

- ``python -c pass``: the interpreter's start-up alone (the baseline);
- ``python -m executive.cli --version``: the CLI's start-up;
- ``python -m executive.cli remote --connect ... status`` and ``... pause`` / ``... resume``:
  a command from start to exit.

Prints the median and the 90th percentile of each, and the ratio of each median to the
baseline's (the load on a shared machine moves them all; the ratio less so). The target is a
command within 0.5 s on this machine. Asserts nothing.

``--compare TREE`` times the same status command from another source tree too (e.g. the main
checkout before this work), in the same rounds.

Run: ``python bench/bench_remote.py [--rounds 15] [--compare /path/to/other/checkout]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.support.missions import register_test_skills  # noqa: E402
from tests.support.remote import running, wait_for  # noqa: E402


def _time(cmd: list[str], tree: Path = REPO) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=str(tree), env=env, timeout=60)
    took = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}: {p.stderr.strip()}")
    return took


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument(
        "--compare",
        type=Path,
        default=None,
        metavar="TREE",
        help="also time `remote status` from another source tree (e.g. main's checkout)",
    )
    a = ap.parse_args()
    register_test_skills()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp, running(Path(tmp), "sequence: {children: [{t_forever: {}}]}") as r:
        assert wait_for(lambda: r["ex"].tick_count > 2), "the executive did not start ticking"
        ep = f"tcp/127.0.0.1:{r['port']}"
        cases = {
            "python -c pass (baseline)": [py, "-c", "pass"],
            "onwing --version": [py, "-m", "executive.cli", "--version"],
            "onwing remote status": [py, "-m", "executive.cli", "remote", "--connect", ep, "status"],
            "onwing remote pause": [py, "-m", "executive.cli", "remote", "--connect", ep, "pause"],
            "onwing remote resume": [py, "-m", "executive.cli", "remote", "--connect", ep, "resume"],
        }
        trees = {n: REPO for n in cases}
        if a.compare is not None:
            cases[f"remote status from {a.compare}"] = cases["onwing remote status"]
            trees[f"remote status from {a.compare}"] = a.compare.resolve()
        names = list(cases)
        times: dict[str, list[float]] = {n: [] for n in names}
        for i in range(a.rounds):
            order = names[i % len(names) :] + names[: i % len(names)]
            # pause before resume within a round, whatever the rotation
            order = [n for n in order if n != "onwing remote resume"] + ["onwing remote resume"]
            for n in order:
                times[n].append(_time(cases[n], trees[n]))
        load = os.getloadavg()
    base = statistics.median(times[names[0]])
    print(f"{time.strftime('%Y-%m-%d %H:%M')} UTC, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}, {a.rounds} rounds")
    for n in names:
        ts = sorted(times[n])
        med = statistics.median(ts)
        p90 = ts[min(len(ts) - 1, int(0.9 * len(ts)))]
        print(f"  {n:<36} median {med * 1e3:6.0f} ms   p90 {p90 * 1e3:6.0f} ms   ratio {med / base:4.2f}")


if __name__ == "__main__":
    main()
