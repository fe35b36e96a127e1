"""retract against the in-process fake pack: it retraces the insertion record with the spindle off, and refuses without one when bent."""

from __future__ import annotations

import types

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY
from skills.behaviours.retract import Retract
from skills.behaviours.tip_follow import TipFollow
from skills.behaviours.uncoil import Uncoil
from skills.models.arm import Arm
from tests.support.fakes import setup_tree, tick_tree
from tests.support.motion import motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_retract_retraces_the_record_with_spindle_off(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    root = py_trees.composites.Sequence(
        "m", memory=True, children=[Uncoil("u", feed_mm=10.0), TipFollow("t", path_file="p_16.yaml"), Retract("r")]
    )
    setup_tree(root, **kw)
    link.spindle(True, 5000.0)
    assert tick_tree(root, link, clock, max_ticks=20000) == S.SUCCESS, py_trees.display.unicode_tree(root, show_status=True)
    assert link.commands[-1] == "spindle False 0"
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(0.0)
    assert np.allclose(b.get(Q_KEY), 0.0)
    # on the way out the feeds visited are the recorded ones in reverse
    feeds = [f for _t, _s, f in link.setpoints]
    peak = int(np.argmax(feeds))
    out = feeds[peak:]
    assert all(a >= b_ - 1e-9 for a, b_ in zip(out, out[1:]))
    assert link.feed == pytest.approx(0.0, abs=0.05)
    assert len(b.get(RECORD_KEY)) == 1


def test_retract_refuses_without_record_when_bent(arm: Arm) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=300.0)
    b = _bb()
    q = arm.zero_q()
    q[3, 0] = 0.3
    b.set(Q_KEY, q)
    b.set(FEED_KEY, 300.0)
    r = Retract("r")
    r.setup(**kw)
    assert tick_tree(r, link, clock) == S.FAILURE
    assert "no insertion record" in r.failure_reason
