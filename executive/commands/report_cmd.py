"""``onwing report RUN``: write a run's repair record again, ``report.md`` and ``report.html``, from its journal and recording.

``onwing run`` writes the report when a run ends; this command writes it again (after the
world file or the report's code changed, or for a run that was killed before its end: the
report then says the outcome is missing). ``RUN`` is the run's folder, ``runs/<mission>-<time>/``
(:mod:`executive.run_report` says what the report holds and where each part comes from).
Exit 0 written, 2 not a run's folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing report``."""
    parser.add_argument("run", type=Path, help="the run's folder, runs/<mission>-<time>/")


def main(args: argparse.Namespace) -> int:
    """Write the report of the run ``args.run``; returns the exit code."""
    from executive.run_report import ReportError, write_report

    try:
        path = write_report(args.run)
    except ReportError as exc:
        print(f"onwing report: {exc}", file=sys.stderr)
        return 2
    print(f"report written to {path} (and {path.with_suffix('.html').name}, figures/)")
    return 0
