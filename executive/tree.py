"""The tree builder: a checked mission tree (executive.mission.Node) -> a py_trees tree.

Composites and most decorators are py_trees' own (``Sequence``, ``Selector``, ``Parallel``,
``Retry``, ``Repeat``, ``Inverter``); three are ours because py_trees cannot do them:

- :class:`MissionTimeout` reads the mission clock given to ``setup(clock=...)``, not
  ``time.monotonic`` (py_trees' ``Timeout``), so a timeout means the same in lockstep,
  realtime and accelerated runs and does not count paused time;
- :class:`Guard` ticks a condition (a node or an expression) before its child on every
  tick and halts the child when the condition fails;
- :class:`Check` / :class:`SetValues` evaluate a blackboard expression / write values.

Helpers give every node a path (``mission/approach/uncoil``), the status of each node, the
active path (the tip of the tree) and a printable tree with statuses.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import py_trees
from py_trees.common import Status

from executive.mission import Node
from executive.schema import Expression

__all__ = [
    "build_tree",
    "MissionTimeout",
    "Guard",
    "Check",
    "SetValues",
    "node_paths",
    "statuses",
    "active_path",
    "render",
    "failure_reason",
]


class _ExprBehaviour(py_trees.behaviour.Behaviour):
    """Shared by Check: evaluate an expression over the blackboard."""

    def __init__(self, name: str, expression: Expression) -> None:
        super().__init__(name=name)
        self.expression = expression
        self.bb = self.attach_blackboard_client(name=name)
        for key in expression.names:
            self.bb.register_key(key=key, access=py_trees.common.Access.READ)
        self.failure_reason = ""

    def _lookup(self, key: str) -> Any:
        return self.bb.get(key) if self.bb.exists(key) else None

    def verdict(self) -> tuple[bool, str]:
        """(holds, why not) for the current blackboard."""
        try:
            ok = bool(self.expression.evaluate(self._lookup))
        except Exception as exc:  # noqa: BLE001 - an operator's expression on live data: report, never raise
            return False, f"{self.expression.text!r} cannot be evaluated: {type(exc).__name__}: {exc}"
        if ok:
            return True, ""
        values = ", ".join(f"{k}={_short(self._lookup(k))}" for k in self.expression.names)
        return False, f"{self.expression.text!r} is false ({values})"


class Check(_ExprBehaviour):
    """Succeed if the expression is true, else fail (with the values in the reason)."""

    def update(self) -> Status:
        """One evaluation."""
        ok, why = self.verdict()
        self.failure_reason = why
        self.feedback_message = why or "true"
        return Status.SUCCESS if ok else Status.FAILURE


class SetValues(py_trees.behaviour.Behaviour):
    """Write fixed values to the blackboard and succeed."""

    def __init__(self, name: str, values: dict[str, Any]) -> None:
        super().__init__(name=name)
        self.values = dict(values)
        self.bb = self.attach_blackboard_client(name=name)
        for key in self.values:
            self.bb.register_key(key=key, access=py_trees.common.Access.WRITE)

    def update(self) -> Status:
        """Write and succeed."""
        for k, v in self.values.items():
            self.bb.set(k, v, overwrite=True)
        return Status.SUCCESS


class MissionTimeout(py_trees.decorators.Decorator):
    """Fail and halt the child if it runs longer than ``seconds`` of mission time.

    Args:
        name: node name.
        child: the decorated node.
        seconds: allowed mission-clock time, s.
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, seconds: float) -> None:
        super().__init__(name=name, child=child)
        self.seconds = float(seconds)
        self.clock: Any = None
        self.started_s = 0.0
        self.failure_reason = ""

    def setup(self, **kwargs: Any) -> None:
        """Take the mission clock (``clock``)."""
        self.clock = kwargs.get("clock")
        if self.clock is None:
            raise RuntimeError(f"timeout {self.name!r} needs the mission clock: pass setup(clock=...)")

    def initialise(self) -> None:
        """Start counting."""
        self.started_s = self.clock.now()
        self.failure_reason = ""
        self.feedback_message = ""

    def update(self) -> Status:
        """Reflect the child, or fail once the time is up."""
        elapsed = self.clock.now() - self.started_s
        if self.decorated.status == Status.RUNNING and elapsed >= self.seconds - 1e-9:
            self.decorated.stop(Status.INVALID)
            self.failure_reason = f"timed out: {self.decorated.name} still running after {self.seconds:g} s of mission time"
            self.feedback_message = self.failure_reason
            return Status.FAILURE
        if self.decorated.status == Status.RUNNING:
            self.feedback_message = f"{self.seconds - elapsed:.2f} s left"
        return self.decorated.status


