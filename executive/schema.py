"""The mission-file schema outside the skills: top-level keys, composites, decorators, leaves.

Skills come from :mod:`skills.behaviours.registry`; everything else a mission file may contain is
declared here, once, as data: :data:`TOP_LEVEL` (the mission's own keys) and
:data:`NODES` (``sequence``, ``selector``, ``parallel``, ``retry``, ``timeout``, ``repeat``,
``invert``, ``guard``, ``include``, ``check``, ``set``). The validator
(:mod:`executive.mission`), the tree builder (:mod:`executive.tree`) and the generated
``docs/missions.md`` (:mod:`executive.docsgen`) read these tables.

The node shape in a file is a mapping with one key, the node type, whose value holds the
node's fields::

    - sequence:
        name: inspect_and_blend
        children:
          - uncoil: {feed_mm: 300}
          - timeout: {seconds: 60, child: {inspect: {}}}

This module also holds the small blackboard expression language used by ``guard`` and
``check`` (``"clearance_mm > 2.0 and not defect_found"``): a safe subset of Python
expressions over blackboard names, parsed with :mod:`ast` and never ``eval``-ed.
"""

from __future__ import annotations

import ast
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from skills.behaviours.registry import Param

__all__ = [
    "NodeSpec",
    "NODES",
    "TOP_LEVEL",
    "COMMON_FIELDS",
    "EXEC_PROVIDED_KEYS",
    "NUDGE_KEY",
    "Expression",
    "ExpressionError",
    "NameUse",
]

#: Blackboard entry the executive writes when an operator nudges the tip (``onwing remote nudge``):
#: ``{"yaw_rad": float, "pitch_rad": float, "seq": int}`` accumulated until a skill consumes it
#: (sets it back to None). It exists (None) from the start of every run.
NUDGE_KEY = "endoscope_nudge"

#: Entries the executive itself provides on every run (so reading them is never "before written").
EXEC_PROVIDED_KEYS: dict[str, Any] = {NUDGE_KEY: None}


@dataclass(frozen=True)
class NodeSpec:
    """A node type of the tree language that is not a skill.

    Attributes:
        name: the key in the file (``sequence``).
        kind: ``composite`` (has ``children``), ``decorator`` (has ``child``), ``leaf``, or
            ``include``.
        doc: one paragraph for the generated docs.
        params: the node's own fields (beyond ``name`` and ``children``/``child``).
        example: an example node, exactly as written in a file (one-key mapping).
    """

    name: str
    kind: str
    doc: str
    params: tuple[Param, ...] = ()
    example: Mapping[str, Any] = field(default_factory=dict)

    def param(self, name: str) -> Param | None:
        """The field called ``name``, or None."""
        return next((p for p in self.params if p.name == name), None)


#: Fields every node may have.
COMMON_FIELDS = (Param("name", str, "node name shown in status, recordings and the journal (default: the node type)", default=""),)

_SEQ_EXAMPLE = {
    "sequence": {
        "name": "approach",
        "children": [{"uncoil": {"feed_mm": 300}}, {"tip_follow": {"path_file": "paths/trent_xwb_ipc_stage1.yaml"}}],
    }
}

