"""The skill registry: mission-file name -> skill class, parameters, blackboard use.

The one place the mission schema comes from. Each skill module registers its class with
:func:`register`, declaring typed parameters (with units and ranges), the blackboard entries
it reads and writes, a one-paragraph doc and an example. The executive's validator, the tree
builder and the generated ``docs/missions.md`` all read this registry; nothing else lists
skills or their parameters.

A blackboard name written as ``"{param}"`` means "the value of that parameter", so a
mission can rename an entry (``inspect`` writes ``{defect_key}``, default ``defect``).

What the validator can check before anything moves is declared here too: a parameter that
names something of the world (``names="blade"``: a ``<row>/<index>`` the world has;
``names="target"``: a ``plan_path`` target, parsed and resolved in the world) or is bounded by
the robot file (``robot_max="end_effector.spindle_max_rpm"``), and the fields of the mapping a
skill writes to an entry (``fields={"{defect_key}": ("depth_mm", ...)}``), so that
``defect.depth_mmm`` in an expression is refused with the fields there are.

A skill also declares how the entries it writes read as the run's results (:class:`Result`):
a line in words for the operator, the fields scripts get (``onwing run --json``) and the
limits each field is checked against (a parameter of the skill). The run's summary and its
report print only what is declared here, never a blackboard value's repr.
"""

from __future__ import annotations

import importlib
import math
import string
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "Param",
    "Result",
    "Limit",
    "SkillSpec",
    "register",
    "get",
    "all_skills",
    "REQUIRED",
    "resolve_keys",
    "resolve_fields",
    "result_fields",
    "result_text",
    "NAMES",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

#: what a parameter's value may name (Param.names): the validator resolves it in the mission's world
NAMES = {
    "blade": "a blade (or vane) of the world, <row>/<index>",
    "target": "a plan_path target (skills.planning.parse_target), resolved in the world",
}


@dataclass(frozen=True)
class Param:
    """A typed skill parameter.

    Attributes:
        name: key in the mission file.
        type: one of float, int, str, bool, list (a list of numbers), dict.
        doc: one line, with the unit where one applies.
        unit: unit written in the name and doc ("mm", "deg", "mm/s", "g", "s", "rpm", "").
        default: REQUIRED or a default value.
        minimum, maximum: inclusive range for numbers (and list items).
        choices: allowed values for str parameters.
        file: True if the value is a path that must exist (relative to the mission file).
        length: required length for list parameters.
        names: what the value names in the world (a key of :data:`NAMES`; "" for nothing).
        robot_max: dotted attribute of the robot (:class:`skills.models.arm.Arm`) the value may
            not exceed, e.g. ``end_effector.spindle_max_rpm`` ("" for none).
    """

    name: str
    type: type
    doc: str
    unit: str = ""
    default: Any = REQUIRED
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    file: bool = False
    length: int | None = None
    names: str = ""
    robot_max: str = ""

    def __post_init__(self) -> None:
        if self.names and self.names not in NAMES:
            raise ValueError(f"parameter {self.name!r}: names={self.names!r} is not one of {', '.join(NAMES)}")

    @property
    def required(self) -> bool:
        """True when the mission must give this parameter."""
        return self.default is REQUIRED


@dataclass(frozen=True)
class Limit:
    """A result field checked against the skill parameter that holds its limit.

    Attributes:
        field: the result's field (``depth_mm``).
        op: ``"<="`` (the field may not exceed the limit) or ``">="`` (may not fall below it).
        param: the skill's parameter holding the limit (``limit_depth_mm``); a parameter left
            unset (None) is no limit.
        what: what is limited, in words (``blend depth``).
    """

    field: str
    op: str
    param: str
    what: str

    def holds(self, value: float, limit: float) -> bool:
        """True when ``value`` is within ``limit``."""
        return value <= limit if self.op == "<=" else value >= limit


