"""The motion skills' test set-up: the fake pack and clock around one skill, the blackboard client of
the motion entries, and fake solvers (tip-following, the uncoil S-bend, path files) that the
``fake_solvers`` fixture of the conftest puts in place of the real ones."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

import numpy as np
import py_trees
import pytest

from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY
from skills.models.arm import Arm
from tests.support.fakes import FakeClock, FakeEvents, FakeLink


def motion_env(arm: Arm, feed0_mm: float = 0.0, **kw: object) -> tuple[FakeLink, FakeClock, FakeEvents, dict]:
    link, clock, events = FakeLink(arm=arm, feed0_mm=feed0_mm), FakeClock(0.02), FakeEvents()
    return link, clock, events, {"link": link, "clock": clock, "events": events, "arm": arm, "world": None, "executor": None, **kw}


def motion_bb() -> py_trees.blackboard.Client:
    c = py_trees.blackboard.Client(name="test")
    for k in (Q_KEY, FEED_KEY, RECORD_KEY):
        c.register_key(key=k, access=py_trees.common.Access.WRITE)
    return c


@dataclass
class FakeStep:
    insertion_mm: float
    q: np.ndarray
    tip_mm: np.ndarray
    drift_mm: float
    tip_error_mm: float
    solve_ms: float
    ok: bool
    reason: str = ""


class FakeFollower:
    """Follows a straight path: q stays 0 except a tiny bend growing with insertion."""

    drift_at: float | None = None
    instances: list[FakeFollower] = []

    def __init__(self, arm: Arm, step_mm: float = 2.0, **_kw: object) -> None:
        self.arm, self.step = arm, step_mm
        self.calls = 0
        FakeFollower.instances.append(self)

    def start(self, points: np.ndarray | None, q0: np.ndarray, feed0_mm: float) -> None:
        self.q = np.asarray(q0, dtype=float).copy()
        self.feed = feed0_mm
        self.end = feed0_mm + (0.0 if points is None else float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()))

    def extend_straight(self, heading: np.ndarray, length_mm: float) -> None:
        self.end += length_mm

    def next(self) -> FakeStep | None:
        if self.feed >= self.end - 1e-9:
            return None
        self.calls += 1
        self.feed = min(self.feed + self.step, self.end)
        self.q[11, 0] = 1e-4 * self.feed
        drift = 20.0 if self.drift_at is not None and self.feed >= self.drift_at else 0.5
        return FakeStep(self.feed, self.q.copy(), np.zeros(3), drift, 0.1, 1.0, True)


def install_fake_solvers(monkeypatch: pytest.MonkeyPatch, tmp_path: object) -> types.SimpleNamespace:
    FakeFollower.drift_at = None
    FakeFollower.instances = []
    tf = types.ModuleType("skills.solvers.tip_follower")
    tf.TipFollower = FakeFollower  # type: ignore[attr-defined]
    un = types.ModuleType("skills.solvers.sbend")
    calls: list[float] = []

    def solve_sbend(arm: Arm, feed_mm: float, q_prev: np.ndarray) -> tuple[np.ndarray, dict]:
        calls.append(feed_mm)
        q = np.asarray(q_prev, dtype=float).copy()
        q[0, 0] = 1e-4 * feed_mm
        return q, {"exit_position_mm": 0.01, "exit_angle_rad": 1e-4 if feed_mm < 900 else 0.1}

    un.solve_sbend = solve_sbend  # type: ignore[attr-defined]
    un.sbend_sections = lambda arm, feed_mm: (0, 1)  # type: ignore[attr-defined]
    pk = types.ModuleType("skills.solvers")
    pk.__path__ = []  # type: ignore[attr-defined]
    paths = types.ModuleType("skills.models.paths")

    class Spec:
        def __init__(self, n: int) -> None:
            self.length_mm = float(n)

        @property
        def dense_mm(self) -> np.ndarray:
            x = np.linspace(0.0, self.length_mm, int(self.length_mm / 0.2) + 1)
            return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])

    paths.load_path = lambda p: Spec(int(str(p).split("_")[-1].split(".")[0]))  # type: ignore[attr-defined]
    for name, mod in (
        ("skills.solvers", pk),
        ("skills.solvers.tip_follower", tf),
        ("skills.solvers.sbend", un),
        ("skills.models.paths", paths),
    ):
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.delitem(sys.modules, "skills.solvers.retract_path", raising=False)
    return types.SimpleNamespace(sbend_calls=calls)