NODES: dict[str, NodeSpec] = {
    n.name: n
    for n in (
        NodeSpec(
            "sequence",
            "composite",
            "Run the children in order; fail as soon as one fails, succeed when all have succeeded. "
            "With `memory: true` (the default) a child that succeeded is not ticked again while the sequence runs.",
            (Param("memory", bool, "remember finished children instead of re-ticking them from the first", default=True),),
            _SEQ_EXAMPLE,
        ),
        NodeSpec(
            "selector",
            "composite",
            "Fallback: try the children in order until one succeeds; fail only when all have failed. "
            "With `memory: false` the earlier children are re-ticked on every tick (priority interrupt); "
            "the default `true` keeps trying the current child.",
            (Param("memory", bool, "continue with the current child instead of re-ticking the earlier ones", default=True),),
            {
                "selector": {
                    "name": "find_defect",
                    "children": [{"check": {"expression": "defect is not None"}}, {"inspect": {}}],
                }
            },
        ),
        NodeSpec(
            "parallel",
            "composite",
            "Tick every child on each tick. `success_on_all`: succeed when all have succeeded; "
            "`success_on_one`: when any has; `success_on_selected`: when the children named (or indexed) in "
            "`selected` have. Any child's failure fails the parallel; the others are halted.",
            (
                Param(
                    "policy",
                    str,
                    "when the parallel succeeds",
                    default="success_on_all",
                    choices=("success_on_all", "success_on_one", "success_on_selected"),
                ),
                Param("selected", list, "names (or 0-based indices) of the children that must succeed (success_on_selected)", default=None),
                Param("synchronise", bool, "stop ticking children that already succeeded (success_on_all / _selected)", default=True),
            ),
            {
                "parallel": {
                    "name": "watch_while_blending",
                    "policy": "success_on_selected",
                    "selected": ["blend"],
                    "children": [{"blend": {"limit_depth_mm": 1.5, "limit_length_mm": 12.0}}, {"check_clearance": {}}],
                }
            },
        ),
        NodeSpec(
            "retry",
            "decorator",
            "Re-run the child after a failure, up to `attempts` runs in all; one tick passes between attempts.",
            (Param("attempts", int, "total number of runs allowed (>= 1)", minimum=1, maximum=1000),),
            {"retry": {"attempts": 3, "child": {"inspect": {}}}},
        ),
        NodeSpec(
            "timeout",
            "decorator",
            "Fail (and halt the child) if the child is still running after `seconds` of mission time. "
            "Mission time is the pack's clock, so a timeout means the same in lockstep, realtime and xN runs, "
            "and time spent paused does not count.",
            (Param("seconds", float, "mission-clock seconds the child may run", unit="s", minimum=0.001, maximum=86400.0),),
            {"timeout": {"seconds": 120, "child": {"tip_follow": {"path_file": "paths/trent_xwb_ipc_stage1.yaml"}}}},
        ),
        NodeSpec(
            "repeat",
            "decorator",
            "Run the child again after each success, `count` successes in all (-1: for ever); fail when it fails.",
            (Param("count", int, "number of successful runs (-1: repeat until it fails)", minimum=-1, maximum=1000000),),
            {"repeat": {"count": 3, "child": {"inspect": {}}}},
        ),
        NodeSpec(
            "invert",
            "decorator",
            "Swap the child's success and failure (running stays running).",
            (),
            {"invert": {"child": {"check": {"expression": "defect is None"}}}},
        ),
        NodeSpec(
            "guard",
            "decorator",
            "Run the child only while a condition holds: before every tick of the child the condition is "
            "checked; when it fails the child is halted and the guard fails. The condition is either a "
            "blackboard `expression` or a `condition` node (a skill such as `check_clearance`; RUNNING counts "
            "as holding). Give exactly one of the two.",
            (
                Param("expression", str, 'blackboard expression that must stay true, e.g. "clearance_mm > 2.0"', default=None),
                Param("condition", dict, "a node (usually a condition skill) that must keep succeeding", default=None),
            ),
            {
                "guard": {
                    "expression": "defect.depth_mm < 1.5",
                    "child": {"blend": {"limit_depth_mm": 1.5, "limit_length_mm": 12.0}},
                }
            },
        ),
        NodeSpec(
            "include",
            "include",
            "Insert the tree of another file (a subtree file or a mission; its `tree` and `params` are used). "
            "`params` sets the subtree's declared parameters; inside the subtree `${name}` is replaced by the "
            "parameter's value (a whole-string `${name}` keeps the value's type), which also remaps blackboard "
            "names (`defect_key: ${defect_key}`). Paths are relative to the including file.",
            (
                Param("file", str, "the subtree file, relative to this file", file=True),
                Param("params", dict, "values for the subtree's declared params", default=None),
            ),
            {"include": {"file": "subtrees/inspect_blade.yaml", "params": {"blade": "ipc_r1/07", "defect_key": "defect_b7"}}},
        ),
        NodeSpec(
            "check",
            "leaf",
            "Succeed if the blackboard expression is true, fail otherwise (one tick).",
            (Param("expression", str, 'blackboard expression, e.g. "defect.depth_mm > 0.2"'),),
            {"check": {"expression": "defect is not None and defect.depth_mm > 0.2"}},
        ),
        NodeSpec(
            "set",
            "leaf",
            "Write values to the blackboard and succeed (one tick).",
            (Param("values", dict, "blackboard name -> value"),),
            {"set": {"values": {"blend_allowed": True}}},
        ),
    )
}


