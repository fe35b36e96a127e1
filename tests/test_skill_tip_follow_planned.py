"""tip_follow along a path that plan_path left on the blackboard (``path_key``)."""

from __future__ import annotations

import sys
import types

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY
from skills.behaviours.tip_follow import TipFollow
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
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
