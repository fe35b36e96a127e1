"""Mission files: load, check everything before anything moves, and give the builder a clean tree.

:func:`load_mission` reads a mission file (see ``docs/missions.md``), expands ``include``\\s,
and checks, collecting every problem rather than stopping at the first:

- YAML syntax; the mission's own keys (unknown ones with the nearest valid name);
- every node: its type (unknown types get the nearest valid name), its fields or the skill's
  parameters (missing, extra, mistyped, out of range, not one of the choices, files that do
  not exist relative to the file that names them);
- ``include``: the file exists, its declared ``params`` are given, no include cycle;
- the blackboard dataflow: a static pass through the tree that follows sequence order,
  selector alternatives, parallel branches and the initial ``blackboard:`` values, and
  reports every entry a node reads before anything is sure to have written it (an entry
  nothing writes gets the nearest name that something does), and every field an expression
  reads from an entry whose writers declare their fields (``defect.depth_mmm``), located at
  the name inside the expression;
- the robot file and the world file load, and what the skills name in them exists: blades
  and rows, ``plan_path`` targets (parsed and resolved in the world), values the robot bounds
  (the spindle's top speed, the arm's length), as the registry declares them;
- a tab in the YAML is named as such (YAML indents with spaces).

Every problem is a :class:`~skills.yamlio.FileError` (``file:line:col: field: what (what to
do)``); :class:`MissionError` carries the list. Nothing here talks to a pack.
"""

from __future__ import annotations

import difflib
import importlib.util
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from executive.schema import COMMON_FIELDS, EXEC_PROVIDED_KEYS, NODES, TOP_LEVEL, Expression, ExpressionError, NameUse, NodeSpec
from skills.behaviours import registry
from skills.behaviours.registry import Param, SkillSpec
from skills.yamlio import Doc, FileError, dotted, load_yaml

__all__ = ["MissionError", "Node", "PackSpec", "Mission", "load_mission", "check_mission"]

_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_SUBST_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_WHOLE_SUBST_RE = re.compile(r"^\$\{([A-Za-z_][A-Za-z0-9_]*)\}$")


class MissionError(Exception):
    """A mission file with problems; ``errors`` lists every one (FileError each)."""

    def __init__(self, errors: list[FileError]) -> None:
        self.errors = list(errors)
        super().__init__("\n".join(str(e) for e in self.errors))


@dataclass
class Node:
    """One node of a checked mission tree (includes already expanded).

    Attributes:
        type: node type (``sequence``, ``timeout``...) or skill name.
        name: node name (unique among its siblings).
        fields: checked fields of a composite/decorator/leaf, or the skill's parameters
            (file parameters resolved to absolute paths).
        children: child nodes (one for a decorator; an include holds its subtree's root).
        condition: the condition node of a ``guard`` (if given as a node).
        expression: the parsed expression of a ``guard`` or ``check``.
        skill: the skill's registry entry (None for other nodes).
        file, line, col: where the node is written.
        expr_path: the document path of the expression's text (for errors inside it).
    """

    type: str
    name: str
    fields: dict[str, Any]
    children: list[Node] = field(default_factory=list)
    condition: Node | None = None
    expression: Expression | None = None
    skill: SkillSpec | None = None
    file: str = ""
    line: int = 0
    col: int = 0
    where: str = ""
    expr_path: tuple[Any, ...] = ()

    def walk(self) -> Iterable[Node]:
        """This node and every node below it (conditions included), depth first."""
        yield self
        if self.condition is not None:
            yield from self.condition.walk()
        for c in self.children:
            yield from c.walk()


@dataclass(frozen=True)
class PackSpec:
    """Which pack to use: ``connect`` None means the embedded simulated pack."""

    robot_id: str = "r1"
    connect: str | None = None


@dataclass
class Mission:
    """A checked mission, ready for the tree builder."""

    name: str
    file: Path
    text: str
    robot_file: Path
    world_file: Path | None
    pack: PackSpec
    tick_hz: float
    blackboard: dict[str, Any]
    root: Node
    description: str = ""
    files: list[Path] = field(default_factory=list)
    arm: Any = None
    world: Any = None
    turning_tool: str | None = None  # the rotor stage a turning tool turns, or None


# ----------------------------------------------------------------------------- helpers
def _closest(word: str, options: Iterable[str]) -> str:
    """The option nearest ``word`` (difflib), or ""."""
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=0.6)
    return close[0] if close else ""


def _suggest(word: str, options: Iterable[str]) -> str:
    close = _closest(word, options)
    return f"did you mean '{close}'?" if close else ""


def _type_words(p: Param) -> str:
    return {
        float: "a number",
        int: "a whole number",
        str: "text",
        bool: "true or false",
        list: "a list of numbers",
        dict: "a mapping",
    }.get(p.type, p.type.__name__)


def _unit(p: Param) -> str:
    return f" {p.unit}" if p.unit else ""


