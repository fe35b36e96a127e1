"""Generate ``docs/missions.md`` from the schema: the mission keys, the tree nodes and every skill.

Nothing in the generated file is written by hand: the mission's own keys and the composites,
decorators and leaves come from :mod:`executive.schema`, the skills from
:mod:`skills.behaviours.registry` (only skills of the product's ``skills`` package are listed, not test
skills). ``onwing docs`` writes it; a test checks the committed file is up to date.

Every example in it is also checked by the mission validator (:func:`example_problems`, run by
``onwing docs`` and ``onwing docs --check`` and by a test): each node example as the one-node
tree of a minimal mission (the shipped robot and world, every entry it reads given as an
initial value), the mission example and the subtree example as the files they are. An example
that would not paste into a mission fails.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from executive.safety import SafetyLimits
from executive.schema import COMMON_FIELDS, EXEC_PROVIDED_KEYS, NODES, NUDGE_KEY, TOP_LEVEL, Expression, ExpressionError
from skills.behaviours import registry
from skills.behaviours.registry import NAMES, REQUIRED, Param, SkillSpec

__all__ = ["missions_markdown", "DOC_PATH", "product_skills", "example_problems", "yaml_blocks", "MISSION_EXAMPLE", "SUBTREE_EXAMPLE"]

DOC_PATH = Path(__file__).resolve().parents[1] / "docs" / "missions.md"
#: the folder the examples' file names are relative to (robots/, worlds/, paths/)
MISSIONS_DIR = Path(__file__).resolve().parents[1] / "missions"

#: the mission shown at the top of the docs (its files are those under missions/)
MISSION_EXAMPLE: dict[str, Any] = {
    "mission": "inspect_stage1",
    "robot": "robots/slender_25dof.yaml",
    "world": "worlds/trent_ipc_mockup.yaml",
    "pack": "embedded",
    "tick_hz": 50,
    "blackboard": {"blend_allowed": False},
    "tree": {
        "sequence": {
            "name": "main",
            "children": [
                {"uncoil": {"feed_mm": 60.0}},
                {"timeout": {"seconds": 300, "child": {"tip_follow": {"path_file": "paths/trent_xwb_ipc_stage1.yaml"}}}},
                {"retry": {"attempts": 2, "child": {"inspect": {"blade": "ipc_r1/00"}}}},
            ],
        }
    },
}

#: the subtree file shown for ``include`` (the include example names it subtrees/inspect_blade.yaml)
SUBTREE_EXAMPLE: dict[str, Any] = {
    "params": {"blade": None, "defect_key": "defect"},
    "tree": {"sequence": {"children": [{"inspect": {"blade": "${blade}", "defect_key": "${defect_key}"}}]}},
}


def product_skills() -> dict[str, SkillSpec]:
    """Registered skills whose class lives in the ``skills`` package."""
    return {n: s for n, s in registry.all_skills().items() if s.cls.__module__.split(".")[0] == "skills"}


def _yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100).rstrip()


def _fmt_default(p: Param) -> str:
    if p.default is REQUIRED:
        return "**required**"
    if p.default is None:
        return "—"
    if p.default == "":
        return '`""`'
    if isinstance(p.default, bool):
        return "true" if p.default else "false"
    return f"`{p.default}`"


def _range(p: Param) -> str:
    parts = []
    if p.minimum is not None or p.maximum is not None:
        lo = f"{p.minimum:g}" if p.minimum is not None else "−∞"
        hi = f"{p.maximum:g}" if p.maximum is not None else "∞"
        parts.append(f"[{lo}, {hi}]")
    if p.choices:
        parts.append(" \\| ".join(f"`{c}`" for c in p.choices))
    if p.length is not None:
        parts.append(f"{p.length} values")
    if p.file:
        parts.append("file (relative to the mission)")
    if p.names:
        parts.append(NAMES[p.names])
    if p.robot_max:
        parts.append(f"at most the robot file's `{p.robot_max}`")
    return "; ".join(parts)


def _table(params: tuple[Param, ...]) -> list[str]:
    if not params:
        return ["No parameters.", ""]
    out = ["| parameter | type | unit | default | range | meaning |", "|---|---|---|---|---|---|"]
    for p in params:
        doc = p.doc.replace("|", "\\|")
        out.append(f"| `{p.name}` | {p.type.__name__} | {p.unit or ''} | {_fmt_default(p)} | {_range(p)} | {doc} |")
    out.append("")
    return out


def _usage(command: str) -> str:
    """The usage line of ``onwing COMMAND``, from its own parser (wrapped at 100 columns)."""
    from executive.cli import COMMANDS, command_parser

    mod, help_ = COMMANDS[command]
    parser = command_parser(command, mod, help_)
    parser.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=100)
    return parser.format_usage().strip().removeprefix("usage: ")


def _nudge_limit_text() -> str:
    """The endoscope skill's nudge limit, as its parameter declares it."""
    spec = product_skills().get("endoscope")
    p = spec.param("max_nudge_deg") if spec is not None else None
    if p is None or p.maximum is None:
        return "as the skill declares it"
    return f"endoscope: default {p.default:g} deg, at most {p.maximum:g}"