class Guard(py_trees.composites.Composite):
    """Tick ``condition`` before ``child`` every tick; halt the child and fail when it fails.

    The condition's RUNNING counts as holding. Children are ``[condition, child]``.
    """

    def __init__(self, name: str, condition: py_trees.behaviour.Behaviour, child: py_trees.behaviour.Behaviour) -> None:
        super().__init__(name=name, children=[condition, child])
        self.failure_reason = ""

    def tick(self):  # type: ignore[no-untyped-def]
        """Condition first, then the child (py_trees generator protocol)."""
        if self.status != Status.RUNNING:
            self.failure_reason = ""
            self.initialise()
        cond, child = self.children
        yield from cond.tick()
        if cond.status == Status.FAILURE:
            why = getattr(cond, "failure_reason", "") or cond.feedback_message or "failed"
            self.failure_reason = f"guard {cond.name}: {why}"
            self.feedback_message = self.failure_reason
            self.stop(Status.FAILURE)
            yield self
            return
        self.current_child = child
        yield from child.tick()
        new = child.status
        if new != Status.RUNNING:
            self.stop(new)
        self.status = new
        yield self

    def stop(self, new_status: Status = Status.INVALID) -> None:
        """Halt whatever still runs, then the usual composite stop."""
        for c in self.children:
            if c.status == Status.RUNNING:
                c.stop(Status.INVALID)
        super().stop(new_status)


def _unique(children: list[py_trees.behaviour.Behaviour]) -> list[py_trees.behaviour.Behaviour]:
    seen: dict[str, int] = {}
    for c in children:
        n = seen.get(c.name, 0)
        seen[c.name] = n + 1
        if n:
            c.name = f"{c.name}_{n + 1}"
    return children


def build_tree(node: Node) -> py_trees.behaviour.Behaviour:
    """Build the py_trees tree of a checked mission node (recursively)."""
    t, f = node.type, node.fields
    kids = [build_tree(c) for c in node.children]
    if node.skill is not None:
        b: py_trees.behaviour.Behaviour = node.skill.cls(name=node.name, **f)
    elif t == "sequence":
        b = py_trees.composites.Sequence(name=node.name, memory=f.get("memory", True), children=_unique(kids))
    elif t == "selector":
        b = py_trees.composites.Selector(name=node.name, memory=f.get("memory", True), children=_unique(kids))
    elif t == "parallel":
        policy_name = f.get("policy", "success_on_all")
        sync = f.get("synchronise", True)
        if policy_name == "success_on_one":
            policy: Any = py_trees.common.ParallelPolicy.SuccessOnOne()
        elif policy_name == "success_on_selected":
            policy = py_trees.common.ParallelPolicy.SuccessOnSelected(children=[kids[i] for i in f["selected"]], synchronise=sync)
        else:
            policy = py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=sync)
        b = py_trees.composites.Parallel(name=node.name, policy=policy, children=_unique(kids))
    elif t == "retry":
        b = py_trees.decorators.Retry(name=node.name, child=kids[0], num_failures=int(f["attempts"]))
    elif t == "repeat":
        b = py_trees.decorators.Repeat(name=node.name, child=kids[0], num_success=int(f["count"]))
    elif t == "invert":
        b = py_trees.decorators.Inverter(name=node.name, child=kids[0])
    elif t == "timeout":
        b = MissionTimeout(name=node.name, child=kids[0], seconds=float(f["seconds"]))
    elif t == "guard":
        if node.condition is not None:
            cond = build_tree(node.condition)
        else:
            assert node.expression is not None
            cond = Check(name=f"while {node.expression.text}", expression=node.expression)
        b = Guard(name=node.name, condition=cond, child=kids[0])
        _unique(list(b.children))
    elif t == "check":
        assert node.expression is not None
        b = Check(name=node.name, expression=node.expression)
    elif t == "set":
        b = SetValues(name=node.name, values=f["values"])
    else:  # pragma: no cover - the validator admits no other type
        raise ValueError(f"cannot build node type {t!r}")
    return b


