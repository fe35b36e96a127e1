"""The skill registry: mission-file name -> skill class, parameters, blackboard use.

The one place the mission schema comes from. Each skill module registers its class with
:func:`register`, declaring typed parameters (with units and ranges), the blackboard entries
it reads and writes, a one-paragraph doc and an example. The executive's validator, the tree
builder and the generated ``docs/missions.md`` all read this registry; nothing else lists
skills or their parameters.

A blackboard name written as ``"{param}"`` means "the value of that parameter", so a
mission can rename an entry (``inspect`` writes ``{defect_key}``, default ``defect``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Param", "SkillSpec", "register", "get", "all_skills", "REQUIRED", "resolve_keys"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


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

    @property
    def required(self) -> bool:
        """True when the mission must give this parameter."""
        return self.default is REQUIRED


@dataclass(frozen=True)
class SkillSpec:
    """What the registry knows about one skill."""

    name: str
    cls: type
    doc: str
    params: tuple[Param, ...]
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    example: Mapping[str, Any] = field(default_factory=dict)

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
) -> Callable[[type], type]:
    """Class decorator: register a skill under its mission-file ``name``.

    The class docstring's first paragraph becomes the skill's doc.
    """

    def deco(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name].cls is not cls:
            raise ValueError(f"skill {name!r} is registered twice ({_REGISTRY[name].cls.__name__}, {cls.__name__})")
        doc = (cls.__doc__ or "").strip().split("\n\n")[0]
        doc = " ".join(line.strip() for line in doc.splitlines())
        spec = SkillSpec(name=name, cls=cls, doc=doc, params=params, reads=reads, writes=writes, example=dict(example or {}))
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