def missions_markdown() -> str:
    """The full text of ``docs/missions.md``."""
    L: list[str] = [
        "# Mission files",
        "",
        "<!-- GENERATED by `onwing docs` from executive/schema.py and the skill registry: do not edit by hand. -->",
        "",
        "A mission file names the robot, the world, the pack, the tick rate and the initial blackboard, and",
        "gives the behaviour tree. Every node is a mapping with **one key, the node type**, whose value holds",
        "the node's fields (`{}` for none):",
        "",
        "```yaml",
        _yaml(MISSION_EXAMPLE),
        "```",
        "",
        "Check a file with `onwing validate MISSION.yaml` (every problem at once, each as",
        "`file:line:col: field: what (what to do)`, exit code 2; nothing is sent to a pack), run it with",
        "`onwing run MISSION.yaml`. The validator loads the robot and world files the mission names and",
        "checks what the skills name in them: blades and rows (`inspect: {blade: ipc_r1/07}`), `plan_path`",
        "targets (parsed and resolved in the world), values the robot file bounds (the spindle's top speed,",
        "the arm's length), and the fields expressions read from blackboard entries. A tab in the file is",
        "an error of its own (YAML indents with spaces). The examples below are checked the same way.",
        "",
        "## Mission keys",
        "",
    ]
    L += _table(TOP_LEVEL)
    L += [
        "`pack` forms: `pack: embedded` (default; `onwing run` starts a router and the simulated pack on",
        "loopback), `pack: {robot_id: r2}` (embedded, another id), `pack: {connect: tcp/10.0.0.5:7447, robot_id: r1}`",
        "(a pack behind that Zenoh router). `onwing run --connect` overrides the file.",
        "",
        "Every node may also have:",
        "",
    ]
    L += _table(COMMON_FIELDS)
    L += [
        "## Blackboard",
        "",
        "Skills read and write named blackboard entries (a skill parameter written `{param}` in the tables",
        "below means the entry is named by that parameter, so a mission can rename it). Before a run the",
        "validator follows the tree: sequences in order, selector children each from the selector's start",
        "(after a selector only what every alternative writes is known), parallel children side by side,",
        "`invert` passes on nothing its child wrote. A node that reads an entry nothing is sure to have",
        "written yet is an error; give it an initial value under `blackboard:` or reorder the tree.",
        "",
        "Expressions (`guard`, `check`) use blackboard names, literals, comparisons, `and`/`or`/`not`,",
        "`+ - * / %`, attributes and items (`defect.depth_mm`) and `abs len min max`. An absent entry",
        "reads as `null`; `x is None` / `x is not None` only test for existence and are not dataflow reads.",
        "A name nothing writes gets the nearest one that something does (`defect_fund`: did you mean",
        "`defect_found`?). Where the skills that write an entry declare its fields (listed with each skill",
        "below), a field they do not write is an error (`defect.depth_mmm`: did you mean `defect.depth_mm`?);",
        "entries with an initial value, or written by `set`, are checked against the mapping given there.",
        "",
        "The executive itself provides: " + ", ".join(f"`{k}`" for k in EXEC_PROVIDED_KEYS) + f". `{NUDGE_KEY}` is `null` until an",
        "operator runs `onwing remote nudge`; then it holds `{yaw_rad, pitch_rad, seq}` (nudges add up) until the",
        "endoscope-mode skill consumes it and sets it back to `null`. Nudges are refused unless a running",
        f"skill reads `{NUDGE_KEY}`.",
        "",
        "## Tree nodes",
        "",
    ]
    for kind_title, kind in (("Composites", "composite"), ("Decorators", "decorator"), ("Leaves", "leaf"), ("Include", "include")):
        L += [f"### {kind_title}", ""]
        for ns in NODES.values():
            if ns.kind != kind:
                continue
            shape = {"composite": "children: [nodes]", "decorator": "child: node"}.get(kind, "")
            L += [f"#### `{ns.name}`", "", ns.doc, ""]
            if shape:
                L += [f"Holds `{shape}`.", ""]
            L += _table(ns.params)
            L += ["```yaml", _yaml(ns.example), "```", ""]
    L += [
        "A subtree file for `include` (`subtrees/inspect_blade.yaml` of the example above):",
        "",
        "```yaml",
        _yaml(SUBTREE_EXAMPLE),
        "```",
        "",
        "## Running a mission",
        "",
        "```",
        *[_usage(c) for c in ("validate", "run", "remote", "recover")],
        "```",
        "",
        "(the commands' own usage; `onwing COMMAND --help` says what each option does)",
        "",
        "- `onwing run` checks the file first (nothing starts if it is wrong), then, unless `--connect` or",
        "  `pack: {connect: ...}` names a router, starts an embedded Zenoh router on loopback and the simulated",
        "  pack (`python -m hw_sim`) as a subprocess. It writes one folder per run, `runs/<mission>-<time>/`:",
        "  `recording.rrd` (Rerun), `journal.jsonl` (every pack command and ack, telemetry summaries, tree",
        "  transitions, blackboard changes, operator commands, the outcome and the results; flushed every tick),",
        "  `pack.log` and, at the end, `report.md` / `report.html` (docs/recording.md). Exit code 0 success,",
        "  1 mission failed / aborted / halted by the safety layer, 2 bad mission file or argument.",
        "- The tree ticks at `tick_hz` on the **mission clock**: in `lockstep` the pack's simulated time advances",
        "  one tick period per tick (repeatable, as fast as the CPU allows); in `realtime` / `xN` the pack runs",
        "  its own clock and the executive paces the ticks. Waits and timeouts mean the same in every mode;",
        "  time spent paused does not count.",
        "- Above the tree, on every tick (paused or not), the safety layer stops the run when the pack's",
        "  liveliness token disappears, the pack reports a fault or an e-stop, a cable's tension exceeds the",
        f"  robot file's limit, or telemetry stops while the link stays up ({SafetyLimits().stale_after_s * 1000:g} ms of mission time): the tree",
        "  is halted, the spindle switched off, the arm held, and the summary gives the reason.",
        "- **Pause** stops ticking but keeps every node's state: running skills get `on_pause` (they hold) and",
        "  the pack is told to hold. **Resume** continues exactly where it stopped (`on_resume`). **Step** ticks",
        "  once while paused. **Abort** halts the tree and holds the arm (retracting is the mission's choice).",
        "  **Nudge** (endoscope mode) adds a yaw/pitch change to `endoscope_nudge`, each axis clipped to the",
        f"  running skill's `max_nudge_deg` ({_nudge_limit_text()}); the answer says the angles applied and",
        "  what was clipped. A malformed, unknown or impossible command gets an error reply with the reason and",
        "  changes nothing.",
        "- Ctrl-C pauses and asks whether to resume or abort (a second Ctrl-C, or no terminal, aborts).",
        "- After a crash, `onwing recover --journal runs/<mission>-<time>/journal.jsonl [--yes]` attaches to the pack,",
        "  shows where the arm is against the journal and retracts along the recorded setpoints in reverse. It",
        "  reads the journal first: a run that ended with the arm commanded back to feed 0 has nothing to recover,",
        "  and one that ended on the embedded simulator has no pack left to attach to (it says so, at once).",
        "- Remote keys: `onwing/@v1/<id>/exec/cmd/{status,pause,resume,abort,step,nudge}` (queryables, JSON",
        "  `ExecCommand`; replies `Ack` or `ExecStatus`), `onwing/@v1/<id>/exec/status` (published JSON",
        "  `ExecStatus`: mission, state, tick, time, active path, every node's status, blackboard summary),",
        "  `onwing/@v1/<id>/alive/exec` (liveliness).",
        "",
        "## Skills",
        "",
    ]
    skills = product_skills()
    if not skills:
        L += ["No skills are registered.", ""]
    for name, spec in skills.items():
        L += [f"### `{name}`", "", spec.doc or "(no description)", ""]
        L += _table(spec.params)
        if spec.reads or spec.writes:
            L += [
                f"Reads: {', '.join(f'`{k}`' for k in spec.reads) or '—'}. Writes: {', '.join(f'`{k}`' for k in spec.writes) or '—'}.",
                "",
            ]
        for key, names in spec.fields.items():
            L += [f"Fields of `{key}`: {', '.join(f'`{f}`' for f in names)}.", ""]
        L += ["```yaml", _yaml(dict(spec.example)), "```", ""]
    return "\n".join(L).rstrip() + "\n"


