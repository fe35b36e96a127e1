"""``onwing plan PATH_FILE``: tip-following over a whole path, without hardware.

Prints a summary (steps, drift and tip error max/mean, solve time median/p95, whether the whole
path was followed), or with ``--json`` the same as one JSON object; ``--out`` writes every step.
Exit codes: 0 the path was followed, 2 bad input or a path the arm cannot follow (the message
names the step and why).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "main", "summarise"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing plan``."""
    parser.add_argument("path_file", metavar="PATH_FILE", help="path file (missions/paths/*.yaml)")
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot file (default: the shipped slender_25dof)")
    parser.add_argument("--step-mm", type=float, default=2.0, help="feed per step, mm (default 2)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--out", metavar="FILE", default=None, help="write every step (q, tip, backbone, drift...) as JSON")


def summarise(steps: list[Any], followed: bool) -> dict[str, Any]:
    """The plan summary with the keys of ``--json``."""
    import numpy as np

    good = [s for s in steps if s.ok]
    d = np.array([s.drift_mm for s in good]) if good else np.zeros(0)
    e = np.array([s.tip_error_mm for s in good]) if good else np.zeros(0)
    ms = np.array([s.solve_ms for s in good]) if good else np.zeros(0)

    def f(x: Any) -> float | None:
        return None if x is None else round(float(x), 6)

    return {
        "steps": len(steps),
        "max_drift_mm": f(d.max()) if d.size else None,
        "mean_drift_mm": f(d.mean()) if d.size else None,
        "max_tip_error_mm": f(e.max()) if e.size else None,
        "mean_tip_error_mm": f(e.mean()) if e.size else None,
        "solve_ms_median": f(np.median(ms)) if ms.size else None,
        "solve_ms_p95": f(np.percentile(ms, 95)) if ms.size else None,
        "followed": bool(followed),
    }


def main(args: argparse.Namespace) -> int:
    """Run ``onwing plan``; returns the exit code."""
    from skills.models.arm import Arm
    from skills.models.paths import load_path
    from skills.yamlio import FileError

    err = sys.stderr
    if not (args.step_mm > 0 and args.step_mm < 1e6):
        print(f"onwing plan: --step-mm must be a positive number of mm, got {args.step_mm}", file=err)
        return 2
    try:
        arm = Arm.load(args.robot) if args.robot else Arm.default()
        path = load_path(args.path_file)
    except FileError as exc:
        print(f"onwing plan: {exc}", file=err)
        return 2

    from skills.solvers.tip_follower import TipFollower

    follower = TipFollower(arm, args.step_mm)
    follower.start(path)
    total = max(int(-(-(path.length_mm - 1e-6) // args.step_mm)), 1)
    steps: list[Any] = []
    if sys.stdout.isatty() and not args.json:
        from rich.progress import Progress

        with Progress(transient=True) as prog:
            task = prog.add_task("tip-following", total=total)
            for st in follower:
                steps.append(st)
                prog.update(task, advance=1)
    else:
        steps = list(follower)
    followed = bool(steps) and steps[-1].ok and follower.feed_mm >= path.length_mm - 1e-6
    summary = summarise(steps, followed)
    if args.out:
        try:
            Path(args.out).write_text(
                json.dumps({"summary": summary, "path_file": str(args.path_file), "steps": [s.as_dict() for s in steps]})
            )
        except OSError as exc:
            print(f"onwing plan: cannot write {args.out}: {exc}", file=err)
            return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"path      {args.path_file} ({path.length_mm:.1f} mm), robot {arm.name}, step {args.step_mm:g} mm")
        print(f"steps     {summary['steps']}")
        if summary["max_drift_mm"] is not None:
            print(f"drift     max {summary['max_drift_mm']:.3f} mm, mean {summary['mean_drift_mm']:.3f} mm")
            print(f"tip error max {summary['max_tip_error_mm']:.4f} mm, mean {summary['mean_tip_error_mm']:.4f} mm")
            print(f"solve     median {summary['solve_ms_median']:.3f} ms, p95 {summary['solve_ms_p95']:.3f} ms")
        print(f"followed  {'yes, the whole path' if followed else 'NO'}")
    if not followed:
        reason = steps[-1].reason if steps and not steps[-1].ok else "the path could not be followed"
        print(f"onwing plan: cannot follow {args.path_file}: {reason}", file=err)
        return 2
    return 0