class _Ctx:
    """State of one check: errors so far, the include stack, every file read, the models loaded."""

    def __init__(self) -> None:
        self.errors: list[FileError] = []
        self.stack: list[Path] = []
        self.files: list[Path] = []
        self.arm: Any = None
        self.world: Any = None
        #: "loaded", "absent" (the mission names none), "failed" (its error is reported) or "off" (not loading models)
        self.world_state = "off"
        self.robot_file = ""
        self._composed: dict[str, tuple[yaml.Node | None, list[str]]] = {}

    def err(self, doc: Doc, path: tuple[Any, ...], what: str, hint: str = "") -> None:
        self.errors.append(doc.error(path, what, hint))

    def err_at(self, doc: Doc, path: tuple[Any, ...], text: str, offset: int | None, what: str, hint: str = "") -> None:
        """An error ``offset`` characters into the text value ``text`` written at ``path`` (at the
        value's start when the file's columns do not map onto the text's, at the key when unknown)."""
        line, col = self.text_pos(doc.file, path, text, 0, offset) or doc.where(path)
        self.errors.append(FileError(doc.file, line, col, dotted(path), what, hint))

    def text_pos(self, file: str, path: tuple[Any, ...], text: str, line: int, col: int | None) -> tuple[int, int] | None:
        """File (line, col) of the 0-based (line, col) in the text value ``text`` written at ``path``:
        exact on a one-line scalar written as parsed, else where the value starts; None if unknown."""
        start = self.value_start(file, path)
        if start is None:
            return None
        l0, c0, raw = start
        if col is not None and line == 0 and raw == text:
            return l0, c0 + col
        return l0, c0

    def value_start(self, file: str, path: tuple[Any, ...]) -> tuple[int, int, str | None] | None:
        """(line, col) where the text of the scalar at ``path`` starts, and its text when columns
        inside it are the file's (a one-line plain or quoted scalar without escapes; else None).
        None when the file or the path cannot be read again. The file is composed again (once)
        only when an error needs a column inside a value."""
        if file not in self._composed:
            try:
                text = Path(file).read_text(encoding="utf-8")
                self._composed[file] = (yaml.compose(text, Loader=yaml.SafeLoader), text.splitlines())
            except (OSError, UnicodeDecodeError, yaml.YAMLError):
                self._composed[file] = (None, [])
        node, lines = self._composed[file]
        for p in path:
            if isinstance(node, yaml.MappingNode):
                node = next((v for k, v in node.value if isinstance(k, yaml.ScalarNode) and k.value == str(p)), None)
            elif isinstance(node, yaml.SequenceNode) and isinstance(p, int) and 0 <= p < len(node.value):
                node = node.value[p]
            else:
                return None
        if not isinstance(node, yaml.ScalarNode):
            return None
        line, col = node.start_mark.line + 1, node.start_mark.column + 1
        if node.style in ("|", ">"):
            if line < len(lines):
                nxt = lines[line]
                return line + 1, len(nxt) - len(nxt.lstrip(" ")) + 1, None
            return None
        quoted = node.style in ('"', "'")
        one_line = node.start_mark.line == node.end_mark.line
        raw = lines[line - 1][col - 1 : node.end_mark.column] if one_line and line - 1 < len(lines) else ""
        body = raw[1:-1] if quoted else raw
        return line, col + (1 if quoted else 0), node.value if one_line and body == node.value else None


def _check_value(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], p: Param, val: Any, base: Path, numbers: bool = True) -> Any:
    """Check one value against its Param; returns the value to use (paths made absolute) or None."""
    if val is None:
        if p.default is None:
            return None
        ctx.err(doc, path, f"no value given for {p.name}", f"write {_type_words(p)}{_unit(p)} or leave the field out")
        return None
    t = p.type
    if t is float:
        if isinstance(val, bool) or not isinstance(val, int | float):
            ctx.err(doc, path, f"expected {_type_words(p)}{_unit(p)}, got {val!r}", f"write a number{_unit(p)}")
            return None
        if not math.isfinite(float(val)):
            ctx.err(doc, path, f"must be finite, got {val!r}", "write a finite number")
            return None
        val = float(val)
    elif t is int:
        if isinstance(val, bool) or not isinstance(val, int):
            if isinstance(val, float) and val.is_integer():
                val = int(val)
            else:
                ctx.err(doc, path, f"expected a whole number{_unit(p)}, got {val!r}", "write an integer")
                return None
    elif t is bool:
        if not isinstance(val, bool):
            ctx.err(doc, path, f"expected true or false, got {val!r}", "write true or false")
            return None
    elif t is str:
        if not isinstance(val, str):
            ctx.err(doc, path, f"expected text, got {val!r}", "write a string (quote it if it looks like a number)")
            return None
        if p.choices is not None and val not in p.choices:
            sug = _suggest(val, p.choices)
            ctx.err(doc, path, f"{val!r} is not one of {', '.join(p.choices)}", sug or f"use one of {', '.join(p.choices)}")
            return None
    elif t is list:
        if not isinstance(val, list):
            ctx.err(doc, path, f"expected a list, got {val!r}", "write a list like [1.0, 2.0]")
            return None
        if p.length is not None and len(val) != p.length:
            ctx.err(doc, path, f"has {len(val)} items, expected {p.length}", f"give exactly {p.length} values")
            return None
        if numbers:
            bad = False
            for i, item in enumerate(val):
                if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(float(item)):
                    ctx.err(doc, (*path, i), f"expected a number{_unit(p)}, got {item!r}", "write numbers only")
                    bad = True
                elif (p.minimum is not None and item < p.minimum) or (p.maximum is not None and item > p.maximum):
                    ctx.err(doc, (*path, i), f"{item:g}{_unit(p)} is out of range", _range_hint(p))
                    bad = True
            return None if bad else [float(x) for x in val]
        return val
    elif t is dict and not isinstance(val, dict):
        ctx.err(doc, path, f"expected a mapping, got {val!r}", "write key: value pairs")
        return None
    if t in (int, float) and ((p.minimum is not None and val < p.minimum) or (p.maximum is not None and val > p.maximum)):
        ctx.err(doc, path, f"{val:g}{_unit(p)} is out of range", _range_hint(p))
        return None
    if p.file and isinstance(val, str):
        fp = (base / val).resolve() if not Path(val).is_absolute() else Path(val)
        if not fp.is_file():
            ctx.err(doc, path, f"file {val!r} not found (looked for {fp})", "check the path; it is relative to the file that names it")
            return None
        return str(fp)
    return val


