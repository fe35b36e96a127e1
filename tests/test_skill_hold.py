"""hold against the in-process fake pack: it holds the arm's pose and feed for its duration."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest

from skills.behaviours.hold import Hold
from skills.behaviours.motion import FEED_KEY, Q_KEY, spools_for
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_hold_holds_for_its_duration(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=100.0)
    b = _bb()
    q = arm.zero_q()
    q[5, 1] = 0.2
    b.set(Q_KEY, q)
    b.set(FEED_KEY, 100.0)
    h = Hold("hold", duration_s=1.0)
    h.setup(**kw)
    assert tick_tree(h, link, clock) == S.SUCCESS
    assert clock.t == pytest.approx(1.0)
    assert all(f == pytest.approx(100.0) for _t, _s, f in link.setpoints)
    assert np.allclose(link.setpoints[-1][1], spools_for(arm, q, 100.0))
