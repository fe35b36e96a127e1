"""Shared set-ups of the skill tests: the fake pack and clock around one skill, a blackboard client,
a stand-off pose with a defect record in front of it, a camera frame."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees

from skills.models.arm import Arm
from skills.models.insertion import fk_to_base
from skills.models.kinematics import forward_kinematics
from skills.pack.protocol import SCHEMA, CameraFrame
from skills.world import World
from tests.support.fakes import FakeClock, FakeEvents, FakeLink

S = py_trees.common.Status


def frame(camera: str, link: FakeLink) -> CameraFrame:
    return CameraFrame(
        schema=SCHEMA,
        camera=camera,
        sim_time_s=link.t,
        width=4,
        height=2,
        pixels=bytes(8),
        pose=list(np.eye(4).ravel()),
        fx=1.0,
        fy=1.0,
        cx=2.0,
        cy=1.0,
    )


def skill_env(
    arm: Arm, capture: bool = True, world: World | None = None, feed0_mm: float = 0.0, q0: np.ndarray | None = None
) -> tuple[FakeLink, FakeClock, FakeEvents, dict]:
    link = FakeLink(capture_fn=frame if capture else None, arm=arm, feed0_mm=feed0_mm, q0=q0)
    clock, events = FakeClock(0.02), FakeEvents()
    return link, clock, events, {"link": link, "clock": clock, "events": events, "arm": arm, "world": world, "executor": None}


def bb_client(*keys: str) -> py_trees.blackboard.Client:
    c = py_trees.blackboard.Client(name="test")
    for k in keys:
        c.register_key(key=k, access=py_trees.common.Access.WRITE)
    return c


def pose_and_defect(arm: Arm, depth: float = 0.4) -> tuple[np.ndarray, float, dict]:
    q = arm.zero_q()
    q[9:, 0] = 0.15
    q[9:, 1] = -0.1
    feed = 400.0
    tcp = fk_to_base(arm, forward_kinematics(arm, q).tcp_pose[:3, 3][None, :], feed)[0]
    # the edge 1 mm beyond the TCP along base x, span along z, chord along x
    d = {
        "depth_mm": depth,
        "length_mm": 1.0,
        "span_position": 0.5,
        "uncertainty_mm": 0.01,
        "edge_point_mm": (tcp + np.array([1.0, 0.0, 0.0])).tolist(),
        "span_dir": [0.0, 0.0, 1.0],
        "chord_dir": [1.0, 0.0, 0.0],
        "span_length_mm": 130.0,
    }
    return q, feed, d


def plan_path_skill(**params: object) -> Any:
    """A ``plan_path`` skill built from the registry with these parameters."""
    import skills.behaviours.plan_path  # noqa: F401  (registers the skill)
    from skills.behaviours.registry import _REGISTRY

    return _REGISTRY["plan_path"].cls("plan", **params)