#: The mission file's own keys (``tree`` is a node; ``pack`` is checked in executive.mission).
TOP_LEVEL: tuple[Param, ...] = (
    Param("mission", str, "mission name (default: the file name); names the recording and journal", default=""),
    Param("description", str, "free text", default=""),
    Param("robot", str, "robot file, relative to this file", file=True),
    Param("world", str, "engine mock-up (world) file, relative to this file", default=None, file=True),
    Param(
        "pack",
        str,
        "`embedded` (start a simulated pack on loopback) or `{connect: ENDPOINT, robot_id: ID}` for a pack "
        "reached through a Zenoh router; `{robot_id: ID}` names the embedded pack's id",
        default="embedded",
    ),
    Param(
        "turning_tool",
        str,
        "the rotor stage (a blade row of the world, e.g. ipc_r1) a turning tool turns: the embedded simulator "
        "starts one beside the pack; a connected pack's tool is reached on the same router (docs/protocol.md §9)",
        default=None,
    ),
    Param("tick_hz", float, "tick rate of the tree on the mission clock", unit="Hz", default=50.0, minimum=1.0, maximum=1000.0),
    Param("blackboard", dict, "initial blackboard values (name -> value)", default=None),
    Param("params", dict, "for subtree files: declared parameters and their defaults (null: required)", default=None),
    Param("tree", dict, "the root node"),
)


# --------------------------------------------------------------------- expressions
class ExpressionError(ValueError):
    """An expression that cannot be parsed or uses something not allowed.

    Attributes:
        offset: 0-based position in the expression's text where the problem is (None: unknown).
    """

    def __init__(self, message: str, offset: int | None = None) -> None:
        super().__init__(message)
        self.offset = offset


@dataclass(frozen=True)
class NameUse:
    """One use of a blackboard name in an expression, and where it is in the expression's text.

    Attributes:
        name: the blackboard entry.
        line, col: 0-based line and column of the name in the expression's text.
        strict: the value is needed (False inside ``x is None`` / ``x is not None``).
        field: the attribute (or string item) read from the entry right there ("" for none).
        field_col: 0-based column of that field on ``line`` (of its last line, if it wraps).
    """

    name: str
    line: int
    col: int
    strict: bool = True
    field: str = ""
    field_col: int = 0


_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Mod: operator.mod,
}
_CMPOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
    ast.Is: operator.is_,
    ast.IsNot: operator.is_not,
    ast.In: lambda a, b: a in b,
    ast.NotIn: lambda a, b: a not in b,
}
_FUNCS: dict[str, Callable[..., Any]] = {"abs": abs, "len": len, "min": min, "max": max}


