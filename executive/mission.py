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
  reports every entry a node reads before anything is sure to have written it;
- the robot file (and the world file, once ``skills.world`` is installed) load.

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

from executive.schema import COMMON_FIELDS, EXEC_PROVIDED_KEYS, NODES, TOP_LEVEL, Expression, ExpressionError, NodeSpec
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


# ----------------------------------------------------------------------------- helpers
def _suggest(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=0.6)
    return f"did you mean '{close[0]}'?" if close else ""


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
    """State of one check: errors so far, the include stack, every file read."""

    def __init__(self) -> None:
        self.errors: list[FileError] = []
        self.stack: list[Path] = []
        self.files: list[Path] = []

    def err(self, doc: Doc, path: tuple[Any, ...], what: str, hint: str = "") -> None:
        self.errors.append(doc.error(path, what, hint))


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
        sub = load_yaml(fp)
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
                node.expression = _expr(ctx, doc, (*npath, "expression"), fields["expression"])
            elif has_c:
                node.condition = _node(ctx, doc, (*npath, "condition"), body["condition"], base)
    elif kind == "check" and "expression" in fields:
        node.expression = _expr(ctx, doc, (*npath, "expression"), fields["expression"])
    elif kind == "set" and "values" in fields:
        for k in fields["values"]:
            if not isinstance(k, str) or not _KEY_RE.match(k):
                ctx.err(
                    doc, (*npath, "values", k), f"invalid blackboard name {k!r}", "use letters, digits and _ (not starting with a digit)"
                )
    return node


def _expr(ctx: _Ctx, doc: Doc, path: tuple[Any, ...], text: str) -> Expression | None:
    try:
        return Expression(text)
    except ExpressionError as exc:
        ctx.err(doc, path, str(exc), 'write e.g. "clearance_mm > 2.0 and defect is not None"')
        return None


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


def _dataflow(ctx: _Ctx, root: Node, initial: set[str]) -> None:
    writers: dict[str, list[str]] = {}
    for n in root.walk():
        for k in _writes(n):
            writers.setdefault(k, []).append(n.type)
    reported: set[tuple[str, str, int, int]] = set()

    def need(node: Node, defined: frozenset[str]) -> None:
        for key in _reads(node):
            if key in defined:
                continue
            sig = (key, node.file, node.line, node.col)
            if sig in reported:
                continue
            reported.add(sig)
            who = sorted(set(writers.get(key, [])))
            if who:
                hint = f"{', '.join(who)} writes it: put that earlier in a sequence before this node, or give {key} an initial value under blackboard:"
            else:
                hint = f"nothing in the tree writes it: add a node that does, or give {key} an initial value under blackboard:"
            ctx.errors.append(
                FileError(
                    node.file,
                    node.line,
                    node.col,
                    node.where,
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
        doc = load_yaml(p)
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
        root = _node(ctx, doc, ("tree",), data["tree"], base)
    if root is not None:
        _dataflow(ctx, root, set(initial) | set(EXEC_PROVIDED_KEYS))
    arm = world = None
    if load_models and "robot" in vals:
        try:
            from skills.models.arm import Arm

            arm = Arm.load(vals["robot"])
        except FileError as exc:
            ctx.errors.append(exc)
        except Exception as exc:  # noqa: BLE001 - a model bug must still read as an error, not a traceback
            ctx.errors.append(
                FileError(vals["robot"], 0, 0, "", f"cannot load the robot file: {type(exc).__name__}: {exc}", "check the robot file")
            )
    if load_models and vals.get("world") and importlib.util.find_spec("skills.world") is not None:
        try:
            from skills.world import load_world  # type: ignore[import-not-found]

            world = load_world(vals["world"])
        except FileError as exc:
            ctx.errors.append(exc)
        except Exception as exc:  # noqa: BLE001
            ctx.errors.append(
                FileError(vals["world"], 0, 0, "", f"cannot load the world file: {type(exc).__name__}: {exc}", "check the world file")
            )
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
    )
    return mission, []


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