def _range_hint(p: Param) -> str:
    lo = f"{p.minimum:g}" if p.minimum is not None else "-inf"
    hi = f"{p.maximum:g}" if p.maximum is not None else "inf"
    return f"it must lie in [{lo}, {hi}]{_unit(p)}"


def _check_fields(
    ctx: _Ctx, doc: Doc, path: tuple[Any, ...], body: dict[str, Any], params: tuple[Param, ...], base: Path, what: str, numbers: bool
) -> dict[str, Any]:
    """Check a mapping of fields against a Param list: unknown, missing, each value."""
    known = {p.name: p for p in params}
    out: dict[str, Any] = {}
    for key, val in body.items():
        if key not in known:
            sug = _suggest(key, known)
            valid = ", ".join(known) or "none"
            ctx.err(doc, (*path, key), f"{what} has no parameter {key!r}", sug or f"valid parameters: {valid}")
            continue
        checked = _check_value(ctx, doc, (*path, key), known[key], val, base, numbers)
        if checked is not None:
            out[key] = checked
    for p in params:
        if p.required and p.name not in body:
            ctx.err(doc, path, f"{what} needs parameter {p.name!r} ({p.doc})", f"add {p.name}: <{_type_words(p)}{_unit(p)}>")
    return out


# ----------------------------------------------------------------------------- the world and the robot
def _check_models(ctx: _Ctx, doc: Doc, npath: tuple[Any, ...], spec: SkillSpec, fields: dict[str, Any]) -> None:
    """What a skill's parameters name in the world or the robot exists (as the registry declares)."""
    for p in spec.params:
        val = fields.get(p.name)
        if val is None or val == "":
            continue
        path = (*npath, p.name)
        if p.names and ctx.world_state in ("absent", "loaded"):
            if ctx.world is None:
                ctx.err(
                    doc,
                    path,
                    f"{p.name} {val!r} names {registry.NAMES[p.names].split(',')[0]}, but the mission has no world",
                    "add world: <the engine's world file> to the mission",
                )
            elif p.names == "blade":
                _check_blade(ctx, doc, path, str(val), str(val), 0)
            elif p.names == "target":
                _check_target(ctx, doc, path, str(val))
        if p.robot_max and ctx.arm is not None and isinstance(val, int | float):
            bound = ctx.arm
            for attr in p.robot_max.split("."):
                bound = getattr(bound, attr)
            if val > float(bound):
                ctx.err(
                    doc,
                    path,
                    f"{val:g}{_unit(p)} is more than the robot's {p.robot_max} of {float(bound):g}{_unit(p)} ({ctx.robot_file})",
                    f"use at most {float(bound):g}{_unit(p)}",
                )


def _blade_names(world: Any) -> list[str]:
    return [r.blade_name(k) for r in world.rows for k in range(r.count)]


def _check_blade(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], text: str, blade: str, offset: int) -> bool:
    """The world has aerofoil ``blade`` (``<row>/<index>``); else an error with what there is."""
    world = ctx.world
    try:
        world.blade(blade)
        return True
    except KeyError as exc:
        why = str(exc.args[0])
    rows = [r.name for r in world.rows]
    row_name, _, idx = blade.rpartition("/")
    if row_name in rows:
        row = world.row(row_name)
        hint = f"use {row.blade_name(0)} .. {row.blade_name(row.count - 1)}"
    else:
        near = _closest(row_name or blade, rows)
        hint = f"did you mean '{near}/{idx}'?" if near and idx else f"rows of world {world.name!r}: {', '.join(rows)}"
    ctx.err_at(doc, path, text, offset, f"{blade!r} is not an aerofoil of world {world.name!r}: {why}", hint)
    return False


def _check_target(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], text: str) -> None:
    """A plan_path target that parses and that the world can resolve (the blade exists, it has
    the defect ``look=notch`` asks for), before anything moves."""
    from skills.planning import TargetError, goal_candidates, parse_target

    try:
        target = parse_target(text)
    except TargetError as exc:
        msg = str(exc)
        word, hint = _target_hint(text, msg)
        ctx.err_at(doc, path, text, text.find(word) if word else None, f"target {text!r}: {msg}", hint)
        return
    blade = getattr(target, "blade", "")
    if blade:
        at = text.find(blade)
        if not _check_blade(ctx, doc, path, text, blade, at if at >= 0 else 0):
            return
    try:
        goal_candidates(ctx.world, target)
    except TargetError as exc:
        ctx.err(doc, path, f"target {text!r}: {exc}", "see `onwing plan-path --help` for the target's words")


