"""endoscope against the in-process fake pack with fake solvers: nudges turn the heading, a malformed one fails."""

from __future__ import annotations

import types

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY
from skills.models.arm import Arm
from tests.support.fakes import tick_tree
from tests.support.motion import FakeFollower, motion_bb, motion_env

S = py_trees.common.Status
_env, _bb = motion_env, motion_bb


def test_apply_nudge_turns_the_heading() -> None:
    from skills.behaviours.endoscope import apply_nudge

    h = apply_nudge(np.array([1.0, 0.0, 0.0]), np.radians(90.0), 0.0)
    assert h == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    h = apply_nudge(np.array([1.0, 0.0, 0.0]), 0.0, np.radians(30.0))
    assert h == pytest.approx([np.cos(np.radians(30)), 0.0, -0.5], abs=1e-12)


def test_endoscope_consumes_nudges_and_advances(arm: Arm, fake_solvers: types.SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    from skills.behaviours.endoscope import NUDGE_KEY, Endoscope

    headings: list[np.ndarray] = []
    orig = FakeFollower.extend_straight

    def spy(self: FakeFollower, heading: np.ndarray, length_mm: float) -> None:
        headings.append(np.asarray(heading).copy())
        orig(self, heading, length_mm)

    monkeypatch.setattr(FakeFollower, "extend_straight", spy)
    link, clock, _ev, kw = _env(arm)
    b = py_trees.blackboard.Client(name="remote")
    b.register_key(key=NUDGE_KEY, access=py_trees.common.Access.WRITE)
    b.register_key(key="endoscope_heading", access=py_trees.common.Access.WRITE)
    b.set(NUDGE_KEY, None)
    e = Endoscope("scope", length_mm=30.0, advance_mm=10.0)
    e.setup(**kw)

    def nudge(i: int) -> None:
        if i == 100:  # during the first advance
            b.set(NUDGE_KEY, {"yaw_rad": float(np.radians(10.0)), "pitch_rad": 0.0, "seq": 1})

    assert tick_tree(e, link, clock, on_tick=nudge) == S.SUCCESS, e.failure_reason
    assert e.n_nudges == 1 and b.get(NUDGE_KEY) is None
    assert len(headings) == 3
    assert headings[0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    yaw = np.degrees(np.arctan2(headings[-1][1], headings[-1][0]))
    assert yaw == pytest.approx(10.0, abs=1e-6)
    assert _bb().get(FEED_KEY) == pytest.approx(30.0)


def test_endoscope_rejects_a_malformed_nudge(arm: Arm, fake_solvers: types.SimpleNamespace) -> None:
    from skills.behaviours.endoscope import NUDGE_KEY, Endoscope

    link, clock, _ev, kw = _env(arm)
    b = py_trees.blackboard.Client(name="remote")
    b.register_key(key=NUDGE_KEY, access=py_trees.common.Access.WRITE)
    b.set(NUDGE_KEY, {"yaw_rad": "left"})
    e = Endoscope("scope", length_mm=30.0)
    e.setup(**kw)
    assert tick_tree(e, link, clock) == S.FAILURE
    assert "yaw_rad and pitch_rad numbers" in e.failure_reason
