"""Uncoil S-bend: the two sections out of the guide cancel the coil's exit error (eq. 23-25 goals)."""

from __future__ import annotations

import numpy as np
import pytest

from skills.models import drum, kinematics
from skills.models.arm import Arm
from skills.solvers.sbend import sbend_sections, solve_sbend


@pytest.mark.parametrize("feed", [100.0, 300.0, 500.0, 700.0, 900.0])
def test_sbend_meets_the_goals(arm: Arm, feed: float) -> None:
    q, r = solve_sbend(arm, feed, arm.zero_q())
    assert r["ok"], r["reason"]
    assert r["dx_mm"] <= 0.05 and r["dz_mm"] <= 0.05
    assert r["wx_rad"] <= 1e-3 and r["wz_rad"] <= 1e-3
    assert r["objective"] == pytest.approx(r["dx_mm"] + r["dz_mm"] + 100 * r["wx_rad"] + 100 * r["wz_rad"])
    # there was an error to correct, and only the two S-bend sections moved
    assert r["before"]["objective"] > 0.5
    k1, k2 = r["sections"]
    moved = np.flatnonzero(np.abs(q).sum(axis=1) > 0)
    assert set(moved) <= {k1, k2} and len(moved) >= 1


def test_arm_beyond_the_sbend_lies_on_the_exit_line(arm: Arm) -> None:
    feed = 500.0
    q, r = solve_sbend(arm, feed, arm.zero_q())
    T = drum.exit_transform(arm, feed)
    bb = kinematics.forward_kinematics(arm, q).backbone_mm.copy()
    bb[:, 0] -= arm.total_length_mm - feed
    bb = bb @ T[:3, :3].T + T[:3, 3]
    _idx, s = kinematics.backbone_layout(arm)
    k2 = r["sections"][1]
    beyond = s >= arm.section_starts_mm[k2] + arm.section_lengths_mm[k2]
    assert np.abs(bb[beyond, 1:]).max() < 0.05  # y, z on the line all the way to the tip


def test_held_sections_keep_their_pose(arm: Arm) -> None:
    q0 = arm.zero_q()
    q0[11] = [0.2, -0.1]
    q, r = solve_sbend(arm, 600.0, q0)
    assert r["ok"]
    np.testing.assert_allclose(q[11], [0.2, -0.1])


def test_too_little_out_fails_clearly(arm: Arm) -> None:
    assert sbend_sections(arm, 60.0) is None
    q, r = solve_sbend(arm, 60.0, arm.zero_q())
    assert not r["ok"] and "fewer than two sections" in r["reason"] and "60.0 mm" in r["reason"]
    np.testing.assert_allclose(q, 0.0)
    _q, r = solve_sbend(arm, float("nan"), arm.zero_q())
    assert not r["ok"] and "outside" in r["reason"]