_TARGET_KEYS_RE = re.compile(r"unknown target key\(s\) (.+); use (.+)$")
_TARGET_VALUE_RE = re.compile(r"^(\w+)='([^']*)': use (.+)$")


def _target_hint(text: str, msg: str) -> tuple[str, str]:
    """(the word of the target to point at, what to do) for a parse error of a target."""
    m = _TARGET_KEYS_RE.search(msg)
    if m:
        bad = m.group(1).split(", ")[0]
        near = _closest(bad, [k.strip() for k in m.group(2).split(",")])
        word = next((w for w in text.split() if w.lower().startswith(f"{bad}=")), "")
        return word, f"did you mean '{near}'?" if near else "see docs/planning.md for the target's words"
    m = _TARGET_VALUE_RE.search(msg)
    if m:
        key, choices = m.group(1), [c.strip() for c in re.split(r",| or ", m.group(3)) if c.strip()]
        near = _closest(m.group(2), choices)
        word = next((w for w in text.split() if w.lower().startswith(f"{key}=")), "")
        return word, f"did you mean '{key}={near}'?" if near else f"use one of {', '.join(choices)}"
    return "", "write e.g. 'blade=ipc_r1/00 look=notch' or 'blade=ipc_r1/07 span=60% standoff_mm=15'"


# ----------------------------------------------------------------------------- files
def _load_doc(path: Path) -> Doc:
    """Read a mission or subtree file; a YAML syntax error caused by a tab says so.

    Raises:
        FileError: the file cannot be read or does not parse.
    """
    try:
        return load_yaml(path)
    except FileError as exc:
        if not exc.message.startswith("YAML"):
            raise
        tab = _tab_near(path, exc.line)
        if tab is None:
            raise
        line, col, indent = tab
        where = "in the indentation" if indent else "where YAML does not allow one"
        raise FileError(
            exc.file,
            line,
            col,
            "",
            f"YAML syntax error: a tab character {where}",
            "YAML indents with spaces only: replace the tab with spaces",
        ) from None