class Expression:
    """A parsed blackboard expression.

    Names are blackboard entries (``defect``); attributes and items reach into them
    (``defect.depth_mm``, ``result["ok"]``); literals, ``and``/``or``/``not``, comparisons,
    ``+ - * / %`` and ``abs``, ``len``, ``min``, ``max`` are allowed.

    Raises:
        ExpressionError: on a syntax error or a construct outside that subset.
    """

    def __init__(self, text: str) -> None:
        self.text = text
        prefix = text[: len(text) - len(text.lstrip())]
        self._lead_lines = prefix.count("\n")
        self._lead_col = len(prefix) - (prefix.rfind("\n") + 1)
        try:
            tree = ast.parse(text.strip(), mode="eval")
        except SyntaxError as exc:
            raise ExpressionError(f"expression {text!r} does not parse: {exc.msg}", self._offset(exc.lineno, exc.offset)) from None
        self._tree = tree.body
        self.names: list[str] = []
        #: every use of a blackboard name, in the order written (see :class:`NameUse`)
        self.uses: list[NameUse] = []
        self._strict: set[str] = set()
        self._check(self._tree)

    def _pos(self, lineno: int, col: int) -> tuple[int, int]:
        """(line, col), 0-based in ``text``, of an ast position in the stripped text."""
        return (lineno - 1 + self._lead_lines, col + (self._lead_col if lineno == 1 else 0))

    def _offset(self, lineno: int | None, col1: int | None) -> int | None:
        """0-based offset in ``text`` of a SyntaxError's 1-based (line, column)."""
        if not lineno or not col1:
            return None
        line, col = self._pos(lineno, col1 - 1)
        lines = self.text.split("\n")
        if line >= len(lines):
            return None
        return sum(len(s) + 1 for s in lines[:line]) + min(col, len(lines[line]))

    def _use(self, n: ast.Name, strict: bool, field_node: ast.Attribute | ast.Subscript | None = None) -> None:
        line, col = self._pos(n.lineno, n.col_offset)
        fname, fcol = "", 0
        if isinstance(field_node, ast.Attribute) and field_node.end_lineno is not None and field_node.end_col_offset is not None:
            fname = field_node.attr
            fcol = self._pos(field_node.end_lineno, field_node.end_col_offset - len(fname))[1]
        elif (
            isinstance(field_node, ast.Subscript) and isinstance(field_node.slice, ast.Constant) and isinstance(field_node.slice.value, str)
        ):
            fname = field_node.slice.value
            fcol = self._pos(field_node.slice.lineno, field_node.slice.col_offset)[1]
        self.uses.append(NameUse(n.id, line, col, strict, fname, fcol))

    @property
    def strict_names(self) -> list[str]:
        """Names the expression needs a value for (``x is None`` / ``x is not None`` only test existence)."""
        return [n for n in self.names if n in self._strict]

    def _name(self, n: ast.Name, soft: bool = False, field_node: ast.Attribute | ast.Subscript | None = None) -> None:
        if n.id in _FUNCS:
            return
        if n.id not in self.names:
            self.names.append(n.id)
        if not soft:
            self._strict.add(n.id)
        self._use(n, not soft, field_node)

    def _check(self, n: ast.AST, soft: bool = False) -> None:
        if isinstance(n, ast.Name):
            self._name(n, soft)
        elif (
            isinstance(n, ast.Compare)
            and isinstance(n.left, ast.Name)
            and len(n.ops) == 1
            and isinstance(n.ops[0], ast.Is | ast.IsNot)
            and isinstance(n.comparators[0], ast.Constant)
            and n.comparators[0].value is None
        ):
            self._check(n.left, soft=True)
        elif isinstance(n, ast.Constant):
            if not isinstance(n.value, int | float | str | bool | type(None)):
                raise ExpressionError(f"literal {n.value!r} is not allowed in {self.text!r}")
        elif isinstance(n, ast.BoolOp):
            for v in n.values:
                self._check(v)
        elif isinstance(n, ast.UnaryOp) and isinstance(n.op, ast.Not | ast.USub | ast.UAdd):
            self._check(n.operand)
        elif isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            self._check(n.left)
            self._check(n.right)
        elif isinstance(n, ast.Compare) and all(type(o) in _CMPOPS for o in n.ops):
            self._check(n.left)
            for c in n.comparators:
                self._check(c)
        elif isinstance(n, ast.Attribute):
            if n.attr.startswith("_"):
                raise ExpressionError(f"attribute {n.attr!r} is not allowed in {self.text!r}")
            if isinstance(n.value, ast.Name):
                self._name(n.value, field_node=n)
            else:
                self._check(n.value)
        elif isinstance(n, ast.Subscript):
            if isinstance(n.value, ast.Name):
                self._name(n.value, field_node=n)
            else:
                self._check(n.value)
            self._check(n.slice)
        elif isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in _FUNCS and not n.keywords:
            for a in n.args:
                self._check(a)
        elif isinstance(n, ast.List | ast.Tuple):
            for e in n.elts:
                self._check(e)
        else:
            raise ExpressionError(
                f"{type(n).__name__} is not allowed in expression {self.text!r} (use names, literals, comparisons, and/or/not)"
            )

    def evaluate(self, lookup: Callable[[str], Any]) -> Any:
        """Evaluate with ``lookup(name)`` giving blackboard values (None for an absent entry)."""
        return self._eval(self._tree, lookup)

    def _eval(self, n: ast.AST, lookup: Callable[[str], Any]) -> Any:  # noqa: C901 - one case per node type
        ev = self._eval
        if isinstance(n, ast.Name):
            return _FUNCS[n.id] if n.id in _FUNCS else lookup(n.id)
        if isinstance(n, ast.Constant):
            return n.value
        if isinstance(n, ast.BoolOp):
            if isinstance(n.op, ast.And):
                res: Any = True
                for v in n.values:
                    res = ev(v, lookup)
                    if not res:
                        return res
                return res
            res = False
            for v in n.values:
                res = ev(v, lookup)
                if res:
                    return res
            return res
        if isinstance(n, ast.UnaryOp):
            val = ev(n.operand, lookup)
            if isinstance(n.op, ast.Not):
                return not val
            return -val if isinstance(n.op, ast.USub) else +val
        if isinstance(n, ast.BinOp):
            return _BINOPS[type(n.op)](ev(n.left, lookup), ev(n.right, lookup))
        if isinstance(n, ast.Compare):
            left = ev(n.left, lookup)
            for op, comp in zip(n.ops, n.comparators):
                right = ev(comp, lookup)
                if not _CMPOPS[type(op)](left, right):
                    return False
                left = right
            return True
        if isinstance(n, ast.Attribute):
            obj = ev(n.value, lookup)
            if isinstance(obj, Mapping):
                return obj[n.attr]
            return getattr(obj, n.attr)
        if isinstance(n, ast.Subscript):
            return ev(n.value, lookup)[ev(n.slice, lookup)]
        if isinstance(n, ast.Call):
            return ev(n.func, lookup)(*[ev(a, lookup) for a in n.args])
        if isinstance(n, ast.List | ast.Tuple):
            return [ev(e, lookup) for e in n.elts]
        raise ExpressionError(f"cannot evaluate {type(n).__name__}")  # pragma: no cover - rejected by _check
