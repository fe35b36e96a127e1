"""Skills against the simulated pack: router and ``python -m hw_sim`` subprocesses, the
executive's PackLink and tick loop (lockstep), the real solvers and world.

Navigation here is short (the first 30 mm of the shipped path) to keep the test quick; the
whole path runs in the mission tests.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
import pytest

from executive.clock import MissionClock
from executive.packlink import PackLink
from executive.runner import Executive, RunResult
from executive.tree import render
from skills.behaviours.check_clearance import CheckClearance
from skills.behaviours.hold import Hold
from skills.behaviours.inspect import Inspect
from skills.behaviours.motion import tension_balance
from skills.behaviours.retract import Retract
from skills.behaviours.spindle import SpindleSkill
from skills.behaviours.tip_follow import TipFollow
from skills.behaviours.wait import Wait
from skills.models.arm import Arm
from skills.world import load_world
from tests.support.packproc import rest_spools, start_pack, start_router
from tests.support.ports import free_port

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
WORLD = MISSIONS / "worlds" / "trent_ipc_mockup.yaml"
PATH = MISSIONS / "paths" / "trent_xwb_ipc_stage1.yaml"


@pytest.fixture(scope="module")
def pack() -> Iterator[dict[str, Any]]:
    port = free_port()
    with start_router(port), start_pack(port, "r1", world=str(WORLD)):
        link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
        try:
            assert link.wait_alive(20.0)
            yield {"link": link, "arm": Arm.default(), "world": load_world(WORLD)}
        finally:
            link.close()


def _run(pack: dict[str, Any], *children: py_trees.behaviour.Behaviour, max_ticks: int = 20000) -> tuple[RunResult, Any]:
    root = py_trees.composites.Sequence("test", memory=True, children=list(children))
    link = pack["link"]
    clock = MissionClock("lockstep", 50.0, source=link.pack_time_s)
    ex = Executive(root, link, clock, arm=pack["arm"], world=pack["world"])
    return ex.run(max_ticks=max_ticks), root


def test_tip_follow_hold_clearance_retract_on_the_pack(pack: dict[str, Any]) -> None:
    link = pack["link"]
    feed0 = link.latest().drum_feed_mm if link.latest() is not None else 0.0
    res, root = _run(
        pack,
        TipFollow("nav", path_file=str(PATH), length_mm=30.0),
        Hold("hold", duration_s=0.5),
        CheckClearance("clear", min_mm=1.0),
        Retract("out"),
    )
    assert res.outcome == "succeeded", f"{res.reason}\n{render(root)}"
    assert feed0 == pytest.approx(0.0, abs=0.05)
    tel = link.latest()
    assert tel.drum_feed_mm == pytest.approx(0.0, abs=0.05)
    # back at rest, coiled: the rest spools, with the held sections' pairs balanced on their tensions
    balanced = np.asarray(rest_spools(tel.drum_feed_mm)) + tension_balance(link, pack["arm"]).applied_mm(tel.drum_feed_mm)
    assert np.abs(np.asarray(tel.spool_pos_mm) - balanced).max() < 0.05
    assert "navigation" in res.results and "steps=15" in res.results["navigation"]
    assert float(res.results["clearance_mm"]) > 1.0


def test_spindle_and_wait_on_the_pack(pack: dict[str, Any]) -> None:
    res, root = _run(pack, SpindleSkill("on", on=True, rpm=6000.0), Wait("w", duration_s=0.5), SpindleSkill("off", on=False))
    assert res.outcome == "succeeded", f"{res.reason}\n{render(root)}"
    tel = pack["link"].latest()
    assert not tel.spindle_on and tel.spindle_rpm < 60.0


def test_inspect_through_the_pack_fails_clearly_out_of_view(pack: dict[str, Any]) -> None:
    # at the guide exit the blade is nowhere in view: the capture works, the measurement says why
    res, root = _run(pack, Inspect("inspect", blade="ipc_r1/00"))
    assert res.outcome == "failed", render(root)
    assert res.reason.startswith("inspect: measurement failed") or "no defect" in res.reason, res.reason
    assert np.isfinite(pack["link"].latest().sim_time_s)