def _tab_near(path: Path, error_line: int) -> tuple[int, int, bool] | None:
    """(line, col, in the indentation) of the tab that most likely broke the parse at ``error_line``
    (on that line, else the last indenting tab above it), or None when no tab is to blame."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    last = min(error_line, len(lines)) if error_line > 0 else len(lines)
    if 0 < error_line <= len(lines) and "\t" in lines[error_line - 1]:
        text = lines[error_line - 1]
        col = text.index("\t")
        return error_line, col + 1, not text[:col].strip()
    for i in range(last - 1, -1, -1):
        text = lines[i]
        lead = text[: len(text) - len(text.lstrip(" \t"))]
        if "\t" in lead:
            return i + 1, lead.index("\t") + 1, True
    return None


# ----------------------------------------------------------------------------- includes
def _substitute(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], val: Any, params: dict[str, Any]) -> Any:
    if isinstance(val, dict):
        return {k: _substitute(ctx, doc, (*path, k), v, params) for k, v in val.items()}
    if isinstance(val, list):
        return [_substitute(ctx, doc, (*path, i), v, params) for i, v in enumerate(val)]
    if isinstance(val, str) and "${" in val:
        m = _WHOLE_SUBST_RE.match(val)
        if m:
            if m.group(1) not in params:
                ctx.err(
                    doc, path, f"${{{m.group(1)}}} is not a declared parameter", _suggest(m.group(1), params) or "declare it under params:"
                )
                return val
            return params[m.group(1)]

        def rep(mm: re.Match[str]) -> str:
            if mm.group(1) not in params:
                ctx.err(
                    doc,
                    path,
                    f"${{{mm.group(1)}}} is not a declared parameter",
                    _suggest(mm.group(1), params) or "declare it under params:",
                )
                return mm.group(0)
            return str(params[mm.group(1)])

        return _SUBST_RE.sub(rep, val)
    return val


def _include(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], body: dict[str, Any], base: Path) -> Node | None:
    fields = _check_fields(ctx, doc, path, body, (*COMMON_FIELDS, *NODES["include"].params), base, "include", numbers=False)
    fpath = fields.get("file")
    if fpath is None:
        return None
    fp = Path(fpath)
    if fp in ctx.stack:
        chain = " -> ".join(p.name for p in [*ctx.stack, fp])
        ctx.err(doc, (*path, "file"), f"include cycle: {chain}", "a file must not include itself, directly or through others")
        return None
    try:
        sub = _load_doc(fp)
    except FileError as exc:
        ctx.errors.append(exc)
        return None
    ctx.files.append(fp)
    if not isinstance(sub.data, dict) or "tree" not in sub.data:
        ctx.err(sub, (), "an included file must be a mapping with a 'tree' (and optional 'params')", "see docs/missions.md, include")
        return None
    declared = sub.data.get("params") or {}
    if not isinstance(declared, dict):
        ctx.err(sub, ("params",), "params must be a mapping of name: default (null = required)", "write e.g. params: {blade: null}")
        declared = {}
    given = fields.get("params") or {}
    values: dict[str, Any] = {}
    for k, v in given.items():
        if k not in declared:
            ctx.err(
                doc,
                (*path, "params", k),
                f"{fp.name} declares no parameter {k!r}",
                _suggest(k, declared) or f"declared: {', '.join(declared) or 'none'}",
            )
        else:
            values[k] = v
    for k, default in declared.items():
        if k not in values:
            if default is None:
                ctx.err(doc, path, f"{fp.name} needs parameter {k!r}", f"add params: {{{k}: ...}} to the include")
                values[k] = None
            else:
                values[k] = default
    tree = _substitute(ctx, sub, ("tree",), sub.data["tree"], values)
    ctx.stack.append(fp)
    try:
        node = _node(ctx, sub, ("tree",), tree, fp.parent)
    finally:
        ctx.stack.pop()
    if node is not None and fields.get("name"):
        node.name = fields["name"]
    return node


# ----------------------------------------------------------------------------- nodes
def _skills() -> dict[str, SkillSpec]:
    """The registered skills (the catalogue imported once)."""
    return registry.all_skills()


def _all_node_types() -> list[str]:
    return [*NODES, *_skills()]


def _node(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], data: Any, base: Path) -> Node | None:
    """Check one node (a one-key mapping) and everything under it."""
    shape = "a node is a mapping with one key, its type, e.g. `uncoil: {feed_mm: 300}` or `sequence: {children: [...]}`"
    if not isinstance(data, dict) or len(data) != 1:
        got = f"a mapping with {len(data)} keys ({', '.join(map(str, data))})" if isinstance(data, dict) else repr(data)
        ctx.err(doc, path, f"expected a node, got {got}", shape)
        return None
    ((kind, body),) = data.items()
    npath = (*path, kind)
    line, col = doc.where(npath)
    skills = _skills()
    if body is None:
        body = {}
    if not isinstance(body, dict):
        ctx.err(doc, npath, f"the fields of {kind!r} must be a mapping, got {body!r}", f"write `{kind}: {{...}}` ({{}} for none)")
        return None
    if kind in skills:
        spec = skills[kind]
        name = body.get("name", kind)
        params = {k: v for k, v in body.items() if k != "name"}
        fields = _check_fields(ctx, doc, npath, params, spec.params, base, f"skill {kind!r}", numbers=True)
        _check_models(ctx, doc, npath, spec, fields)
        if not isinstance(name, str) or not name or "/" in name:
            ctx.err(doc, (*npath, "name"), f"invalid node name {name!r}", "use text without '/'")
            name = kind
        return Node(kind, name, fields, skill=spec, file=doc.file, line=line, col=col, where=dotted(npath))
    if kind not in NODES:
        sug = _suggest(str(kind), _all_node_types())
        ctx.err(doc, npath, f"unknown node type {kind!r}", sug or "see docs/missions.md for the node types and skills")
        return None
    ns: NodeSpec = NODES[kind]
    if ns.kind == "include":
        return _include(ctx, doc, npath, body, base)
    allowed = [*COMMON_FIELDS, *ns.params]
    extra_keys = {"composite": ("children",), "decorator": ("child",)}.get(ns.kind, ())
    own = {k: v for k, v in body.items() if k not in extra_keys}
    fields = _check_fields(ctx, doc, npath, own, tuple(allowed), base, kind, numbers=False)
    name = fields.pop("name", "") or kind
    if "/" in name:
        ctx.err(doc, (*npath, "name"), f"invalid node name {name!r}", "use text without '/'")
        name = kind
    node = Node(kind, name, fields, file=doc.file, line=line, col=col, where=dotted(npath))
    if ns.kind == "composite":
        kids = body.get("children")
        if not isinstance(kids, list) or not kids:
            ctx.err(doc, npath, f"{kind} needs a non-empty list of children", f"add children: [ ... ] under {kind}")
            return node
        for i, k in enumerate(kids):
            child = _node(ctx, doc, (*npath, "children", i), k, base)
            if child is not None:
                node.children.append(child)
        _unique_names(node.children)
        if kind == "parallel":
            _check_parallel(ctx, doc, npath, node, body)
    elif ns.kind == "decorator":
        if "child" not in body:
            ctx.err(doc, npath, f"{kind} needs a child", f"add child: {{<node type>: {{...}}}} under {kind}")
        else:
            child = _node(ctx, doc, (*npath, "child"), body["child"], base)
            if child is not None:
                node.children.append(child)
        if kind == "repeat" and fields.get("count") == 0:
            ctx.err(doc, (*npath, "count"), "count 0 would never run the child", "use a positive count, or -1 to repeat until failure")
        if kind == "guard":
            has_e, has_c = "expression" in body, "condition" in body
            if has_e == has_c:
                ctx.err(
                    doc, npath, "guard needs exactly one of expression or condition", 'add expression: "..." or condition: {<skill>: {...}}'
                )
            elif has_e and "expression" in fields:
                node.expression = _expr(ctx, doc, (*npath, "expression"), fields["expression"], node)
            elif has_c:
                node.condition = _node(ctx, doc, (*npath, "condition"), body["condition"], base)
    elif kind == "check" and "expression" in fields:
        node.expression = _expr(ctx, doc, (*npath, "expression"), fields["expression"], node)
    elif kind == "set" and "values" in fields:
        for k in fields["values"]:
            if not isinstance(k, str) or not _KEY_RE.match(k):
                ctx.err(
                    doc, (*npath, "values", k), f"invalid blackboard name {k!r}", "use letters, digits and _ (not starting with a digit)"
                )
    return node


def _expr(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], text: str, node: Node) -> Expression | None:
    """Parse a node's expression; note where its text is (for errors inside it)."""
    try:
        expr = Expression(text)
    except ExpressionError as exc:
        ctx.err(doc, path, str(exc), 'write e.g. "clearance_mm > 2.0 and defect is not None"')
        return None
    node.expr_path = path
    return expr


