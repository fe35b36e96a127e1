"""uncoil against the in-process fake pack: the feed out, the record, the exit-residual guard, and the real S-bend solver."""

from __future__ import annotations

import types

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY
from skills.behaviours.uncoil import Uncoil
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_uncoil_feeds_out_and_records(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    u = Uncoil("uncoil", feed_mm=20.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock) == S.SUCCESS, u.failure_reason
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(20.0)
    assert [f for f, _q in b.get(RECORD_KEY)] == pytest.approx([0.0, 5.0, 10.0, 15.0, 20.0])
    assert fake_solvers.sbend_calls == pytest.approx([5.0, 10.0, 15.0, 20.0])
    # 20 mm at 2 mm/s = 10 s
    assert clock.t == pytest.approx(10.0, abs=0.5)
    assert link.feed == pytest.approx(20.0, abs=0.05 + 1e-9)


def test_uncoil_fails_on_exit_residual_and_stops_before(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm, feed0_mm=890.0)
    b = _bb()
    b.set(Q_KEY, arm.zero_q())
    b.set(FEED_KEY, 890.0)
    u = Uncoil("uncoil", feed_mm=920.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock) == S.FAILURE
    assert "exit residual exit_angle_rad" in u.failure_reason and "900.0 mm" in u.failure_reason
    assert max(f for _t, _s, f in link.setpoints) <= 895.0 + 1e-9


def test_uncoil_with_the_real_sbend_solver(arm: Arm) -> None:
    """Straight until two sections are out of the guide, then the S-bend cancels the exit error."""
    from skills.models.drum import exit_error
    from skills.solvers.sbend import exit_residuals, sbend_sections

    link, clock, _ev, kw = _env(arm)
    u = Uncoil("uncoil", feed_mm=120.0, step_mm=10.0)
    u.setup(**kw)
    assert tick_tree(u, link, clock, max_ticks=20000) == S.SUCCESS, u.failure_reason
    b = _bb()
    rec = b.get(RECORD_KEY)
    straight = [q for f, q in rec if f < 100.0 - 1e-9]
    assert all(np.allclose(q, 0.0) for q in straight)
    q_end = b.get(Q_KEY)
    assert np.abs(q_end).max() > 1e-4  # the S-bend is there
    res = exit_residuals(arm, 120.0, q_end, sbend_sections(arm, 120.0)[1])
    before = exit_error(arm, 120.0)
    assert max(res["dx_mm"], res["dz_mm"]) < 0.05 < max(abs(before.dy_mm), abs(before.dz_mm))