# ----------------------------------------------------------------------------- the examples, validated
def yaml_blocks(text: str) -> list[tuple[int, str, str]]:
    """(line, heading, YAML) of every ```yaml block of a Markdown text; the line (1-based) is the
    block's first, the heading the nearest one above it."""
    out: list[tuple[int, str, str]] = []
    heading, start = "the top", 0
    block: list[str] | None = None
    for i, line in enumerate(text.splitlines(), start=1):
        if block is None and line.startswith("#"):
            heading = line.lstrip("#").strip()
        elif block is None and line.strip() == "```yaml":
            block, start = [], i + 1
        elif block is not None and line.strip() == "```":
            out.append((start, heading, "\n".join(block)))
            block = None
        elif block is not None:
            block.append(line)
    return out


def _reads(node: Any) -> set[str]:
    """The blackboard entries a node (as written) and every node below it read (unresolved by flow)."""
    out: set[str] = set()
    if isinstance(node, list):
        for n in node:
            out |= _reads(n)
        return out
    if not isinstance(node, Mapping):
        return out
    for kind, body in node.items():
        body = body if isinstance(body, Mapping) else {}
        spec = registry.get(str(kind))
        if spec is not None:
            out |= set(registry.resolve_keys(spec.reads, body, spec))
        text = body.get("expression")
        if isinstance(text, str):
            with contextlib.suppress(ExpressionError):  # the validator reports it
                out |= set(Expression(text).strict_names)
        for sub in ("children", "child", "condition"):
            if sub in body:
                out |= _reads(body[sub])
    return out


