"""The first ``onwing run`` of the demo on an empty compiled-code cache: how soon it ticks, what it costs.

Run: ``python bench/bench_first_run.py [--ticks 1500] [--full] [--mission FILE]``. It runs
``onwing run MISSION --headless`` twice in fresh processes against a new, empty
``$ONWING_CACHE`` (a temporary folder: nothing is shared with ``~/.cache/onwing``):

1. the first run: every CasADi function is missing from the cache, so the solvers start on
   CasADi's virtual machine while their C compiles in the background;
2. after the compiles that run started have all landed, the same command again (a warm cache).

For each it prints the time from the command to its first tick (the journal's first record of
tick 1), the wall time of the first ``--ticks`` ticks (the ticking cost of the virtual machine
against the compiled code), the outcome, and for the first run when its last compile landed,
how many functions compiled and their total compile time. ``--full`` runs the whole mission
each time instead of ``--ticks`` ticks (the first run then also gives the whole first-run wall
time). The load average is printed before and after: on a shared machine the wall times are
upper bounds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "ipc_stage1_inspect_and_blend.yaml"


def _load() -> str:
    try:
        return " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "?"


def _first_tick(out: Path) -> bool:
    """True once a journal under ``out`` has a record of tick 1."""
    for j in out.rglob("*.jsonl"):
        try:
            with j.open(encoding="utf-8") as fh:
                for line in fh:
                    if '"tick":1,' in line:
                        return True
        except OSError:
            continue
    return False


def _ticks_done(out: Path) -> tuple[int, float]:
    """The last tick and mission time a journal under ``out`` records."""
    tick, sim = 0, 0.0
    for j in out.rglob("*.jsonl"):
        for line in j.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            tick, sim = max(tick, int(rec.get("tick", 0))), max(sim, float(rec.get("sim_time_s", 0.0)))
    return tick, sim


def run_once(mission: Path, cache: Path, out: Path, ticks: int | None, label: str) -> dict[str, float | str]:
    """One ``onwing run``; returns its timings."""
    env = dict(os.environ, ONWING_CACHE=str(cache), PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("ONWING_COMPILE", None)
    cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--headless", "--out", str(out)]
    if ticks is not None:
        cmd += ["--max-ticks", str(ticks)]
    log = out.with_suffix(".stderr.txt")
    t0 = time.monotonic()
    first = None
    silent_max, last_size, last_change = 0.0, 0, t0
    silent_at = 0.0  # when the longest silence began, s after the command
    with log.open("w") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
        while proc.poll() is None:
            time.sleep(0.1)
            now = time.monotonic()
            size = log.stat().st_size
            if size != last_size:
                if now - last_change > silent_max:
                    silent_max, silent_at = now - last_change, last_change - t0
                last_size, last_change = size, now
            if first is None and _first_tick(out):
                first = now - t0
        stdout = proc.stdout.read() if proc.stdout is not None else ""
    total = time.monotonic() - t0
    if time.monotonic() - last_change > silent_max:
        silent_max, silent_at = time.monotonic() - last_change, last_change - t0
    tick, sim = _ticks_done(out)
    outcome = next((ln.split()[1] for ln in stdout.splitlines() if ln.startswith("outcome")), f"exit {proc.returncode}")
    res: dict[str, float | str] = {
        "first_tick_s": first if first is not None else float("nan"),
        "total_s": total,
        "ticking_s": total - (first or total),
        "ticks": tick,
        "sim_s": sim,
        "outcome": outcome,
        "longest_silence_s": silent_max,
        "longest_silence_at_s": silent_at,
    }
    print(
        f"{label}: first tick {res['first_tick_s']:.1f} s after the command; {tick} ticks ({sim:.0f} s of mission time) "
        f"in {res['ticking_s']:.1f} s, {1e3 * float(res['ticking_s']) / max(tick, 1):.2f} ms a tick; whole command {total:.1f} s; "
        f"{outcome}; longest silence on stderr {silent_max:.1f} s, from {silent_at:.1f} s after the command (log {log})",
        flush=True,
    )
    return res


def wait_compiles(cache: Path, timeout_s: float = 3600.0) -> tuple[float, int]:
    """Wait for the compiles still running in ``cache`` (started by the first run); (wall waited, libraries)."""
    t0 = time.monotonic()
    builds = cache / ".build"
    while builds.is_dir() and any(builds.iterdir()) and time.monotonic() - t0 < timeout_s:
        time.sleep(0.5)
    return time.monotonic() - t0, len(list(cache.glob("*.so")))


def _stop_compiles(cache: Path) -> None:
    """End the compiles the first run left running in ``cache`` (it is about to be removed)."""
    import psutil

    procs = []
    for p in psutil.process_iter(["cmdline"]):
        if any(str(cache) in a for a in p.info["cmdline"] or []):
            with contextlib.suppress(psutil.Error):
                p.terminate()
                procs.append(p)
    psutil.wait_procs(procs, timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", type=Path, default=DEMO)
    ap.add_argument("--ticks", type=int, default=1500, help="ticks of each run (default 1500: a minute of mission time at 25 Hz)")
    ap.add_argument("--full", action="store_true", help="run the whole mission each time")
    ap.add_argument("--cold-only", action="store_true", help="only the first run (no wait for its compiles, no second run)")
    args = ap.parse_args()
    ticks = None if args.full else args.ticks
    print(f"load average before: {_load()} ({os.cpu_count()} cores)", flush=True)
    with tempfile.TemporaryDirectory(prefix="onwing-first-run-") as d:
        cache, tmp = Path(d) / "cache", Path(d)
        cache.mkdir()
        t0 = time.monotonic()
        cold = run_once(args.mission, cache, tmp / "cold", ticks, "first run (empty cache)")
        if args.cold_only:
            _stop_compiles(cache)
            print(f"load average after: {_load()}", flush=True)
            return
        waited, n_libs = wait_compiles(cache)
        landed = time.monotonic() - t0
        mtimes = sorted(p.stat().st_mtime for p in cache.glob("*.so"))
        print(
            f"  its compiles: {n_libs} libraries, the last landed {landed:.0f} s after the command "
            f"({waited:.0f} s after the run ended); first to last library {mtimes[-1] - mtimes[0]:.0f} s"
            if mtimes
            else "  no library compiled (no C compiler?)",
            flush=True,
        )
        warm = run_once(args.mission, cache, tmp / "warm", ticks, "second run (warm cache)")
        new = len(list(cache.glob("*.so"))) - n_libs
        if new:
            print(f"  the second run compiled {new} more libraries (functions the first run did not reach)", flush=True)
        r = float(cold["ticking_s"]) / max(float(warm["ticking_s"]), 1e-9) * float(warm["ticks"]) / max(float(cold["ticks"]), 1)
        print(f"ticking cost of the first run against the warm one, per tick: {r:.2f}x", flush=True)
    print(f"load average after: {_load()}", flush=True)


if __name__ == "__main__":
    main()