@dataclass(frozen=True)
class Result:
    """How a blackboard entry a skill writes reads as one of the run's results.

    Attributes:
        key: the entry (``"{param}"``: the value of that parameter, as in ``writes``).
        label: the result's name in the summary and the report (``defect``).
        text: the line in words, a ``str.format`` template over the fields
            (``"{depth_mm:.2f} mm deep"``); a missing or non-finite value reads ``n/a``.
        fields: the entry's fields given to scripts and the report, units in their names. A
            mapping entry gives ``entry[name]``; ``a.b`` reads ``entry[a][b]`` and is named
            ``b``; an entry that is a plain number, string or bool is its own field, named as
            the entry's key.
        limits: the fields checked against the skill's parameters.
        unless: the result is not shown when this entry holds a value (a later result
            supersedes it: the blend made supersedes the blend planned).
    """

    key: str
    label: str
    text: str
    fields: tuple[str, ...]
    limits: tuple[Limit, ...] = ()
    unless: str = ""

    def field_names(self) -> tuple[str, ...]:
        """The fields' names (the last part of a dotted field)."""
        return tuple(f.rsplit(".", 1)[-1] for f in self.fields)


@dataclass(frozen=True)
class SkillSpec:
    """What the registry knows about one skill.

    Attributes:
        fields: for entries the skill writes (named as in ``writes``), the fields of the
            mapping it writes there; entries not listed are not checked.
        example: the skill as written in a mission file, ``{name: {parameter: value}}``.
    """

    name: str
    cls: type
    doc: str
    params: tuple[Param, ...]
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    example: Mapping[str, Any] = field(default_factory=dict)
    fields: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    results: tuple[Result, ...] = ()

    def param(self, name: str) -> Param | None:
        """The parameter called ``name``, or None."""
        return next((p for p in self.params if p.name == name), None)


_REGISTRY: dict[str, SkillSpec] = {}


def register(
    name: str,
    *,
    params: tuple[Param, ...] = (),
    reads: tuple[str, ...] = (),
    writes: tuple[str, ...] = (),
    example: Mapping[str, Any] | None = None,
    fields: Mapping[str, tuple[str, ...]] | None = None,
    results: tuple[Result, ...] = (),
) -> Callable[[type], type]:
    """Class decorator: register a skill under its mission-file ``name``.

    The class docstring's first paragraph becomes the skill's doc. ``example`` is the node as
    written in a mission file (``{name: {...}}``); ``fields`` maps entries of ``writes`` to the
    fields of the mapping written there; ``results`` say how its entries read as the run's results.

    Raises:
        ValueError: a second class under the same name, an example that is not ``{name:
            {...}}``, fields for an entry the skill does not write, or a result declared wrongly
            (its entry not among ``writes``, its text naming a field it does not declare, a limit
            on an undeclared field or parameter).
    """
    if example is not None and not (len(example) == 1 and isinstance(example.get(name), Mapping)):
        raise ValueError(f"skill {name!r}: the example must be the node as written in a mission, {{{name!r}: {{...}}}}, got {example!r}")
    for key in fields or {}:
        if key not in writes:
            raise ValueError(f"skill {name!r}: fields declared for {key!r}, which it does not write ({', '.join(writes) or 'nothing'})")

    def deco(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name].cls is not cls:
            raise ValueError(f"skill {name!r} is registered twice ({_REGISTRY[name].cls.__name__}, {cls.__name__})")
        for res in results:
            _check_result(name, res, params, writes, fields or {})
        doc = (cls.__doc__ or "").strip().split("\n\n")[0]
        doc = " ".join(line.strip() for line in doc.splitlines())
        spec = SkillSpec(
            name=name,
            cls=cls,
            doc=doc,
            params=params,
            reads=reads,
            writes=writes,
            example=dict(example or {name: {}}),
            fields={k: tuple(v) for k, v in (fields or {}).items()},
            results=tuple(results),
        )
        _REGISTRY[name] = spec
        cls.spec = spec  # type: ignore[attr-defined]
        return cls

    return deco


