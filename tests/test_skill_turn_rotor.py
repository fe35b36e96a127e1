"""turn_rotor on the fake pack parked at the stage-1 stand-off, with the simulated turning tool:
a blade turned to the arm (and the world's blades with it), the interlock (refused with the arm
pushed into the stage's envelope, the tool sent nothing; the same turn done from the stand-off
is the positive control), a stall, a lost tool and no tool at all failing with their reasons."""

from __future__ import annotations

import math
from typing import Any

import pytest

from skills.behaviours.motion import FEED_KEY, Q_KEY
from skills.behaviours.turn_rotor import ROTOR_KEY, TurnRotor, envelope_intrusion_mm
from skills.world import load_world
from tests.support import REPO
from tests.support.fakes import FakeClock, FakeEvents, tick_tree
from tests.support.sim_missions import standoff_link
from tests.support.skill_env import S, bb_client
from tests.support.turning import attach_turning

WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"


def _run(at_standoff: dict, push_in_mm: float = 0.0, turning: bool = True, before: Any = None, **params: Any) -> tuple[Any, Any, Any]:
    link, bb0 = standoff_link(at_standoff, WORLD)
    tl = attach_turning(link) if turning else None
    arm = at_standoff["arm"]
    clock = FakeClock(0.04)
    skill = TurnRotor("turn", **params)
    skill.setup(link=link, clock=clock, events=FakeEvents(), arm=arm, world=load_world(WORLD), executor=None, turning=tl)
    bb = bb_client(Q_KEY, FEED_KEY, ROTOR_KEY)
    bb.set(Q_KEY, bb0[Q_KEY])
    bb.set(FEED_KEY, bb0[FEED_KEY] + push_in_mm)
    if before is not None:
        before(tl)
    status = tick_tree(skill, link, clock, max_ticks=3000)
    return status, skill, (tl, link, bb)


def test_a_blade_is_turned_to_the_arm_and_the_world_turns_with_it(at_standoff: dict) -> None:
    status, skill, (tl, link, bb) = _run(at_standoff, blade="ipc_r1/05", speed_deg_s=30.0)
    assert status == S.SUCCESS, skill.failure_reason
    pitch = 2 * math.pi / 36
    assert tl.latest().angle_rad == pytest.approx(-5 * pitch, abs=1e-9)
    assert bb.get(ROTOR_KEY)["blade"] == "ipc_r1/05"
    assert link.env.world.row("ipc_r1").phase_rad == pytest.approx(-5 * pitch)  # the simulated blades moved
    assert link.t == pytest.approx(50.0 / 30.0, abs=0.2)  # 50 deg at 30 deg/s


def test_interlock_refuses_to_turn_with_the_arm_inside_the_envelope(at_standoff: dict) -> None:
    """Pushed 25 mm further in, the tip is among the blades: refused, nothing sent to the tool.
    The positive control: the same arm at the stand-off is clear, and the same turn is made."""
    arm, world = at_standoff["arm"], load_world(WORLD)
    feed, q = at_standoff["record"][-1]
    assert envelope_intrusion_mm(arm, world, q, feed, "ipc_r1", 5.0) < 0.0
    assert envelope_intrusion_mm(arm, world, q, feed + 25.0, "ipc_r1", 5.0) > 0.0
    status, skill, (tl, _link, _bb) = _run(at_standoff, push_in_mm=25.0, blade="ipc_r1/05")
    assert status == S.FAILURE
    assert "interlock: the arm reaches" in skill.failure_reason and "stand the arm off" in skill.failure_reason
    assert tl.commands == [] and tl.tool.angle_rad == 0.0
    status, skill, (tl, _link, _bb) = _run(at_standoff, push_in_mm=0.0, blade="ipc_r1/05")
    assert status == S.SUCCESS and tl.commands == ["turn_to"]


def test_a_stalled_rotor_fails_with_the_tools_reason(at_standoff: dict) -> None:
    status, skill, _ = _run(at_standoff, before=lambda tl: tl.tool.inject("stall"), by_deg=10.0)
    assert status == S.FAILURE and "turning tool fault: rotor stalled at 0.00 deg" in skill.failure_reason


def test_a_lost_tool_fails_the_turn(at_standoff: dict) -> None:
    def lose_later(tl: Any) -> None:
        step = tl.tool.step

        def step_then_lose(dt: float) -> None:
            step(dt)
            if tl.tool.t_s > 0.5:
                tl.tool.lost = True

        tl.tool.step = step_then_lose

    status, skill, _ = _run(at_standoff, before=lose_later, angle_deg=90.0)
    assert status == S.FAILURE and "turning tool lost" in skill.failure_reason


def test_no_tool_and_ambiguous_targets_fail_clearly(at_standoff: dict) -> None:
    status, skill, _ = _run(at_standoff, turning=False, blade="ipc_r1/01")
    assert status == S.FAILURE and "no turning tool" in skill.failure_reason
    status, skill, _ = _run(at_standoff, blade="ipc_r1/01", by_deg=3.0)
    assert status == S.FAILURE and "exactly one of blade, angle_deg, by_deg" in skill.failure_reason