def _expr_pos(ctx: _Ctx, node: Node, line: int, col: int) -> tuple[int, int]:
    """File (line, col) of a 0-based (line, col) in a node's expression (the node's when unknown)."""
    if node.expression is None or not node.expr_path:
        return node.line, node.col
    return ctx.text_pos(node.file, node.expr_path, node.expression.text, line, col) or (node.line, node.col)


def _unique_names(children: list[Node]) -> None:
    seen: dict[str, int] = {}
    for c in children:
        n = seen.get(c.name, 0)
        seen[c.name] = n + 1
        if n:
            c.name = f"{c.name}_{n + 1}"


def _check_parallel(ctx: _Ctx, doc: Doc, npath: tuple[Any, ...], node: Node, body: dict[str, Any]) -> None:
    policy = node.fields.get("policy", "success_on_all")
    sel = node.fields.get("selected")
    if policy == "success_on_selected":
        if not sel:
            ctx.err(doc, npath, "policy success_on_selected needs selected: [child names or indices]", "add selected: [...]")
            return
        names = [c.name for c in node.children]
        resolved: list[int] = []
        for i, s in enumerate(sel):
            if isinstance(s, int) and not isinstance(s, bool) and 0 <= s < len(node.children):
                resolved.append(s)
            elif isinstance(s, str) and s in names:
                resolved.append(names.index(s))
            else:
                ctx.err(
                    doc,
                    (*npath, "selected", i),
                    f"{s!r} names no child of this parallel",
                    _suggest(str(s), names) or f"children: {', '.join(names)}",
                )
        node.fields["selected"] = resolved
    elif sel is not None:
        ctx.err(
            doc,
            (*npath, "selected"),
            f"selected is only used with policy success_on_selected (policy is {policy})",
            "remove it or change the policy",
        )


# ----------------------------------------------------------------------------- dataflow
def _reads(node: Node) -> list[str]:
    if node.skill is not None:
        return registry.resolve_keys(node.skill.reads, node.fields, node.skill)
    if node.expression is not None:
        return node.expression.strict_names
    return []


def _writes(node: Node) -> list[str]:
    if node.skill is not None:
        return registry.resolve_keys(node.skill.writes, node.fields, node.skill)
    if node.type == "set":
        return [str(k) for k in node.fields.get("values", {})]
    return []


def _first_use(node: Node, key: str) -> NameUse | None:
    """The first use of ``key`` in the node's expression that needs its value."""
    if node.expression is None:
        return None
    return next((u for u in node.expression.uses if u.name == key and u.strict), None)


def _dataflow(ctx: _Ctx, root: Node, initial: set[str]) -> None:
    writers: dict[str, list[str]] = {}
    for n in root.walk():
        for k in _writes(n):
            writers.setdefault(k, []).append(n.type)
    reported: set[tuple[str, str, int, int]] = set()
    known = sorted({*writers, *initial})

    def need(node: Node, defined: frozenset[str]) -> None:
        for key in _reads(node):
            if key in defined:
                continue
            use = _first_use(node, key)
            line, col = _expr_pos(ctx, node, use.line, use.col) if use is not None else (node.line, node.col)
            sig = (key, node.file, line, col)
            if sig in reported:
                continue
            reported.add(sig)
            who = sorted(set(writers.get(key, [])))
            near = _closest(key, [k for k in known if k != key])
            if who:
                hint = f"{', '.join(who)} writes it: put that earlier in a sequence before this node, or give {key} an initial value under blackboard:"
            elif near:
                hint = f"did you mean '{near}'? nothing in the tree writes {key!r}"
            else:
                hint = f"nothing in the tree writes it: add a node that does, or give {key} an initial value under blackboard:"
            ctx.errors.append(
                FileError(
                    node.file,
                    line,
                    col,
                    f"{node.where}.expression" if use is not None else node.where,
                    f"{node.name} reads blackboard entry {key!r} before anything writes it",
                    hint,
                )
            )

    def flow(node: Node, defined: frozenset[str]) -> frozenset[str]:
        t = node.type
        if node.skill is not None or t in ("check", "set"):
            need(node, defined)
            return defined | frozenset(_writes(node))
        if t == "sequence":
            cur = defined
            for c in node.children:
                cur = flow(c, cur)
            return cur
        if t == "selector":
            outs = [flow(c, defined) for c in node.children]
            return frozenset.intersection(*outs) if outs else defined
        if t == "parallel":
            outs = [flow(c, defined) for c in node.children]
            policy = node.fields.get("policy", "success_on_all")
            if not outs:
                return defined
            if policy == "success_on_one":
                return frozenset.intersection(*outs)
            if policy == "success_on_selected":
                sel = [outs[i] for i in node.fields.get("selected") or [] if isinstance(i, int) and i < len(outs)]
                return frozenset.union(defined, *sel)
            return frozenset.union(*outs)
        if t == "guard":
            cur = defined
            if node.condition is not None:
                cur = flow(node.condition, cur)
            else:
                need(node, defined)
            return flow(node.children[0], cur) if node.children else cur
        if t == "invert":
            for c in node.children:
                flow(c, defined)
            return defined
        cur = defined  # retry, timeout, repeat, include roots
        for c in node.children:
            cur = flow(c, cur)
        return cur

    flow(root, frozenset(initial))


