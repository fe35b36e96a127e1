"""tip_follow's camera correction on arrival: the blade registered in the tip cameras moves the TCP
onto its target however far the arm as built put it off (the model does not know where it is).

The arm's error is modelled as a rigid transform E of the whole tool pose (true = E @ model): the
cameras render the world from the true pose, the correction is computed from the model's, and
commanding the corrected configuration must put the true TCP on the target.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hw_sim.environment import SimEnvironment
from skills.behaviours.stereo import measure
from skills.behaviours.tip_follow import arrival_correction
from skills.models.insertion import tcp_pose_base
from skills.solvers.tool_path import exp_map


def _error(rot_deg: tuple[float, float, float], shift_mm: tuple[float, float, float]) -> np.ndarray:
    E = np.eye(4)
    E[:3, :3] = exp_map(np.radians(np.asarray(rot_deg, dtype=float)))
    E[:3, 3] = shift_mm
    return E


def test_the_camera_correction_puts_the_true_tcp_on_its_target(at_standoff: dict[str, Any], world: Any) -> None:
    arm = at_standoff["arm"]
    feed, q = at_standoff["record"][-1]
    target = tcp_pose_base(arm, q, feed)[:3, 3].copy()  # where tip-following meant the TCP to be
    env = SimEnvironment(world, arm, noise_dn=1.0)
    E = _error((0.2, -0.15, 0.1), (0.6, -0.8, 0.4))  # the arm as built: 1.1 mm and 0.27 deg off
    left = env.capture("left", E @ tcp_pose_base(arm, q, feed), 0.0)
    right = env.capture("right", E @ tcp_pose_base(arm, q, feed), 0.0)
    d = measure(left, right, world, "ipc_r1/00")
    assert d is not None
    corr = arrival_correction(arm, world, d, left, q, feed, target)
    true_before = (E @ np.append(target, 1.0))[:3]
    # the cameras see the tool as far off as it is
    assert abs(corr.error_mm - float(np.linalg.norm(true_before - target))) < 0.1
    assert corr.q is not None, corr.reason
    true_after = (E @ tcp_pose_base(arm, corr.q, feed))[:3, 3]
    assert np.linalg.norm(true_after - target) < 0.1
    assert corr.feed_mm == feed


def test_on_target_the_correction_leaves_the_tool_where_it_is(at_standoff: dict[str, Any], world: Any) -> None:
    arm = at_standoff["arm"]
    feed, q = at_standoff["record"][-1]
    T = tcp_pose_base(arm, q, feed)
    env = SimEnvironment(world, arm, noise_dn=1.0)
    left, right = env.capture("left", T, 0.0), env.capture("right", T, 0.0)
    d = measure(left, right, world, "ipc_r1/00")
    assert d is not None
    corr = arrival_correction(arm, world, d, left, q, feed, T[:3, 3].copy())
    assert corr.error_mm < 0.05
    assert corr.q is not None
    assert np.linalg.norm(tcp_pose_base(arm, corr.q, feed)[:3, 3] - T[:3, 3]) < 0.05
