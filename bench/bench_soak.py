"""Soak: N missions back to back on one router and one lockstep pack; leaks and failures reported.

Not a test (too long for the suite). Starts a router and a simulated pack (lockstep, with the
mission's world), then runs ``onwing run MISSION --connect ... --headless`` N times in a row (each
run a fresh executive process, recording and journal on; the pack publishes one frame per tick,
as the embedded lockstep pack of ``onwing run`` does). A mission that fails with the arm out is
followed by ``onwing recover --yes`` so the next one starts at feed 0. With a world, the pack runs
with its test control on (``--fault-injection``) and, after every mission, gets its simulated
blades back as built (``restore_blades``): every demo then inspects and blends the same notch, as
it would on the next engine, instead of re-blending a blade that earlier missions already cut (after
six blends the seventh would be refused as deeper than the limit). After every mission it samples, with
psutil, the resident memory, threads and open files of the router and the pack (and the peak
memory of that mission's executive), the router's established TCP connections and the
liveliness tokens on the router (sessions). At the end it prints medians and a verdict:

- every mission succeeded;
- memory of the router and the pack flat within 10 % (last sample against the one after the
  first mission, the warm-up), and the executives' peak memory too (last against first). For
  the router and the pack that is private memory (``RssAnon``) where Linux reports it: resident
  size also counts the touched pages of Zenoh's shared-memory pools, which fill as traffic
  passes and stop there (onwing's configs turn shared memory off; both are printed);
- threads, open files, connections and tokens back to their level after the first mission
  (threads and files: the fewest of the last three samples, as Zenoh starts and ends workers).

Usage::

    python bench/bench_soak.py                     # 50 x the demo (missions/ipc_stage1_inspect_and_blend.yaml)
    python bench/bench_soak.py --missions 5 --short  # a 5-mission check with a short mission (uncoil, spindle, retract)
    python bench/bench_soak.py --mission FILE --missions 20

The runs are written in a temporary directory; a failed mission's recording and journal are
copied to ``--keep-dir`` (default ``runs/soak-<time>/``) before it is removed, so a
failure can be replayed after the soak (``--keep`` copies every run).

Exit 0 if the verdict is clean, 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.support.packproc import PackClient, start_pack, start_router, status_mb  # noqa: E402
from tests.support.ports import free_port  # noqa: E402

DEMO = REPO / "missions" / "ipc_stage1_inspect_and_blend.yaml"
ROBOT = REPO / "missions" / "robots" / "slender_25dof.yaml"
SHORT = f"""mission: soak_short
description: uncoil 5 mm, spindle on and off, retract (bench_soak --short)
robot: {ROBOT}
tree:
  sequence:
    children:
      - uncoil: {{feed_mm: 5.0}}
      - spindle: {{"on": true, rpm: 5000}}
      - wait: {{duration_s: 0.5}}
      - spindle: {{"on": false}}
      - retract: {{}}
"""


def _sample(p: psutil.Process) -> dict[str, float]:
    with p.oneshot():
        row = {"rss_mb": p.memory_info().rss / 2**20, "threads": p.num_threads(), "files": len(p.open_files()), "fds": p.num_fds()}
    row.update(status_mb(p.pid))
    return row


def _memory_key(a: dict[str, float], b: dict[str, float]) -> str:
    """What flatness is judged on: private memory where the system reports it. Resident size
    also counts the pages of Zenoh's shared-memory pools (16 MB per sending process by default,
    mapped by every receiver) that a process has touched; they fill as traffic passes and stop
    at the pool's size, so they are not a leak."""
    return "private_mb" if "private_mb" in a and "private_mb" in b else "rss_mb"


def _connections(p: psutil.Process, port: int) -> int:
    n = 0
    for c in p.net_connections(kind="tcp"):
        if c.status == psutil.CONN_ESTABLISHED and c.laddr and c.laddr.port == port:
            n += 1
    return n


def _tokens(c: PackClient) -> list[str]:
    return sorted(str(r.ok.key_expr) for r in c.session.liveliness().get("onwing/@v1/**", timeout=1.0) if r.ok is not None)


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _run_once(mission: Path, port: int, robot_id: str, out: Path, timeout_s: float) -> tuple[str, float, float, str]:
    """(outcome line, wall s, peak executive RSS MB, stderr tail)."""
    cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--headless", "--connect", f"tcp/127.0.0.1:{port}"]
    cmd += ["--id", robot_id, "--clock", "lockstep", "--out", str(out)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, cwd=str(REPO))
    peak = 0.0
    try:
        ps = psutil.Process(proc.pid)
        while proc.poll() is None:
            with contextlib.suppress(psutil.Error):
                peak = max(peak, ps.memory_info().rss / 2**20)
            if time.monotonic() - t0 > timeout_s:
                proc.kill()
                break
            time.sleep(0.2)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    wall = time.monotonic() - t0
    line = next((ln for ln in stdout.splitlines() if ln.startswith("outcome")), f"outcome   NONE (exit {proc.returncode})")
    return line, wall, peak, stderr[-1500:]


