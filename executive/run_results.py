"""The run's results in words and as data: what each skill declared it writes, read off the blackboard.

At the end of a run, :func:`collect_results` walks the tree: for every skill that declares
results in the registry (:class:`skills.behaviours.registry.Result`), the entry it wrote
becomes one :class:`ResultLine` (a line in words, the declared fields as JSON-ready values)
and each declared limit one :class:`LimitCheck` against the skill's own parameter. Entries no
skill in the tree writes (the mission's ``set`` nodes and initial values) are listed as plain
values when they are plain (a number, a string, a bool). Nothing else is shown: a blackboard
value's repr never reaches the operator.

``onwing run`` prints :func:`results_lines`, puts :meth:`RunResults.as_json` in the journal
(``kind: results``) and on stdout with ``--json``; ``onwing report`` reads it back with
:meth:`RunResults.from_json`.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import py_trees
from py_trees.common import Status

from executive import tree as T
from skills.behaviours.base import Skill
from skills.behaviours.registry import Result, resolve_keys, result_fields, result_text

__all__ = ["ResultLine", "LimitCheck", "RunResults", "collect_results", "results_lines"]


@dataclass
class ResultLine:
    """One result: the entry, who wrote it, its line in words and its fields."""

    key: str
    label: str
    text: str
    node: str
    skill: str
    fields: dict[str, Any]


@dataclass
class LimitCheck:
    """One field of a result checked against the writing skill's parameter.

    ``ok`` is None when the value was not measured (missing or not finite).
    """

    label: str
    what: str
    field: str
    op: str
    value: float | None
    limit: float
    param: str
    node: str
    ok: bool | None

    def text(self) -> str:
        """``blend depth 1.62 mm (limit <= 1.5 mm: limit_depth_mm of mission/repair/blend)``."""
        unit = " mm" if self.field.endswith("_mm") or self.param.endswith("_mm") else ""
        shown = "n/a" if self.value is None else f"{self.value:.3g}{unit}"
        return f"{self.what} {shown} (limit {self.op} {self.limit:.3g}{unit}: {self.param} of {self.node})"


@dataclass
class RunResults:
    """Everything the run's summary, its JSON and its report say about the results."""

    results: list[ResultLine] = field(default_factory=list)
    limits: list[LimitCheck] = field(default_factory=list)
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def limits_met(self) -> bool:
        """True when no checked limit is exceeded (unmeasured values do not count)."""
        return all(c.ok is not False for c in self.limits)

    def as_json(self) -> dict[str, Any]:
        """A JSON-ready dict: results keyed by their blackboard entry, the limit checks, the values."""
        return {
            "results": {r.key: {"label": r.label, "text": r.text, "node": r.node, "skill": r.skill, **r.fields} for r in self.results},
            "limits": [asdict(c) for c in self.limits],
            "values": dict(self.values),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RunResults:
        """The results written by :meth:`as_json` (a journal's ``results`` record)."""
        lines = []
        for key, r in (data.get("results") or {}).items():
            fields = {k: v for k, v in r.items() if k not in ("label", "text", "node", "skill")}
            lines.append(
                ResultLine(key, str(r.get("label", key)), str(r.get("text", "")), str(r.get("node", "")), str(r.get("skill", "")), fields)
            )
        limits = [LimitCheck(**c) for c in data.get("limits") or []]
        return cls(lines, limits, dict(data.get("values") or {}))


def _plain(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | str) or (isinstance(v, float) and math.isfinite(v))


def collect_results(root: py_trees.behaviour.Behaviour, storage: Mapping[str, Any], changed: Collection[str]) -> RunResults:
    """The results of a run that has ended.

    Args:
        root: the mission tree (its nodes' statuses tell which writer ran).
        storage: the blackboard, entry name (with or without the leading ``/``) -> value.
        changed: the entries that differ from the start of the run (the others are no result).
    """
    bb = {k.lstrip("/"): v for k, v in storage.items()}
    changed = set(changed)
    paths = {id(b): p for p, b in T.node_paths(root).items()}
    # every declared result of every skill in the tree, by entry, in tree order
    writers: dict[str, list[tuple[Skill, Result]]] = {}
    written: set[str] = set()
    for b in root.iterate():
        if not isinstance(b, Skill):
            continue
        spec = type(b).spec
        written.update(resolve_keys(spec.writes, b.params, spec))
        for res in spec.results:
            for key in resolve_keys((res.key,), b.params, spec):
                writers.setdefault(key, []).append((b, res))
    out = RunResults()
    for key, cands in writers.items():
        if key not in changed or bb.get(key) is None:
            continue
        ran = [c for c in cands if c[0].status != Status.INVALID]
        node, res = (ran or cands)[-1]  # the last writer that ran holds the value
        spec = type(node).spec
        unless = resolve_keys((res.unless,), node.params, spec) if res.unless else []
        if any(u in changed and bb.get(u) is not None for u in unless):
            continue
        fields = result_fields(res, bb[key])
        path = paths.get(id(node), node.name)
        out.results.append(ResultLine(key, res.label, result_text(res, fields), path, spec.name, fields))
        for lim in res.limits:
            limit = node.params.get(lim.param)
            if limit is None or isinstance(limit, bool) or not isinstance(limit, int | float):
                continue
            value = fields.get(lim.field)
            val = float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None
            ok = None if val is None else lim.holds(val, float(limit))
            out.limits.append(LimitCheck(res.label, lim.what, lim.field, lim.op, val, float(limit), lim.param, path, ok))
    for key in sorted(changed - written):
        v = bb.get(key)
        if key in bb and _plain(v):
            out.values[key] = v
    return out


def results_lines(res: RunResults, width: int = 12) -> list[str]:
    """The summary's ``results`` and ``limits`` lines (empty when there is nothing to say)."""
    lines: list[str] = []
    if res.results or res.values:
        lines.append("results")
        for r in res.results:
            lines.append(f"  {r.label:<{width}} {r.text}")
        if res.values:
            shown = ", ".join(f"{k} = {_value_text(v)}" for k, v in res.values.items())
            lines.append(f"  {'values':<{width}} {shown}")
    if res.limits:
        bad = [c for c in res.limits if c.ok is False]
        unmeasured = sum(1 for c in res.limits if c.ok is None)
        n = len(res.limits)
        if bad:
            lines.append(f"limits    {len(bad)} of {n} NOT met: " + "; ".join(c.text() for c in bad))
        else:
            lines.append(f"limits    {n - unmeasured} of {n} met" + (f" ({unmeasured} not measured)" if unmeasured else ""))
    return lines


def _value_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return "null" if v is None else str(v)