def _declared_fields() -> dict[str, tuple[str, ...]]:
    """Entry name (parameters at their defaults) -> the fields the skill that writes it declares."""
    out: dict[str, tuple[str, ...]] = {}
    for spec in product_skills().values():
        out.update(registry.resolve_fields({}, spec))
    return out


def _example_mission(node: Any) -> dict[str, Any]:
    """A minimal mission around one example node: the shipped robot and world, and an initial value
    for every entry it reads (a mapping of the declared fields where the writer declares them)."""
    fields = _declared_fields()
    given = {k: ({f: None for f in fields[k]} if k in fields else None) for k in sorted(_reads(node)) if k not in EXEC_PROVIDED_KEYS}
    return {
        "mission": "docs_example",
        "robot": "robots/slender_25dof.yaml",
        "world": "worlds/trent_ipc_mockup.yaml",
        **({"blackboard": given} if given else {}),
        "tree": node,
    }


def example_problems(text: str | None = None) -> list[str]:
    """Every problem the mission validator finds in the YAML examples of ``text`` (default: the
    generated docs/missions.md); [] when they all paste.

    A block with ``robot:`` is a mission file, one with ``params:`` and ``tree:`` the subtree file
    the include example names (``subtrees/inspect_blade.yaml``), any other a node, checked as the
    one-node tree of a minimal mission. File names are relative to ``missions/``. Each problem
    reads ``missions.md:LINE (the example under HEADING): field: what (what to do)``.
    """
    from executive.mission import check_mission

    text = missions_markdown() if text is None else text
    problems: list[str] = []
    blocks = yaml_blocks(text)
    with tempfile.TemporaryDirectory(prefix="onwing-docs-") as tmp:
        d = Path(tmp)
        for sub in ("robots", "worlds", "paths"):
            os.symlink(MISSIONS_DIR / sub, d / sub)
        (d / "subtrees").mkdir()
        cases: list[tuple[int, str, Any]] = []
        for line, heading, body in blocks:
            where = f"{DOC_PATH.name}:{line} (the example under {heading!r})"
            try:
                data = yaml.safe_load(body)
            except yaml.YAMLError as exc:
                problems.append(f"{where}: does not parse: {exc}")
                continue
            if isinstance(data, dict) and "params" in data and "tree" in data and "robot" not in data:
                (d / "subtrees" / "inspect_blade.yaml").write_text(body + "\n", encoding="utf-8")
                given = {k: "ipc_r1/00" if k == "blade" else v for k, v in (data["params"] or {}).items()}
                include = {"include": {"file": "subtrees/inspect_blade.yaml", "params": given}}
                cases.append((line, heading, _example_mission(include)))
            elif isinstance(data, dict) and "robot" in data:
                cases.append((line, heading, data))
            else:
                cases.append((line, heading, _example_mission(data)))
        for i, (line, heading, mission) in enumerate(cases):
            f = d / f"example_{i}.yaml"
            f.write_text(yaml.safe_dump(mission, sort_keys=False), encoding="utf-8")
            _m, errors = check_mission(f)
            for e in errors:
                fld = f" {e.field}:" if e.field else ""
                problems.append(
                    f"{DOC_PATH.name}:{line} (the example under {heading!r}):{fld} {e.message}" + (f" ({e.hint})" if e.hint else "")
                )
    return problems