def _entry_fields(root: Node, initial: dict[str, Any]) -> dict[str, list[tuple[str, tuple[str, ...] | None]]]:
    """For every blackboard entry, who may write it and the fields of what they write (None: not declared)."""
    out: dict[str, list[tuple[str, tuple[str, ...] | None]]] = {}
    for k in EXEC_PROVIDED_KEYS:
        out.setdefault(k, []).append(("the executive", None))
    for k, v in initial.items():
        out.setdefault(k, []).append(("blackboard:", tuple(v) if isinstance(v, dict) else None))
    for n in root.walk():
        if n.skill is not None:
            declared = registry.resolve_fields(n.fields, n.skill)
            for k in _writes(n):
                out.setdefault(k, []).append((n.type, declared.get(k)))
        elif n.type == "set":
            for k, v in (n.fields.get("values") or {}).items():
                out.setdefault(str(k), []).append(("set", tuple(map(str, v)) if isinstance(v, dict) else None))
    return out


def _check_field_reads(ctx: _Ctx, root: Node, initial: dict[str, Any]) -> None:
    """Every field an expression reads from an entry exists, where every writer declares its fields."""
    sources = _entry_fields(root, initial)
    for node in root.walk():
        if node.expression is None:
            continue
        for u in node.expression.uses:
            srcs = sources.get(u.name)
            if not u.field or not srcs or any(f is None for _w, f in srcs):
                continue
            fields = sorted({f for _w, fs in srcs for f in fs or ()})
            if u.field in fields:
                continue
            who = ", ".join(sorted({w for w, _f in srcs}))
            near = _closest(u.field, fields)
            line, col = _expr_pos(ctx, node, u.line, u.field_col)
            ctx.errors.append(
                FileError(
                    node.file,
                    line,
                    col,
                    f"{node.where}.expression",
                    f"blackboard entry {u.name!r} has no field {u.field!r} ({who} writes {', '.join(fields) or 'no fields'})",
                    f"did you mean '{u.name}.{near}'?" if near else f"use one of its fields: {', '.join(fields) or 'none'}",
                )
            )


# ----------------------------------------------------------------------------- top level
def check_mission(path: str | Path, *, load_models: bool = True) -> tuple[Mission | None, list[FileError]]:
    """Load and check a mission file; returns (mission or None, every error found)."""
    ctx = _Ctx()
    p = Path(path)
    try:
        _skills()
    except ImportError as exc:
        return None, [
            FileError(
                str(path),
                0,
                0,
                "",
                f"the skill catalogue cannot be imported ({exc})",
                "reinstall onwing or fix skills/behaviours/catalog.py",
            )
        ]
    try:
        doc = _load_doc(p)
    except FileError as exc:
        return None, [exc]
    base = p.resolve().parent
    ctx.stack.append(p.resolve())
    ctx.files.append(p.resolve())
    if not isinstance(doc.data, dict):
        ctx.err(doc, (), "a mission file must be a mapping (robot:, tree:, ...)", "see docs/missions.md")
        return None, ctx.errors
    top = {prm.name: prm for prm in TOP_LEVEL}
    data: dict[str, Any] = doc.data
    for key in data:
        if key not in top:
            ctx.err(doc, (key,), f"unknown mission key {key!r}", _suggest(str(key), top) or f"valid keys: {', '.join(top)}")
    vals: dict[str, Any] = {}
    for prm in TOP_LEVEL:
        if prm.name in ("pack", "tree"):
            continue
        if prm.name not in data:
            if prm.required:
                ctx.err(doc, (), f"the mission needs {prm.name!r} ({prm.doc})", f"add {prm.name}: ...")
            continue
        v = _check_value(ctx, doc, (prm.name,), prm, data[prm.name], base, numbers=False)
        if v is not None:
            vals[prm.name] = v
    pack = _pack(ctx, doc, data.get("pack", "embedded"))
    initial: dict[str, Any] = {}
    for k, v in (vals.get("blackboard") or {}).items():
        if not isinstance(k, str) or not _KEY_RE.match(k):
            ctx.err(doc, ("blackboard", k), f"invalid blackboard name {k!r}", "use letters, digits and _ (not starting with a digit)")
        else:
            initial[k] = v
    root: Node | None = None
    if "tree" not in data:
        ctx.err(doc, (), "the mission needs a tree", "add tree: {sequence: {children: [...]}}")
    else:
        if data.get("params"):
            ctx.err(
                doc,
                ("params",),
                "params are for subtree files used by include",
                "give values under blackboard: instead, or include this file",
            )
        if load_models:
            _load_models(ctx, vals)  # before the tree: its skills name blades, targets, robot limits
        root = _node(ctx, doc, ("tree",), data["tree"], base)
    if root is not None:
        _dataflow(ctx, root, set(initial) | set(EXEC_PROVIDED_KEYS))
        _check_field_reads(ctx, root, initial)
    arm, world = ctx.arm, ctx.world
    _check_turning_tool(ctx, doc, vals.get("turning_tool"), world)
    if ctx.errors or root is None:
        return None, _dedupe(ctx.errors)
    mission = Mission(
        name=vals.get("mission") or p.stem,
        file=p.resolve(),
        text=doc_text(p),
        robot_file=Path(vals["robot"]),
        world_file=Path(vals["world"]) if vals.get("world") else None,
        pack=pack,
        tick_hz=float(vals.get("tick_hz", 50.0)),
        blackboard=initial,
        root=root,
        description=vals.get("description", ""),
        files=ctx.files,
        arm=arm,
        world=world,
        turning_tool=vals.get("turning_tool") or None,
    )
    return mission, []