# ----------------------------------------------------------------------------- introspection
def _path_of(b: py_trees.behaviour.Behaviour) -> list[str]:
    out = []
    cur: py_trees.behaviour.Behaviour | None = b
    while cur is not None:
        out.append(cur.name)
        cur = cur.parent
    return out[::-1]


def node_paths(root: py_trees.behaviour.Behaviour) -> dict[str, py_trees.behaviour.Behaviour]:
    """Path (``root/child/grandchild``) -> behaviour, for every node."""
    return {"/".join(_path_of(b)): b for b in root.iterate()}


def statuses(root: py_trees.behaviour.Behaviour) -> dict[str, str]:
    """Path -> status (``RUNNING``, ``SUCCESS``, ``FAILURE``, ``INVALID``)."""
    return {p: b.status.value for p, b in node_paths(root).items()}


def active_path(root: py_trees.behaviour.Behaviour) -> list[str]:
    """Names from the root to the deepest node ticked last (empty before the first tick)."""
    tip = root.tip()
    return _path_of(tip) if tip is not None else []


def render(root: py_trees.behaviour.Behaviour) -> str:
    """The tree with each node's status (for failure messages and the journal)."""
    return py_trees.display.unicode_tree(root, show_status=True)


def _symbol(b: py_trees.behaviour.Behaviour) -> str:
    sym = py_trees.display.unicode_symbols
    memory = getattr(b, "memory", False)
    if isinstance(b, py_trees.composites.Sequence):
        return str(sym["sequence_with_memory" if memory else "sequence_without_memory"])
    if isinstance(b, py_trees.composites.Selector):
        return str(sym["selector_with_memory" if memory else "selector_without_memory"])
    if isinstance(b, py_trees.composites.Parallel):
        return str(sym["parallel"])
    if isinstance(b, py_trees.decorators.Decorator):
        return str(sym["decorator"])
    return str(sym["behaviour"])


def render_statuses(root: py_trees.behaviour.Behaviour, statuses: Mapping[str, str]) -> str:
    """The tree as :func:`render` draws it, each node with the status ``statuses`` gives its path
    (``RUNNING``, ``SUCCESS``...; its own where none is given): e.g. the last each node had in a
    run, which the tree forgets when a selector moves on or the run is halted."""
    marks = {st.value: str(py_trees.display.unicode_symbols[st]) for st in Status}
    lines: list[str] = []

    def walk(b: py_trees.behaviour.Behaviour, depth: int, path: str) -> None:
        st = statuses.get(path, b.status.value)
        msg = f" -- {b.feedback_message}" if b.feedback_message else ""
        lines.append(f"{'    ' * depth}{_symbol(b)} {b.name} [{marks.get(st, '?')}]{msg}")
        for c in b.children:
            walk(c, depth + 1, f"{path}/{c.name}")

    walk(root, 0, root.name)
    return "\n".join(lines) + "\n"


def failure_reason(root: py_trees.behaviour.Behaviour) -> str:
    """The most specific reason a failed tree gives: the deepest failed node with a reason."""
    best = ""
    best_depth = -1
    for b in root.iterate():
        if b.status != Status.FAILURE:
            continue
        why = getattr(b, "failure_reason", "") or ""
        depth = len(_path_of(b))
        if why and depth > best_depth:
            best, best_depth = f"{b.name}: {why}" if not why.startswith(b.name) else why, depth
    if best:
        return best
    failed = [b for b in root.iterate() if b.status == Status.FAILURE and not b.children]
    if failed:
        b = failed[-1]
        return f"{b.name} failed" + (f": {b.feedback_message}" if b.feedback_message else "")
    return ""


def _short(v: Any, n: int = 60) -> str:
    s = repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."
