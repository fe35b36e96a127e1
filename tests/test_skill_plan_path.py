"""plan_path: the planned path on the blackboard, the planner's reason on a failure (nothing
written), no world, a bad target (the planner itself is in ``tests/test_planning*.py``)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import py_trees
import pytest

from skills.models.arm import Arm
from skills.world import load_world
from tests.support.fakes import FakeEvents, InlineExecutor
from tests.support.skill_env import plan_path_skill


def test_skill_writes_the_planned_path_to_the_blackboard() -> None:
    arm, world = Arm.default(), load_world()
    sk = plan_path_skill(target="blade=ipc_r1/01 span=60%", check_follow=False)
    ev = FakeEvents()
    with ThreadPoolExecutor(max_workers=1) as pool:
        sk.setup(arm=arm, world=world, events=ev, executor=pool)
        sk.tick_once()
        assert sk.status == py_trees.common.Status.RUNNING
        for _ in range(2000):
            if sk.status != py_trees.common.Status.RUNNING:
                break
            pool.submit(lambda: None).result(timeout=30)
            sk.tick_once()
    assert sk.status == py_trees.common.Status.SUCCESS, sk.failure_reason
    entry = py_trees.blackboard.Blackboard.get("/planned_path")
    pts = entry["points_mm"]
    assert (
        pts.shape[1] == 3
        and np.allclose(pts[0], 0.0)
        and entry["length_mm"] == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum(), rel=1e-6)
    )
    assert entry["report"]["ok"] is True and "ipc_r1/01" in entry["target"]
    assert "planning/path" in ev.points_logged and "planning/min_clearance_mm" in ev.scalars


def test_skill_fails_with_the_planner_reason_and_writes_nothing() -> None:
    arm, world = Arm.default(), load_world()
    sk = plan_path_skill(target="blade=ipc_r2/06 span=50%", check_follow=False, path_key="p2")
    sk.setup(arm=arm, world=world, events=FakeEvents(), executor=InlineExecutor())
    sk.tick_once()
    assert sk.status == py_trees.common.Status.FAILURE
    assert "out of reach" in sk.failure_reason
    assert not py_trees.blackboard.Blackboard.exists("/p2")


def test_skill_without_a_world_fails_saying_so() -> None:
    sk = plan_path_skill(target="blade=ipc_r1/01 span=60%")
    sk.setup(arm=Arm.default(), world=None, events=FakeEvents(), executor=InlineExecutor())
    sk.tick_once()
    assert sk.status == py_trees.common.Status.FAILURE and "world" in sk.failure_reason


def test_skill_bad_target_fails_without_raising() -> None:
    sk = plan_path_skill(target="blade=nowhere/00 span=0.5", check_follow=False)
    sk.setup(arm=Arm.default(), world=load_world(), events=FakeEvents(), executor=InlineExecutor())
    sk.tick_once()
    assert sk.status == py_trees.common.Status.FAILURE and "bad target" in sk.failure_reason
