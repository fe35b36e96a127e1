"""``onwing validate MISSION.yaml``: check a mission file before anything moves.

Prints every problem at once (``file:line:col: field: what (what to do)``) and exits 2 if
there is any; prints a one-line summary and exits 0 otherwise. Nothing is sent to a pack.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing validate``."""
    parser.add_argument("mission", nargs="+", help="mission file(s) to check")
    parser.add_argument("--quiet", action="store_true", help="print only problems")


def main(args: argparse.Namespace) -> int:
    """Check each file; exit 2 if any has a problem."""
    from executive.mission import check_mission

    bad = 0
    for path in args.mission:
        mission, errors = check_mission(path)
        if errors or mission is None:
            bad += 1
            for e in errors:
                print(e, file=sys.stderr)
            print(f"{path}: {len(errors)} problem{'s' if len(errors) != 1 else ''}", file=sys.stderr)
            continue
        if not args.quiet:
            n_nodes = sum(1 for _ in mission.root.walk())
            skills = sorted({n.type for n in mission.root.walk() if n.skill is not None})
            print(f"{path}: ok — mission {mission.name!r}, {n_nodes} nodes, skills: {', '.join(skills) or 'none'}")
    return 2 if bad else 0