def _recover(journal: Path, port: int, robot_id: str) -> int:
    cmd = [sys.executable, "-m", "executive.cli", "recover", "--journal", str(journal), "--connect", f"tcp/127.0.0.1:{port}"]
    p = subprocess.run(
        [*cmd, "--id", robot_id, "--yes"], capture_output=True, text=True, cwd=str(REPO), timeout=900, stdin=subprocess.DEVNULL
    )
    return p.returncode


def _flat(first: float, last: float, tol: float = 0.10) -> bool:
    return last <= first * (1.0 + tol)


def main(argv: list[str] | None = None) -> int:  # noqa: C901 - the steps of the soak, in order
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=50, help="missions back to back (default 50)")
    ap.add_argument("--mission", type=Path, default=DEMO, help="mission file (default the demo)")
    ap.add_argument("--short", action="store_true", help="use a short built-in mission (uncoil 5 mm, spindle, retract)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds one mission may take")
    ap.add_argument("--keep", action="store_true", help="copy every run's recording and journal to --keep-dir (default: the failed ones)")
    ap.add_argument(
        "--keep-dir", type=Path, default=None, help="where kept runs go (default runs/soak-<time>/ under the current directory)"
    )
    ap.add_argument(
        "--stop-after-min",
        type=float,
        default=0.0,
        help="start no new mission after this many minutes (0: no limit); the verdict then covers the missions run and says so",
    )
    args = ap.parse_args(argv)
    if args.missions < 1:
        ap.error("--missions must be at least 1")
    robot_id = "soak"
    # A SIGTERM (a job runner's stop) unwinds like Ctrl-C, so the router, the pack and a running
    # executive are stopped by the context managers below instead of being left behind.
    signal.signal(signal.SIGTERM, _interrupt)
    tick_hz = 50.0
    keep_dir = (args.keep_dir or Path("runs") / time.strftime("soak-%Y%m%d-%H%M%S")).resolve()
    with tempfile.TemporaryDirectory(prefix="onwing-soak-") as td:
        tmp = Path(td)
        if args.short:
            mission = tmp / "soak_short.yaml"
            mission.write_text(SHORT, encoding="utf-8")
            world = None
        else:
            mission = args.mission.resolve()
            from executive.mission import check_mission

            m, errs = check_mission(mission)
            if m is None or errs:
                for e in errs:
                    print(e, file=sys.stderr)
                return 2
            world = m.world_file
            tick_hz = float(m.tick_hz)
        port = free_port()
        print(f"soak: {args.missions} x {mission.name} on one router (port {port}) and one lockstep pack {robot_id!r}")
        rows: list[dict[str, Any]] = []
        t_all = time.monotonic()
        with (
            start_router(port) as router,
            start_pack(
                port,
                robot_id,
                clock="lockstep",
                world=world,
                fault_injection=world is not None,
                extra_args=["--telemetry-hz", f"{tick_hz:g}"],
            ) as pack,
            PackClient(port, robot_id) as c,
        ):
            rp, pp = psutil.Process(router.pid), psutil.Process(pack.proc.pid)
            base_tokens = _tokens(c)
            for i in range(args.missions):
                if args.stop_after_min > 0 and time.monotonic() - t_all > 60.0 * args.stop_after_min:
                    print(f"  stopped after {i} missions: --stop-after-min {args.stop_after_min:g} reached", flush=True)
                    break
                out = tmp / "runs" / f"{i:03d}"
                line, wall, peak, err = _run_once(mission, port, robot_id, out, args.timeout)
                ok = "SUCCEEDED" in line
                if (args.keep or not ok) and out.exists():  # a failure's recording and journal outlive the temporary directory
                    shutil.copytree(out, keep_dir / f"{i + 1:03d}", dirs_exist_ok=True)
                if i > 0:  # the previous run's files: kept above if they had to be
                    for f in (tmp / "runs" / f"{i - 1:03d}").glob("*"):
                        f.unlink()
                time.sleep(0.3)  # let the router drop the executive's session
                row: dict[str, Any] = {
                    "i": i + 1,
                    "ok": ok,
                    "wall_s": wall,
                    "exec_peak_mb": peak,
                    "router": _sample(rp),
                    "pack": _sample(pp),
                    "conns": _connections(rp, port),
                    "tokens": _tokens(c),
                    "feed_mm": c.state().drum_feed_mm,
                }
                rows.append(row)
                print(
                    f"  {i + 1:3d} {'ok ' if row['ok'] else 'BAD'} {wall:7.1f} s  exec peak {peak:6.0f} MB  "
                    f"router {row['router']['rss_mb']:6.1f} MB {row['router']['threads']:3d} thr {row['router']['fds']:3d} fds  "
                    f"pack {row['pack']['rss_mb']:6.1f} MB {row['pack']['threads']:3d} thr {row['pack']['fds']:3d} fds  "
                    f"private router {row['router'].get('private_mb', float('nan')):5.1f} pack {row['pack'].get('private_mb', float('nan')):5.1f} MB  "
                    f"conns {row['conns']}  tokens {len(row['tokens'])}  feed {row['feed_mm']:.2f} mm",
                    flush=True,
                )
                if not row["ok"]:
                    print(f"      {line}\n      {err.strip()[-600:]}")
                    print(f"      recording and journal kept in {keep_dir / f'{i + 1:03d}'}")
                    if row["feed_mm"] > 0.5:  # bring the arm out the way it went in, so the soak goes on
                        j = sorted(out.glob("*.jsonl"))
                        rc = _recover(j[-1], port, robot_id) if j else None
                        print(f"      onwing recover: exit {rc}; feed now {c.state().drum_feed_mm:.2f} mm")
                if world is not None:  # the next mission meets the blade as built, not as this one left it
                    ack = c.send("fault", kind="restore_blades")
                    if not ack.ok:
                        print(f"      restore_blades refused: {ack.error}")
        total = time.monotonic() - t_all
    first, last = rows[0], rows[-1]
    problems: list[str] = []
    if not all(r["ok"] for r in rows):
        problems.append(f"{sum(not r['ok'] for r in rows)} of {len(rows)} missions did not succeed")
    for who in ("router", "pack"):
        a, b = first[who], last[who]
        mk = _memory_key(a, b)
        if not _flat(a[mk], b[mk]):
            problems.append(f"{who} {mk[:-3]} memory grew {a[mk]:.1f} -> {b[mk]:.1f} MB (> 10 %)")
        for k in ("threads", "fds", "files"):
            # a leaked thread or file stays; Zenoh starts a worker thread now and then and ends it:
            # the fewest of the last three samples is what stayed
            stayed = min(r[who][k] for r in rows[-3:])
            if stayed > a[k]:
                problems.append(f"{who} {k} grew {a[k]} -> {stayed} (the fewest of the last 3 samples)")
    if len(rows) > 1 and not _flat(first["exec_peak_mb"], last["exec_peak_mb"]):
        problems.append(f"executive peak memory grew {first['exec_peak_mb']:.0f} -> {last['exec_peak_mb']:.0f} MB (> 10 %)")
    if last["conns"] > first["conns"]:
        problems.append(f"router connections grew {first['conns']} -> {last['conns']} (leaked sessions)")
    if last["tokens"] != base_tokens:
        problems.append(f"liveliness tokens {base_tokens} -> {last['tokens']}")
    walls = [r["wall_s"] for r in rows]
    if len(rows) < args.missions:
        problems.append(f"only {len(rows)} of the {args.missions} missions asked for were run")
    print(
        f"\nmissions {len(rows)}: {sum(r['ok'] for r in rows)} succeeded; wall per mission median {statistics.median(walls):.1f} s "
        f"(min {min(walls):.1f}, max {max(walls):.1f}); total {total:.0f} s"
    )
    for who in ("router", "pack"):
        a, b = first[who], last[who]
        private = ""
        if _memory_key(a, b) == "private_mb":
            private = (
                f"private {a['private_mb']:.1f} -> {b['private_mb']:.1f} MB ({(b['private_mb'] / a['private_mb'] - 1) * 100:+.1f} %), "
                f"Zenoh shared memory {a.get('shm_mb', 0.0):.1f} -> {b.get('shm_mb', 0.0):.1f} MB, "
            )
        print(
            f"{who:<9} RSS {a['rss_mb']:.1f} -> {b['rss_mb']:.1f} MB ({(b['rss_mb'] / a['rss_mb'] - 1) * 100:+.1f} %), {private}"
            f"threads {a['threads']} -> {b['threads']}, fds {a['fds']} -> {b['fds']}"
        )
    peaks = [r["exec_peak_mb"] for r in rows]
    print(f"executive peak RSS median {statistics.median(peaks):.0f} MB (first {peaks[0]:.0f}, last {peaks[-1]:.0f})")
    print(f"router connections {first['conns']} -> {last['conns']}; liveliness tokens {len(base_tokens)} -> {len(last['tokens'])}")
    print("verdict: " + ("clean" if not problems else "; ".join(problems)))
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
