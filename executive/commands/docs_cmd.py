"""``onwing docs``: regenerate the documentation generated from the code (docs/missions.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing docs``."""
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if docs/missions.md is out of date")
    parser.add_argument("--out", type=Path, default=None, help="write here instead of docs/missions.md")


def main(args: argparse.Namespace) -> int:
    """Write (or check) docs/missions.md."""
    from executive.docsgen import DOC_PATH, missions_markdown

    try:
        text = missions_markdown()
    except ImportError as exc:
        print(f"onwing docs: the skill catalogue cannot be imported ({exc})", file=sys.stderr)
        return 2
    out = args.out or DOC_PATH
    if args.check:
        current = out.read_text(encoding="utf-8") if out.is_file() else ""
        if current != text:
            print(f"{out} is out of date: run `onwing docs`", file=sys.stderr)
            return 1
        print(f"{out} is up to date")
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}")
    return 0
