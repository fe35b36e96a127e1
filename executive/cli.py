"""The ``onwing`` command line: one entry point, one module per subcommand.

Each subcommand lives in its own module with two functions, ``add_arguments(parser)`` and
``main(args) -> int`` (the exit code). Modules are imported only when their command runs, so
``onwing --help`` is quick and one command's dependencies never slow another's start.

Exit codes across the product: 0 success, 1 the mission or check failed, 2 bad input (a
file, an argument, a command that cannot be carried out), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from executive import __version__

#: subcommand -> (module, one-line help). The module provides add_arguments() and main().
COMMANDS: dict[str, tuple[str, str]] = {
    "robot": ("executive.commands.robot_cmd", "inspect a robot file (onwing robot show [FILE])"),
    "plan": ("executive.commands.plan_cmd", "plan tip-following along a path file, without hardware"),
    "sim": ("hw_sim.launch", "run the simulated actuation pack as a Zenoh node"),
    "router": ("executive.commands.router_cmd", "run a Zenoh router for pack, executive and operators"),
    "validate": ("executive.commands.validate_cmd", "check a mission file before anything moves"),
    "run": ("executive.commands.run_cmd", "validate and run a mission"),
    "remote": ("executive.commands.remote_cmd", "operator's client: status, pause, resume, abort, step, nudge"),
    "replay": ("executive.commands.replay_cmd", "open a run's recording in the Rerun viewer"),
    "report": ("executive.commands.report_cmd", "write a run's repair record (report.md) again from its journal and recording"),
    "recover": ("executive.commands.recover_cmd", "attach to a pack after a crash and retract along the journal"),
    "plan-path": ("executive.commands.plan_path_cmd", "plan a path through the engine model to a target"),
    "characterise": ("executive.commands.characterise_cmd", "qualify the arm: payload, navigation, pose tests"),
    "docs": ("executive.commands.docs_cmd", "regenerate docs generated from the code (docs/missions.md)"),
}


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, help_) in COMMANDS.items():
        spec = importlib.util.find_spec(mod.rsplit(".", 1)[0])
        if spec is None:
            continue
        try:
            found = importlib.util.find_spec(mod)
        except ModuleNotFoundError:
            found = None
        if found is not None:
            out[name] = (mod, help_)
    return out


def build_parser(commands: dict[str, tuple[str, str]] | None = None) -> argparse.ArgumentParser:
    """The top-level parser, with a sub-parser for each available command."""
    commands = _available() if commands is None else commands
    parser = argparse.ArgumentParser(
        prog="onwing",
        description="Mission executive for slender continuum robots that inspect and repair gas turbine engines on the wing.",
    )
    parser.add_argument("--version", action="version", version=f"onwing {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in commands.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=mod)
        importlib.import_module(mod).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``onwing`` command line; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = _available()
    # build only the sub-parser that is asked for (others import heavy modules)
    first = next((a for a in argv if not a.startswith("-")), None)
    if first in commands:
        parser = build_parser({first: commands[first]})
    else:
        parser = argparse.ArgumentParser(
            prog="onwing",
            description="Mission executive for slender continuum robots that inspect and repair gas turbine engines on the wing.",
            epilog="commands:\n" + "\n".join(f"  {n:<13} {h}" for n, (_m, h) in commands.items()),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        parser.add_argument("--version", action="version", version=f"onwing {__version__}")
        parser.add_argument("command", nargs="?", help="one of the commands below")
        ns, _rest = parser.parse_known_args(argv)
        if ns.command is None:
            parser.print_help()
            return 0
        parser.error(f"unknown command {ns.command!r}; choose one of: {', '.join(commands)}")
    args = parser.parse_args(argv)
    mod = importlib.import_module(args._module)
    try:
        return int(mod.main(args) or 0)
    except KeyboardInterrupt:
        print("onwing: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
