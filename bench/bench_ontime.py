"""On time under load: a long realtime endoscope run with CPU-bound processes beside it.

Runs ``onwing run MISSION --clock realtime --headless`` (embedded router and pack) with
``--hogs`` busy loops (``python -c "while True: pass"``) taking the cores, for one mission of
about ``--minutes`` (an endoscope advance of ``--length-mm`` and its retraction; the arm feeds
2 mm/s), and reports from the pack's log what its watchdog saw: the holds it made (``watchdog:
no command or heartbeat ...``), the heartbeats it took and the gaps between them (median, p99,
worst: its ``timing:`` line), and any clock overrun of its loop; with the run's outcome and the
load average.

    python bench/bench_ontime.py --minutes 10 --hogs 2
    python bench/bench_ontime.py --minutes 3 --hogs 2 --repo /path/to/other/checkout   # the same on other code

Not a test: it takes the machine for as long as it runs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

MISSION = """mission: ontime_endoscope
description: a long realtime endoscope advance and its retraction (bench/bench_ontime.py)
robot: {robot}
pack: embedded
tick_hz: 50
tree:
  sequence:
    children:
      - uncoil: {{feed_mm: 20.0}}
      - endoscope: {{length_mm: {length:.1f}, advance_mm: 10.0, max_nudge_deg: 15.0}}
      - hold: {{duration_s: 1.0}}
      - retract: {{}}
"""


def _journal_heartbeats(out: Path) -> str:
    """The run's ``heartbeats`` journal record (what the executive's heartbeat sender measured)."""
    for j in sorted(out.glob("ontime_endoscope-*/journal.jsonl"))[-1:]:
        for line in j.read_text().splitlines():
            rec = json.loads(line)
            if rec.get("kind") == "heartbeats":
                return ", ".join(f"{k} {v}" for k, v in rec.items() if k not in ("kind", "tick", "sim_time_s", "wall_time"))
    return "none journaled (older code)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="about how long the mission runs (sets --length-mm)")
    ap.add_argument("--length-mm", type=float, default=None, help="the endoscope advance, mm (default: from --minutes)")
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside the run (default 2)")
    ap.add_argument("--repo", type=Path, default=REPO, help="the checkout to run (default this one)")
    ap.add_argument("--out", type=Path, default=None, help="keep the run's files here (default a temporary folder)")
    ap.add_argument("--nice", type=int, default=None, help="run onwing (executive, router, pack) at this nice value (negative: root)")
    args = ap.parse_args()
    # in 2 mm/s out and back: minutes * 60 s = 2 * (20 + length) / 2
    length = args.length_mm if args.length_mm is not None else max(10.0, args.minutes * 60.0 - 20.0 - 5.0)
    out = args.out or Path(tempfile.mkdtemp(prefix="ontime-"))
    out.mkdir(parents=True, exist_ok=True)
    mission = out / "ontime_endoscope.yaml"
    mission.write_text(MISSION.format(robot=args.repo / "missions" / "robots" / "slender_25dof.yaml", length=length))
    env = dict(os.environ, PYTHONPATH=str(args.repo))
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    loads: list[float] = []
    try:
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--clock", "realtime", "--headless", "--out", str(out)]
        if args.nice is not None:
            cmd = ["nice", "-n", str(args.nice), *cmd]
        run = subprocess.Popen(cmd, cwd=str(args.repo), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while run.poll() is None:
            loads.append(os.getloadavg()[0])
            time.sleep(5.0)
        stdout, stderr = run.communicate()
        wall = time.monotonic() - t0
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    logs = sorted(out.glob("ontime_endoscope-*/pack.log"))
    log = logs[-1].read_text(errors="replace") if logs else ""
    holds = re.findall(r"watchdog: no command or heartbeat for .*holding the arm.*", log)  # while the arm moved or the spindle turned
    idle = re.findall(r"watchdog: no command or heartbeat for .*idle.*", log)  # after the run (nothing to interrupt)
    sent = _journal_heartbeats(out)
    timing = re.findall(r"timing: .*", log)
    overruns = [float(x) for x in re.findall(r"clock overrun of (\d+) ms", log)]
    outcome = next((ln for ln in stdout.splitlines() if ln.startswith("outcome")), "outcome ?")
    mtime = next((ln for ln in stdout.splitlines() if ln.startswith("time")), "")
    print(f"code {args.repo} ({'this checkout' if args.repo == REPO else 'another checkout'}), {args.hogs} hogs, endoscope {length:.0f} mm")
    print(
        f"{outcome}\n{mtime}\nwall {wall:.0f} s; load average (1 min) median {sorted(loads)[len(loads) // 2] if loads else 0:.1f}, max {max(loads or [0]):.1f}"
    )
    print(f"watchdog holds while the arm moved (pack's log): {len(holds)}; idle ones (after the run): {len(idle)}")
    for h in holds[:10]:
        print("  " + h)
    print("pack, heartbeats as its loop took them: " + (timing[-1] if timing else "no timing line (an older pack)"))
    print(f"executive, heartbeats as they were sent: {sent}")
    print(f"clock overruns of the pack's loop: {len(overruns)}" + (f", worst {max(overruns):.0f} ms" if overruns else ""))
    if run.returncode != 0:
        print(stderr[-2000:])
    print(f"files: {out}")
    return 0 if not holds and run.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
