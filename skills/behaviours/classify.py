"""The ``classify`` skill: decide for each surveyed blade, against the mission's limits, serviceable, blend or reject.

The limits are the engine manual's for the blade (its leading-edge damage limits); the shipped
mission files hold placeholder figures for the mock-up, not a manual's. A decision is taken
on the conservative side of the measurement: the depth and length plus their uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import Report
from skills.behaviours.registry import Param, Result, register

__all__ = ["Classify", "BladeLimits", "classify_entry", "DECISIONS", "LIMIT_PARAMS", "limits_from_params", "summary_counts"]

DECISIONS = ("serviceable", "blend", "reject")


@dataclass(frozen=True)
class BladeLimits:
    """Leading-edge damage limits of one blade (mm; span positions 0 hub .. 1 tip).

    Attributes:
        serviceable_depth_mm, serviceable_length_mm: damage within both is left in service.
        blend_depth_mm, blend_length_mm: deeper or longer than these cannot be blended on the wing.
        blend_span_min, blend_span_max: a blend is allowed only with the damage's centre in this band.
    """

    serviceable_depth_mm: float
    serviceable_length_mm: float
    blend_depth_mm: float
    blend_length_mm: float
    blend_span_min: float
    blend_span_max: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.serviceable_depth_mm <= self.blend_depth_mm and 0.0 <= self.serviceable_length_mm <= self.blend_length_mm):
            raise ValueError(
                "the serviceable limits must not exceed the blend limits "
                f"(depth {self.serviceable_depth_mm:g} <= {self.blend_depth_mm:g} mm, length {self.serviceable_length_mm:g} <= {self.blend_length_mm:g} mm)"
            )
        if not 0.0 <= self.blend_span_min < self.blend_span_max <= 1.0:
            raise ValueError(
                f"the blend's span band {self.blend_span_min:g}..{self.blend_span_max:g} must lie within 0..1 and not be empty"
            )


def classify_entry(entry: Mapping[str, Any], lim: BladeLimits) -> tuple[str, str]:
    """(decision, why) for one blade's survey entry ``{kind, depth_mm, length_mm, span_position, uncertainty_mm}``."""
    if entry.get("kind") is None:
        return "serviceable", "no defect seen"
    d, length, unc = (float(entry.get(k) or 0.0) for k in ("depth_mm", "length_mm", "uncertainty_mm"))
    span = float(entry.get("span_position") or 0.0)
    if not all(math.isfinite(v) for v in (d, length, unc, span)):
        return "reject", "the measurement has no finite figures (inspect the blade by hand)"
    d_hi, l_hi = d + unc, length + unc
    if d_hi <= lim.serviceable_depth_mm and l_hi <= lim.serviceable_length_mm:
        return "serviceable", f"{d:.2f} mm deep, {length:.2f} mm long: within the serviceable limits"
    if d_hi > lim.blend_depth_mm:
        return "reject", f"{d:.2f} +- {unc:.2f} mm deep: beyond the blend limit of {lim.blend_depth_mm:g} mm"
    if l_hi > lim.blend_length_mm:
        return "reject", f"{length:.2f} +- {unc:.2f} mm long: beyond the blend limit of {lim.blend_length_mm:g} mm"
    if not lim.blend_span_min <= span <= lim.blend_span_max:
        return "reject", f"at {span:.0%} of the span: outside the blendable band {lim.blend_span_min:.0%}..{lim.blend_span_max:.0%}"
    return "blend", f"{d:.2f} mm deep, {length:.2f} mm long: blend-repairable"


#: the limit parameters (classify's; survey takes the same)
LIMIT_PARAMS = (
    Param(
        "serviceable_depth_mm",
        float,
        "damage up to this deep stays in service, mm (placeholder: the manual's figure)",
        unit="mm",
        default=0.25,
        minimum=0.0,
        maximum=10.0,
    ),
    Param("serviceable_length_mm", float, "and up to this long, mm (placeholder)", unit="mm", default=3.0, minimum=0.0, maximum=50.0),
    Param(
        "blend_depth_mm",
        float,
        "deeper than this cannot be blended: reject, mm (placeholder)",
        unit="mm",
        default=1.5,
        minimum=0.0,
        maximum=20.0,
    ),
    Param(
        "blend_length_mm",
        float,
        "longer than this cannot be blended: reject, mm (placeholder)",
        unit="mm",
        default=10.0,
        minimum=0.0,
        maximum=100.0,
    ),
    Param(
        "blend_span_min",
        float,
        "a blend only with the damage's centre above this span position (placeholder)",
        default=0.1,
        minimum=0.0,
        maximum=1.0,
    ),
    Param("blend_span_max", float, "and below this one (placeholder)", default=0.9, minimum=0.0, maximum=1.0),
)


def limits_from_params(p: Mapping[str, Any]) -> BladeLimits:
    """The :class:`BladeLimits` of a skill's parameters (raises ValueError when inconsistent)."""
    return BladeLimits(*(float(p[q.name]) for q in LIMIT_PARAMS))


def summary_counts(blades: list[Mapping[str, Any]]) -> dict[str, int]:
    """How many blades, defects and decisions of each kind a survey has."""
    out = {"n_blades": len(blades), "defects": sum(1 for b in blades if b.get("kind") is not None)}
    for d in DECISIONS:
        out[d] = sum(1 for b in blades if b.get("decision") == d)
    return out


@register(
    "classify",
    params=(*LIMIT_PARAMS, Param("survey_key", str, "blackboard entry of the survey to classify", default="survey")),
    reads=("{survey_key}",),
    writes=("{survey_key}",),
    example={"classify": {"blend_depth_mm": 1.5, "blend_length_mm": 10.0}},
    results=(
        Result(
            "{survey_key}",
            "survey",
            "{n_blades} blades, {defects} defects: {serviceable} serviceable, {blend} to blend, {reject} reject",
            ("n_blades", "defects", "serviceable", "blend", "reject", "stage", "blades"),
        ),
    ),
)
class Classify(Skill):
    """Decide for every blade of a survey: serviceable, blend or reject, against the limits given.

    A decision uses the measured depth and length plus their uncertainty (the conservative
    side). Reads and writes ``{survey_key}`` (default ``survey``): each entry of its ``blades`` gains ``decision``
    and ``why``, the summary its counts. Fails: no survey on the blackboard, or limits that
    contradict each other (serviceable beyond blend, an empty span band).
    """

    def update(self) -> py_trees.common.Status:
        key = str(self.params["survey_key"])
        try:
            lim = limits_from_params(self.params)
        except ValueError as exc:
            return self.fail(f"limits: {exc}")
        sv = self.bb.get(key) if self.bb.exists(key) else None
        if not isinstance(sv, Mapping) or not isinstance(sv.get("blades"), list):
            return self.fail(f"no survey in {key!r} to classify (run survey first)")
        out = Report(sv)
        entries = []
        for e in sv["blades"]:
            dec, why = classify_entry(e, lim)
            entries.append({**e, "decision": dec, "why": why})
        out["blades"] = entries
        out.update(summary_counts(entries))
        self.bb.set(key, out)
        c = summary_counts(entries)
        self.feedback_message = f"{c['serviceable']} serviceable, {c['blend']} to blend, {c['reject']} reject"
        self.log("info", f"{self.name}: {self.feedback_message}")
        return py_trees.common.Status.SUCCESS