def all_skills() -> dict[str, SkillSpec]:
    """Every registered skill (importing the catalogue of skill modules first)."""
    importlib.import_module("skills.behaviours.catalog")
    return dict(sorted(_REGISTRY.items()))


def get(name: str) -> SkillSpec | None:
    """The spec of skill ``name``, or None."""
    return all_skills().get(name)


def resolve_keys(keys: tuple[str, ...], params: Mapping[str, Any], spec: SkillSpec) -> list[str]:
    """Blackboard names with ``{param}`` placeholders replaced by the parameter values."""
    out = []
    for k in keys:
        if k.startswith("{") and k.endswith("}"):
            pname = k[1:-1]
            val = params.get(pname)
            if val is None:
                p = spec.param(pname)
                val = None if p is None or p.required else p.default
            if val is None or val == "":
                continue
            out.append(str(val))
        else:
            out.append(k)
    return out


def resolve_fields(params: Mapping[str, Any], spec: SkillSpec) -> dict[str, tuple[str, ...]]:
    """The declared fields of what the skill writes, by blackboard name (placeholders resolved)."""
    out = {}
    for key, names in spec.fields.items():
        resolved = resolve_keys((key,), params, spec)
        if resolved:
            out[resolved[0]] = names
    return out


def _check_result(
    skill: str, res: Result, params: tuple[Param, ...], writes: tuple[str, ...], fields: Mapping[str, tuple[str, ...]]
) -> None:
    """Raise ValueError when ``res`` cannot be read or checked as declared."""
    where = f"skill {skill!r}, result {res.label!r}"
    if res.key not in writes:
        raise ValueError(f"{where}: entry {res.key!r} is not among the skill's writes {writes}")
    known = fields.get(res.key)
    if known is not None:
        unknown = [f for f in res.fields if f.split(".", 1)[0] not in known]
        if unknown:
            raise ValueError(f"{where}: fields {unknown} are not among the fields declared for {res.key!r} {list(known)}")
    names = set(res.field_names())
    for _lit, fname, _spec, _conv in string.Formatter().parse(res.text):
        if fname is not None and fname not in names:
            raise ValueError(f"{where}: the text names {{{fname}}}, which is not among its fields {sorted(names)}")
    pnames = {p.name for p in params}
    for lim in res.limits:
        if lim.field not in names or lim.param not in pnames or lim.op not in ("<=", ">="):
            raise ValueError(f"{where}: limit {lim} needs a declared field, a parameter of the skill and op '<=' or '>='")


def _plain(v: Any) -> Any:
    """A field's value as JSON takes it: numbers, strings, bools and None (a non-finite number is None)."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def result_fields(res: Result, value: Any) -> dict[str, Any]:
    """The declared fields of an entry's ``value``, JSON-ready (a field it lacks is None).

    Only numbers, strings and bools come out: a field holding an array or a mapping is None.
    """
    out: dict[str, Any] = {}
    for f, name in zip(res.fields, res.field_names()):
        if isinstance(value, Mapping):
            v: Any = value
            for part in f.split("."):
                v = v.get(part) if isinstance(v, Mapping) else None
        else:
            v = value if f == res.key else None
        out[name] = _plain(v)
    return out


class _Words(string.Formatter):
    """``str.format`` where a missing, None or non-finite value reads ``n/a``."""

    def get_value(self, key: int | str, args: Any, kwargs: Any) -> Any:
        return kwargs.get(key) if isinstance(key, str) else super().get_value(key, args, kwargs)

    def format_field(self, value: Any, format_spec: str) -> str:
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "n/a"
        try:
            return super().format_field(value, format_spec)
        except (TypeError, ValueError):
            return str(value)


def result_text(res: Result, fields: Mapping[str, Any]) -> str:
    """The result's line in words from its fields (:func:`result_fields`)."""
    return _Words().format(res.text, **fields)
