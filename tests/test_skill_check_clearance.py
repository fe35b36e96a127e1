"""check_clearance on the engine model: the clearance written and passed or failed against
``min_mm`` for the commanded pose, the pack's feed when none is commanded, and no world."""

from __future__ import annotations

from typing import Any

import pytest

from skills.behaviours.check_clearance import CheckClearance
from skills.behaviours.motion import FEED_KEY, Q_KEY
from skills.models.arm import Arm
from skills.world import World
from tests.support.fakes import tick_tree
from tests.support.skill_env import S
from tests.support.skill_env import bb_client as _bb
from tests.support.skill_env import skill_env as _env


def _check(arm: Arm, world: World | None, min_mm: float, feed0_mm: float = 0.0) -> tuple[CheckClearance, Any, Any]:
    link, clock, ev, kw = _env(arm, world=world, feed0_mm=feed0_mm)
    sk = CheckClearance("clear", min_mm=min_mm)
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) in (S.SUCCESS, S.FAILURE)
    return sk, link, ev


def test_the_commanded_pose_passes_above_the_margin_and_fails_below_it(arm: Arm, world: World, at_standoff: dict[str, Any]) -> None:
    feed, q = at_standoff["record"][-1]
    b = _bb(Q_KEY, FEED_KEY, "clearance_mm")
    b.set(Q_KEY, q)
    b.set(FEED_KEY, feed)
    ok, link, ev = _check(arm, world, 0.0)
    assert ok.status == S.SUCCESS, ok.failure_reason
    clear = b.get("clearance_mm")
    assert 0.0 < clear < 100.0, "at the stand-off the arm is near the blades"
    assert ev.scalars["clearance_mm"] == [pytest.approx(clear)]
    assert link.setpoints == [], "a condition: it never moves the arm"
    tight, _link, _ev = _check(arm, world, clear + 0.5)  # the same pose, a margin it does not have
    assert tight.status == S.FAILURE
    assert f"is {clear:.2f} mm from the engine (< {clear + 0.5:g} mm)" in tight.failure_reason


def test_without_a_commanded_pose_it_checks_a_straight_arm_at_the_packs_feed(arm: Arm, world: World) -> None:
    sk, _link, _ev = _check(arm, world, 0.0, feed0_mm=0.0)
    assert sk.status == S.SUCCESS, sk.failure_reason
    b = _bb("clearance_mm")
    at_zero = b.get("clearance_mm")
    assert at_zero > 0.0
    # the same straight arm 300 mm out would run into the annulus: the pack's feed is the one checked
    sk, _link, _ev = _check(arm, world, 0.0, feed0_mm=300.0)
    assert sk.status == S.FAILURE
    assert "to annulus/inner is" in sk.failure_reason and b.get("clearance_mm") < 0.0


def test_with_no_world_there_is_nothing_to_hit(arm: Arm) -> None:
    sk, _link, ev = _check(arm, None, 50.0)
    assert sk.status == S.SUCCESS and sk.feedback_message == "no world: nothing to hit"
    assert _bb("clearance_mm").get("clearance_mm") == 1e9
    assert "clearance_mm" not in ev.scalars
