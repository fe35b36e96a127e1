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
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Param", "SkillSpec", "register", "get", "all_skills", "REQUIRED", "resolve_keys", "resolve_fields", "NAMES"]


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
) -> Callable[[type], type]:
    """Class decorator: register a skill under its mission-file ``name``.

    The class docstring's first paragraph becomes the skill's doc. ``example`` is the node as
    written in a mission file (``{name: {...}}``); ``fields`` maps entries of ``writes`` to the
    fields of the mapping written there.

    Raises:
        ValueError: a second class under the same name, an example that is not ``{name:
            {...}}``, or fields for an entry the skill does not write.
    """
    if example is not None and not (len(example) == 1 and isinstance(example.get(name), Mapping)):
        raise ValueError(f"skill {name!r}: the example must be the node as written in a mission, {{{name!r}: {{...}}}}, got {example!r}")
    for key in fields or {}:
        if key not in writes:
            raise ValueError(f"skill {name!r}: fields declared for {key!r}, which it does not write ({', '.join(writes) or 'nothing'})")

    def deco(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name].cls is not cls:
            raise ValueError(f"skill {name!r} is registered twice ({_REGISTRY[name].cls.__name__}, {cls.__name__})")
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
