"""The ``onwing`` command line: one entry point, one module per subcommand.

Each subcommand lives in its own module with two functions, ``add_arguments(parser)`` and
``main(args) -> int`` (the exit code). Modules are imported only when their command runs, so
``onwing --help`` is quick and one command's dependencies never slow another's start.

Conventions (those of the tools operators already use): ``onwing --help`` / ``onwing COMMAND
--help`` print help on stdout and exit 0; ``onwing --version`` prints the installed package's
version; a bare ``onwing``, an unknown command or an unknown option prints the usage of the
command concerned on stderr with the nearest valid name ("did you mean") and exits 2.

Exit codes across the product: 0 success, 1 the mission or check failed, 2 bad input (a
file, an argument, a command that cannot be carried out), 130 interrupted.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import importlib.util
import re
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

__all__ = ["COMMANDS", "CommandParser", "build_parser", "main", "version"]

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

_DESCRIPTION = "Mission executive for slender continuum robots that inspect and repair gas turbine engines on the wing."
_UNRECOGNISED = "_onwing_unrecognised_by"
_CHOICE_RE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)$")


def version() -> str:
    """The installed package's version (the source tree's when it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version("onwing")
    except metadata.PackageNotFoundError:
        from executive import __version__

        return __version__


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """``"did you mean 'x'?"`` for the option nearest ``word`` (difflib), or ""."""
    if word.startswith("-"):  # options are compared without their dashes (every one shares them)
        bare = {o.lstrip("-"): o for o in options if len(o.lstrip("-")) > 1}
        close = [bare[c] for c in difflib.get_close_matches(word.lstrip("-"), list(bare), n=1, cutoff=0.6)]
        if not close and re.fullmatch(r"-[A-Za-z]", word):  # -v for --version: a short form that does not exist
            longs = [o for o in options if o.startswith(f"--{word[1]}")]
            close = longs if len(longs) == 1 else []
    else:
        close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"did you mean '{close[0]}'?" if close else ""


class CommandParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors say which command they belong to and what was meant.

    Unknown options are reported by the (sub)command that was parsing them, with its own usage
    and the nearest option it has; an invalid choice gets the nearest choice. Errors go to
    stderr with exit code 2 (argparse's convention).
    """

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None) -> Any:  # type: ignore[override]
        ns, extras = super().parse_known_args(args, namespace)
        if extras and not getattr(ns, _UNRECOGNISED, None):
            setattr(ns, _UNRECOGNISED, self)  # the innermost parser returns first: it owns the leftovers
        return ns, extras

    def parse_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None) -> Any:  # type: ignore[override]
        ns, extras = self.parse_known_args(args, namespace)
        owner: CommandParser = getattr(ns, _UNRECOGNISED, None) or self
        if hasattr(ns, _UNRECOGNISED):
            delattr(ns, _UNRECOGNISED)
        if extras:
            owner.unrecognised(extras)
        return ns

    def option_strings(self) -> list[str]:
        """Every option this parser accepts (``--clock``, ``-h``...)."""
        return [s for a in self._actions for s in a.option_strings if a.help is not argparse.SUPPRESS or s in ("-h", "--help")]

    def unrecognised(self, extras: list[str]) -> NoReturn:
        """Refuse arguments this command does not take, suggesting the nearest option."""
        hints = {}
        for e in extras:
            opt = e.split("=", 1)[0]
            if opt.startswith("-") and len(opt) > 1:
                hint = did_you_mean(opt, self.option_strings())
                if hint:
                    hints[opt] = hint
        if len(hints) == 1 and sum(e.startswith("-") for e in extras) == 1:
            more = f"; {next(iter(hints.values()))}"
        elif hints:
            more = "; " + "; ".join(f"{o}: {h}" for o, h in hints.items())
        else:
            more = f" (see `{self.prog} --help`)"
        self.error(f"unrecognized arguments: {' '.join(extras)}{more}")

    def error(self, message: str) -> NoReturn:
        m = _CHOICE_RE.search(message)
        if m:
            choices = [c.strip().strip("'") for c in m.group(2).split(",")]
            hint = did_you_mean(m.group(1), choices)
            if hint:
                message += f"; {hint}"
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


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


def _top_parser(commands: dict[str, tuple[str, str]]) -> CommandParser:
    """The top-level parser alone (``onwing [-h] [--version] COMMAND ...``) with the command list."""
    parser = CommandParser(
        prog="onwing",
        usage="onwing [-h] [--version] COMMAND [ARGS ...]",
        description=_DESCRIPTION,
        epilog="commands:\n"
        + "\n".join(f"  {n:<13} {h}" for n, (_m, h) in commands.items())
        + "\n\n`onwing COMMAND --help` describes a command.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"onwing {version()}")
    return parser


def build_parser(commands: dict[str, tuple[str, str]] | None = None) -> argparse.ArgumentParser:
    """The top-level parser, with a sub-parser for each available command."""
    commands = _available() if commands is None else commands
    parser = CommandParser(prog="onwing", description=_DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"onwing {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in commands.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=mod)
        importlib.import_module(mod).add_arguments(p)
    return parser


def command_parser(name: str, module: str, help_: str) -> CommandParser:
    """The parser of one command, standing alone (``prog`` is ``onwing NAME``)."""
    p = CommandParser(prog=f"onwing {name}", description=help_)
    p.set_defaults(_module=module)
    importlib.import_module(module).add_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``onwing`` command line; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = _available()
    top = _top_parser(commands)
    try:
        if not argv:
            top.print_help(sys.stderr)
            top.exit(2, "\nonwing: error: give a command (one of: " + ", ".join(commands) + ")\n")
        first = argv[0]
        if first.startswith("-"):
            top.parse_args(argv[:1])  # --help, --version (exit 0) or an unknown option (exit 2)
            top.error(f"{first} takes no arguments")  # pragma: no cover - the options above all exit
        if first not in commands:
            hint = did_you_mean(first, list(commands))
            top.error(f"unknown command {first!r}; {hint or 'choose one of: ' + ', '.join(commands)}")
        # build only the parser that is asked for (the others import heavy modules)
        mod, help_ = commands[first]
        args = command_parser(first, mod, help_).parse_args(argv[1:])
    except SystemExit as exc:  # argparse's exits: help and version 0, usage errors 2
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    module = importlib.import_module(args._module)
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        print("onwing: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
