"""tip_follow against the in-process fake pack with fake solvers: one step computed at a time,
the drift and tension guards failing before a bad step is sent, exactly one path source, and
following a path that plan_path left on the blackboard (``path_key``)."""

from __future__ import annotations

import sys
import types

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY, RECORD_KEY
from skills.behaviours.tip_follow import TipFollow
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import FakeFollower
from tests.support.motion import motion_bb as _bb
from tests.support.motion import motion_env as _env

S = py_trees.common.Status


def _put(key: str, value: object) -> None:
    c = py_trees.blackboard.Client(name="planner")
    c.register_key(key=key, access=py_trees.common.Access.WRITE)
    c.set(key, value)


def _spline_free_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fake skills.models.paths (from the fixture) gets a path_from_points that keeps the points."""
    paths = sys.modules["skills.models.paths"]
    monkeypatch.setattr(paths, "path_from_points", lambda pts, source="": types.SimpleNamespace(dense_mm=np.asarray(pts)), raising=False)


def test_follows_the_planned_path_on_the_blackboard(arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    _spline_free_paths(monkeypatch)
    x = np.linspace(0.0, 30.0, 151)
    _put("planned_path", {"points_mm": np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]), "length_mm": 30.0})
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_key="planned_path")
    t.setup(**kw)
    status = tick_tree(t, link, clock)
    assert status == S.SUCCESS, t.failure_reason
    assert _bb().get(FEED_KEY) == pytest.approx(30.0)


def test_fails_clearly_without_a_planned_path(arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    _spline_free_paths(monkeypatch)
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_key="planned_path")
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "no planned path on the blackboard at 'planned_path' (run plan_path first)" in t.failure_reason
    assert not link.setpoints


def test_path_key_and_path_file_together_are_refused(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_key="planned_path", path_file="p_40.yaml")
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "exactly one of" in t.failure_reason


def test_tip_follow_streams_one_step_at_a_time(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_40.yaml")
    t.setup(**kw)
    pending: list[int] = []
    status = tick_tree(t, link, clock, on_tick=lambda i: pending.append(t.streamer.pending if t.streamer else 0))
    assert status == S.SUCCESS, t.failure_reason
    assert max(pending) <= TipFollow.lookahead  # one step computed at a time, a few ahead at most
    f = FakeFollower.instances[-1]
    assert f.calls == 20
    b = _bb()
    assert b.get(FEED_KEY) == pytest.approx(40.0)
    assert len(b.get(RECORD_KEY)) == 21
    assert ev.scalars["drift_mm"][0] == pytest.approx(0.5)
    assert clock.t == pytest.approx(20.0, abs=0.5)


def test_tip_follow_drift_guard_fails_before_the_step(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    FakeFollower.drift_at = 10.0
    t = TipFollow("nav", path_file="p_40.yaml", drift_limit_mm=10.0)
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "drift 20.0 mm at 10.0 mm of insertion exceeds the 10 mm bound" in t.failure_reason
    assert max(f for _t, _s, f in link.setpoints) <= 8.0 + 1e-9


def test_tip_follow_tension_guard(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav", path_file="p_40.yaml")
    t.setup(**kw)

    def over(i: int) -> None:
        if i == 100:
            link.extra_tension_n[13] = 200.0

    assert tick_tree(t, link, clock, on_tick=over) == S.FAILURE
    assert "cable 13 (section 4) tension" in t.failure_reason


def test_tip_follow_needs_one_source(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    link, clock, _ev, kw = _env(arm)
    t = TipFollow("nav")
    t.setup(**kw)
    assert tick_tree(t, link, clock) == S.FAILURE
    assert "exactly one of" in t.failure_reason
