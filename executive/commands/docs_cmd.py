"""``onwing docs``: regenerate the documentation generated from the code (docs/missions.md).

Before writing (or, with ``--check``, comparing with the committed file) every YAML example
of the generated text is run through the mission validator (``executive.docsgen.example_problems``):
an example that would not paste into a mission is a failure (exit 1), nothing is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing docs``."""
    parser.add_argument(
        "--check", action="store_true", help="do not write; exit 1 if docs/missions.md is out of date or an example does not validate"
    )
    parser.add_argument("--out", type=Path, default=None, help="write here instead of docs/missions.md")


def main(args: argparse.Namespace) -> int:
    """Write (or check) docs/missions.md, its examples validated."""
    from executive.docsgen import DOC_PATH, example_problems, missions_markdown

    try:
        text = missions_markdown()
    except ImportError as exc:
        print(f"onwing docs: the skill catalogue cannot be imported ({exc})", file=sys.stderr)
        return 2
    problems = example_problems(text)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(
            f"onwing docs: {len(problems)} problem{'s' if len(problems) != 1 else ''} in the examples: fix them where they are declared "
            "(the skill's register() call, executive/schema.py or executive/docsgen.py)",
            file=sys.stderr,
        )
        return 1
    out = args.out or DOC_PATH
    if args.check:
        current = out.read_text(encoding="utf-8") if out.is_file() else ""
        if current != text:
            print(f"{out} is out of date: run `onwing docs`", file=sys.stderr)
            return 1
        n = text.count("```yaml")
        print(f"{out} is up to date; its {n} examples validate")
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out} ({text.count('```yaml')} examples, each validated)")
    return 0