def _check_turning_tool(ctx: _Ctx, doc: Any, stage: str | None, world: Any) -> None:
    """The turning tool's stage must be a blade row of the mission's world."""
    if not stage:
        return
    if "world" not in doc.data:
        ctx.err(doc, ("turning_tool",), "a turning tool needs the mission's world (the stage it turns)", "add world: worlds/....yaml")
        return
    if world is None:
        return  # the world did not load: said already
    rows = [r.name for r in world.rows if r.kind == "blade"]
    if stage not in rows:
        ctx.err(doc, ("turning_tool",), f"{stage!r} is not a rotor stage of world {world.name!r}", f"use one of {', '.join(rows)}")


def _load_models(ctx: _Ctx, vals: dict[str, Any]) -> None:
    """Load the robot and the world the mission names (cheap: no solver is built) into ``ctx``."""
    if "robot" in vals:
        ctx.robot_file = str(vals["robot"])
        try:
            from skills.models.arm import Arm

            ctx.arm = Arm.load(vals["robot"])
        except FileError as exc:
            ctx.errors.append(exc)
        except Exception as exc:  # noqa: BLE001 - a model bug must still read as an error, not a traceback
            ctx.errors.append(
                FileError(vals["robot"], 0, 0, "", f"cannot load the robot file: {type(exc).__name__}: {exc}", "check the robot file")
            )
    ctx.world_state = "absent"
    if vals.get("world") and importlib.util.find_spec("skills.world") is not None:
        ctx.world_state = "failed"
        try:
            from skills.world import load_world

            ctx.world = load_world(vals["world"])
            ctx.world_state = "loaded"
        except FileError as exc:
            ctx.errors.append(exc)
        except Exception as exc:  # noqa: BLE001
            ctx.errors.append(
                FileError(vals["world"], 0, 0, "", f"cannot load the world file: {type(exc).__name__}: {exc}", "check the world file")
            )
    elif vals.get("world"):
        ctx.world_state = "off"


def doc_text(p: Path) -> str:
    """The mission file's text (for the recording)."""
    try:
        return p.read_text(encoding="utf-8")
    except OSError:
        return ""


def _pack(ctx: _Ctx, doc: Doc, val: Any) -> PackSpec:
    from skills.pack.netconfig import check_endpoint
    from skills.pack.protocol import Keys

    if val == "embedded" or val is None:
        return PackSpec()
    if not isinstance(val, dict):
        ctx.err(
            doc,
            ("pack",),
            f"pack must be 'embedded' or a mapping, got {val!r}",
            "write pack: embedded, or pack: {connect: tcp/HOST:PORT, robot_id: r1}",
        )
        return PackSpec()
    for k in val:
        if k not in ("connect", "robot_id"):
            ctx.err(doc, ("pack", k), f"pack has no key {k!r}", _suggest(str(k), ("connect", "robot_id")) or "keys: connect, robot_id")
    rid = val.get("robot_id", "r1")
    try:
        Keys(str(rid))
    except ValueError as exc:
        ctx.err(doc, ("pack", "robot_id"), str(exc), "e.g. robot_id: r1")
        rid = "r1"
    connect = val.get("connect")
    if connect is not None:
        try:
            check_endpoint(connect)
        except ValueError as exc:
            ctx.err(doc, ("pack", "connect"), str(exc), "e.g. connect: tcp/192.168.1.20:7447")
            connect = None
    return PackSpec(robot_id=str(rid), connect=connect)


def _dedupe(errors: list[FileError]) -> list[FileError]:
    seen: set[str] = set()
    out = []
    order = {f: i for i, f in enumerate(dict.fromkeys(e.file for e in errors))}
    for e in sorted(errors, key=lambda e: (order[e.file], e.line, e.col)):
        s = str(e)
        if s not in seen:
            seen.add(s)
            out.append(e)
    return out


def load_mission(path: str | Path, *, load_models: bool = True) -> Mission:
    """Load and check a mission file.

    Raises:
        MissionError: listing every problem found (file:line:col: field: what (what to do)).
    """
    mission, errors = check_mission(path, load_models=load_models)
    if errors or mission is None:
        raise MissionError(errors)
    return mission
