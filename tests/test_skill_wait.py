"""wait: it waits on the mission clock and sends nothing."""

from __future__ import annotations

import py_trees
import pytest

from skills.behaviours.wait import Wait
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_wait_uses_the_mission_clock(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm)
    w = Wait("wait", duration_s=3.0)
    w.setup(**kw)
    assert tick_tree(w, link, clock) == S.SUCCESS
    assert clock.t == pytest.approx(3.0)
    assert link.setpoints == []
