"""classify: each surveyed blade decided serviceable / blend / reject against the limits, on the
conservative side of the measurement (depth and length plus their uncertainty); bad limits and
a missing survey refused with the reason."""

from __future__ import annotations

import pytest

from skills.behaviours.classify import BladeLimits, Classify, classify_entry
from skills.behaviours.motion import Report
from tests.support.fakes import FakeClock, FakeEvents
from tests.support.skill_env import S, bb_client

LIM = BladeLimits(0.25, 3.0, 1.5, 10.0, 0.1, 0.9)


def _e(depth: float | None, length: float = 2.0, span: float = 0.5, unc: float = 0.02) -> dict:
    if depth is None:
        return {"blade": "ipc_r1/00", "kind": None, "depth_mm": None, "length_mm": None, "span_position": None, "uncertainty_mm": None}
    return {"blade": "ipc_r1/00", "kind": "notch", "depth_mm": depth, "length_mm": length, "span_position": span, "uncertainty_mm": unc}


@pytest.mark.parametrize(
    ("entry", "decision", "why"),
    [
        (_e(None), "serviceable", "no defect seen"),
        (_e(0.2, 2.0), "serviceable", "within the serviceable limits"),
        (_e(0.24, 2.0, unc=0.02), "blend", "blend-repairable"),  # 0.24 + 0.02 > 0.25: not certainly serviceable
        (_e(0.8, 3.0), "blend", "blend-repairable"),
        (_e(1.49, 3.0, unc=0.02), "reject", "beyond the blend limit of 1.5 mm"),
        (_e(0.8, 12.0), "reject", "long: beyond the blend limit of 10 mm"),
        (_e(0.8, 3.0, span=0.95), "reject", "outside the blendable band"),
    ],
)
def test_decisions_against_the_limits(entry: dict, decision: str, why: str) -> None:
    d, w = classify_entry(entry, LIM)
    assert d == decision and why in w


def test_contradictory_limits_are_refused() -> None:
    with pytest.raises(ValueError, match="must not exceed the blend limits"):
        BladeLimits(2.0, 3.0, 1.5, 10.0, 0.1, 0.9)
    with pytest.raises(ValueError, match="span band"):
        BladeLimits(0.2, 3.0, 1.5, 10.0, 0.9, 0.1)


def test_the_skill_classifies_a_survey_and_counts() -> None:
    bb = bb_client("survey")
    bb.set("survey", Report(stage="ipc_r1", blades=[_e(None), _e(0.8), _e(1.8)]))
    c = Classify("classify", blend_depth_mm=1.5)
    c.setup(clock=FakeClock(), events=FakeEvents())
    c.tick_once()
    assert c.status == S.SUCCESS
    sv = bb.get("survey")
    assert [b["decision"] for b in sv["blades"]] == ["serviceable", "blend", "reject"]
    assert (sv["n_blades"], sv["defects"], sv["serviceable"], sv["blend"], sv["reject"]) == (3, 2, 1, 1, 1)


def test_no_survey_fails_clearly() -> None:
    c = Classify("classify")
    c.setup(clock=FakeClock(), events=FakeEvents())
    c.tick_once()
    assert c.status == S.FAILURE and "no survey in 'survey' to classify" in c.failure_reason
