"""``onwing plan-path``: plan a path through the engine model to a target, without hardware.

Finds a centreline from the guide exit to the target that the arm can follow (its sections'
bend limits, the whole tapered body clear of every surface by the margin during the insertion,
tip-following drift within the limit), prints a report, and writes it as a ``points_mm`` path
file for ``onwing plan`` and missions.

Targets, as one quoted argument of ``key=value`` words::

    --target "blade=ipc_r1/07 span=60% standoff_mm=15"     camera 15 mm from the leading edge
    --target "blade=ipc_r1/00 look=notch"                   at the blade's defect
    --target "tcp_mm=1062,-223,343 heading=1,0,0"           a tool pose (base frame; frame=engine)

Exit codes: 0 a path was found and passed every check; 1 no acceptable path (the report says
why: target unreachable, inside material or behind the wall, no gap wide enough, bend too tight
for a section, drift); 2 bad input (a file or the target).

Examples::

    onwing plan-path --world missions/worlds/trent_ipc_mockup.yaml --target "blade=ipc_r1/00 look=notch" --out notch.yaml
    onwing plan-path --world missions/worlds/trent_ipc_mockup.yaml --target "blade=ipc_r1/01 span=60%" --json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing plan-path``."""
    parser.add_argument("--world", required=True, metavar="FILE", help="world file (e.g. missions/worlds/trent_ipc_mockup.yaml)")
    parser.add_argument(
        "--target", required=True, metavar="TEXT", help='e.g. "blade=ipc_r1/07 span=60%% standoff_mm=15" or "tcp_mm=x,y,z heading=dx,dy,dz"'
    )
    parser.add_argument("--robot", default=None, metavar="FILE", help="robot file (default: the shipped slender_25dof.yaml)")
    parser.add_argument("--out", default=None, metavar="FILE", help="write the path here (points_mm path file)")
    parser.add_argument(
        "--clearance-mm", type=float, default=2.0, help="required clearance beyond the arm's radius at each section (default 2)"
    )
    parser.add_argument(
        "--planner", default="rrtconnect", help="OMPL planner: rrtconnect (default), rrtstar, bitstar, informedrrtstar, prmstar, kpiece"
    )
    parser.add_argument("--time-s", type=float, default=3.0, help="time budget of one search, s (default 3)")
    parser.add_argument("--no-follow", action="store_true", help="skip the tip-following check (drift and actual body clearance)")
    parser.add_argument("--drift-limit-mm", type=float, default=5.0, help="largest acceptable tip-following drift (default 5)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")


def main(args: argparse.Namespace) -> int:
    """Run ``onwing plan-path``; returns the exit code."""
    from skills.models.arm import Arm
    from skills.planning import PlanOptions, TargetError, parse_target, path_file_text, plan_path
    from skills.planning.search import PLANNERS
    from skills.world import load_world
    from skills.yamlio import FileError

    if args.planner not in PLANNERS:
        print(f"onwing plan-path: --planner {args.planner!r} is not one of {', '.join(PLANNERS)}", file=sys.stderr)
        return 2
    for name, val in (("--clearance-mm", args.clearance_mm), ("--time-s", args.time_s), ("--drift-limit-mm", args.drift_limit_mm)):
        if not (val == val and 0 < val < 1e4):  # NaN-safe range check
            print(f"onwing plan-path: {name} must be a positive number, got {val}", file=sys.stderr)
            return 2
    try:
        world = load_world(args.world)
        arm = Arm.load(args.robot) if args.robot else Arm.default()
        target = parse_target(args.target)
    except FileError as exc:
        print(f"onwing plan-path: {exc}", file=sys.stderr)
        return 2
    except TargetError as exc:
        print(f"onwing plan-path: --target: {exc}", file=sys.stderr)
        return 2
    opt = PlanOptions(
        margin_mm=args.clearance_mm,
        planner=args.planner,
        search_time_s=args.time_s,
        follow=not args.no_follow,
        drift_limit_mm=args.drift_limit_mm,
    )
    try:
        result = plan_path(world, arm, target, opt)
    except TargetError as exc:
        print(f"onwing plan-path: --target: {exc}", file=sys.stderr)
        return 2
    rep = result.report
    if args.json:
        print(json.dumps(rep.as_dict()))
    else:
        print(rep.summary())
    if rep.ok and args.out:
        out = Path(args.out)
        try:
            out.write_text(path_file_text(result, name=out.stem), encoding="utf-8")
        except OSError as exc:
            print(f"onwing plan-path: cannot write {out}: {exc}", file=sys.stderr)
            return 2
        if not args.json:
            print(f"wrote {out}")
    return 0 if rep.ok else 1
