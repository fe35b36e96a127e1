"""``onwing runs [list]`` / ``onwing runs prune --keep N``: the run folders and the disk they use.

Each ``onwing run`` leaves a folder in ``runs/`` (``--out``), most of it the recording (the
demo's: about 30 MB at the default ``--record``, 245 MB at ``full``; ``docs/recording.md``). ``list``
prints each run, oldest first, with its outcome and size, and the total; ``prune --keep N``
deletes every run folder but the newest N (``--dry-run``: only says which). Only folders that
are runs (a journal or a recording in them) are touched, and never a run that is still going
(its ``onwing run`` process alive and no outcome in its journal). Exit 0 done, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing runs``."""
    parser.add_argument("action", nargs="?", choices=("list", "prune"), default="list", help="list (default) or prune the runs")
    parser.add_argument("--out", type=Path, default=Path("runs"), help="the folder of runs (onwing run's --out; default runs/)")
    parser.add_argument("--keep", type=int, default=None, metavar="N", help="prune: keep the newest N runs, delete the others")
    parser.add_argument("--dry-run", action="store_true", help="prune: say what would be deleted, delete nothing")


def _size_bytes(path: Path) -> int:
    total = 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            try:
                total += (Path(root) / f).lstat().st_size
            except OSError:
                continue
    return total


def _going(folder: Any) -> bool:
    """Whether the run is still going: no outcome yet and its ``onwing run`` process alive here."""
    from executive.journal import read_reach, run_ended

    if run_ended(folder) is not None:
        return False
    reach = read_reach(folder)
    pid = reach.get("pid") if reach else None
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # alive, someone else's
    return True


def _outcome(folder: Any) -> str:
    from executive.journal import run_ended

    ended = run_ended(folder)
    if ended is not None:
        return str(ended.get("outcome"))
    return "running" if _going(folder) else "no outcome"


def main(args: argparse.Namespace) -> int:
    """List or prune the runs in ``--out``."""
    from executive.journal import list_runs

    if args.action == "list" and (args.keep is not None or args.dry_run):
        print("onwing runs: --keep and --dry-run are for `onwing runs prune`", file=sys.stderr)
        return 2
    if args.action == "prune" and (args.keep is None or args.keep < 0):
        print("onwing runs prune: give --keep N (N >= 0: how many of the newest runs to keep)", file=sys.stderr)
        return 2
    if not args.out.is_dir():
        print(f"onwing runs: {args.out} is not a folder (no run has written there yet)", file=sys.stderr)
        return 2 if args.action == "prune" else 0
    runs = list_runs(args.out)
    if args.action == "list":
        total = 0
        for f in runs:
            size = _size_bytes(f.path)
            total += size
            print(f"{f.path.name:<52} {_outcome(f):<11} {size / 1e6:9.1f} MB")
        print(f"{len(runs)} run{'s' if len(runs) != 1 else ''} in {args.out}, {total / 1e6:.1f} MB")
        return 0
    old = runs[: max(0, len(runs) - args.keep)]
    freed = 0
    removed = 0
    verb = "would delete" if args.dry_run else "deleted"
    for f in old:
        if _going(f):
            print(f"kept    {f.path} (still running)")
            continue
        size = _size_bytes(f.path)
        if not args.dry_run:
            try:
                shutil.rmtree(f.path)
            except OSError as exc:
                print(f"onwing runs prune: could not delete {f.path}: {exc}", file=sys.stderr)
                continue
        freed += size
        removed += 1
        print(f"{verb} {f.path} ({size / 1e6:.1f} MB)")
    kept = len(runs) - removed
    print(f"{verb} {removed} run{'s' if removed != 1 else ''}, {freed / 1e6:.1f} MB; {kept} kept in {args.out}")
    return 0
