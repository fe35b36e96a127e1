"""spindle against the in-process fake pack: it waits for the speed, refuses over the limit, times out."""

from __future__ import annotations

import py_trees

from skills.behaviours.spindle import SpindleSkill
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_spindle_waits_for_speed_and_refuses_over_limit(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    sp = SpindleSkill("spin", on=True, rpm=8000.0)
    sp.setup(**kw)
    assert tick_tree(sp, link, clock) == S.SUCCESS
    assert link.spindle_rpm >= 0.95 * 8000 and clock.t > 0.3
    bad = SpindleSkill("spin2", on=True, rpm=20000.0)
    bad.setup(**kw)
    assert tick_tree(bad, link, clock) == S.FAILURE
    assert "above the spindle's limit" in bad.failure_reason


def test_spindle_times_out_when_it_does_not_spin(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    link.spinup_s = 1e9  # never gets there
    sp = SpindleSkill("spin", on=True, rpm=8000.0, timeout_s=1.0)
    sp.setup(**kw)
    assert tick_tree(sp, link, clock) == S.FAILURE
    assert "not 8000 rpm" in sp.failure_reason
