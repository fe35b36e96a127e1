"""Retract: back out along the recorded insertion within the insertion's drift bound."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skills.models.arm import Arm
from skills.models.paths import load_path
from skills.solvers.retract_path import iter_retract, retract_steps
from skills.solvers.tip_follower import TipFollower

TRENT = Path(__file__).resolve().parents[1] / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


@pytest.fixture(scope="module")
def insertion(arm: Arm) -> list:
    return TipFollower(arm, 2.0).plan(load_path(TRENT).points_mm(2.0)[:251])


def test_retract_follows_the_insertion_back(arm: Arm, insertion: list) -> None:
    steps = retract_steps(arm, insertion)
    assert all(s.ok for s in steps)
    ins = np.array([s.insertion_mm for s in steps])
    assert ins[0] < insertion[-1].insertion_mm and ins[-1] == 0.0
    assert (np.diff(ins) < 0).all()
    assert max(s.drift_mm for s in steps) <= max(5.0, max(s.drift_mm for s in insertion) + 0.5)
    assert max(s.tip_error_mm for s in steps) <= 0.1
    np.testing.assert_allclose(steps[-1].q, 0.0)  # all back in the guide, straight
    # the way out is the way in: poses at the same feed agree
    by_feed = {round(s.insertion_mm, 6): s for s in insertion}
    for st in steps[::20]:
        ref = by_feed.get(round(st.insertion_mm, 6))
        if ref is not None:
            assert np.abs(st.backbone_mm - ref.backbone_mm).max() < 1.0


def test_retract_from_a_disturbed_pose(arm: Arm, insertion: list) -> None:
    q = insertion[-1].q.copy()
    q[-3:] += 0.05  # e.g. after machining with the last three sections
    steps = list(iter_retract(arm, insertion, q))
    assert all(s.ok for s in steps)
    assert steps[-1].insertion_mm == 0.0
    assert max(s.drift_mm for s in steps[3:]) <= 5.0


def test_empty_record_gives_no_steps(arm: Arm) -> None:
    assert retract_steps(arm, []) == []
