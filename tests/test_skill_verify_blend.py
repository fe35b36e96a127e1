"""verify_blend against the fake pack with a fake measurement: the measured profile against
the blend's plan, within or beyond the error allowed."""

from __future__ import annotations

import numpy as np
import pytest

import skills.behaviours.inspect
import skills.behaviours.stereo
from skills.behaviours.verify_blend import VerifyBlend
from skills.models import blendplan as bp
from skills.models.arm import Arm
from skills.world import World
from tests.support.fakes import tick_tree
from tests.support.skill_env import S
from tests.support.skill_env import bb_client as _bb
from tests.support.skill_env import measured_defect as _defect
from tests.support.skill_env import skill_env as _env


@pytest.mark.parametrize(("offset", "ok"), [(0.01, True), (0.05, False)])
def test_verify_blend_against_the_plan(arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, offset: float, ok: bool) -> None:
    plan = bp.plan_blend(0.8, 3.0, 0.6, ratio=4.0, cleanup_margin_mm=0.1)
    u = np.linspace(-3.0, 3.0, 61)  # mm from the blend's centre, at 0.6 of the 130 mm span
    depth = bp.arc_depth_mm(plan, u) + offset * (np.abs(u) < 1.0)
    measured = _defect(plan.depth_mm + offset, plan.length_mm, 0.6, 0.01, profile_w_mm=u + 0.6 * 130.0, profile_depth_mm=depth)
    monkeypatch.setattr(skills.behaviours.stereo, "measure_defect", lambda *a, **k: measured)
    link, clock, _ev, kw = _env(arm, world=world)
    b = _bb("blend_result", "defect", "blend_verified", "blend_error_mm")
    b.set("blend_result", plan.as_dict())
    b.set("defect", {"span_length_mm": 130.0, "blade": "ipc_r1/00"})
    sk = VerifyBlend("verify", max_error_mm=0.02)
    sk.setup(**kw)
    status = tick_tree(sk, link, clock)
    assert b.get("blend_error_mm") == pytest.approx(offset)
    if ok:
        assert status == S.SUCCESS and b.get("blend_verified") is True
    else:
        assert status == S.FAILURE and "profile error 0.050 mm exceeds 0.02 mm" in sk.failure_reason
        assert b.get("blend_verified") is False
