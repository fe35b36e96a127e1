"""survey on the fake pack parked at the stage-1 stand-off with the simulated turning tool:
every blade visited is measured in the world turned to the tool's telemetry, the defects placed
are found and sized and the clean blades report none; a rotor slipping on the tool (a blade
missed or counted twice) fails the survey with the reason, by a fraction of a pitch (the edge is
not where the angle puts it) and by whole pitches (the datum blade looks different at the end);
a stall stops the survey naming the blade."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from skills.behaviours.motion import FEED_KEY, Q_KEY
from skills.behaviours.survey import Survey
from skills.world import load_world
from tests.support import REPO
from tests.support.fakes import FakeClock, FakeEvents, tick_tree
from tests.support.sim_missions import standoff_link
from tests.support.skill_env import S, bb_client
from tests.support.turning import attach_turning

WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"
#: placed in the cameras' view from the stand-off (60 % span), besides the mock-up's notch on 00
PLACED = [
    {"blade": "ipc_r1/02", "kind": "notch", "span_position": 0.6, "width_mm": 2.0, "depth_mm": 0.5, "shape": "v"},
    {"blade": "ipc_r1/03", "kind": "notch", "span_position": 0.61, "width_mm": 4.0, "depth_mm": 1.2, "shape": "u"},
]


@pytest.fixture(scope="module")
def world_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    doc = yaml.safe_load(WORLD.read_text())
    doc["defects"] = doc["defects"] + PLACED
    p = tmp_path_factory.mktemp("survey") / "world.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _survey(at_standoff: dict, world_file: Path, before: Any = None, **params: Any) -> tuple[Any, Any, Any]:
    link, bb0 = standoff_link(at_standoff, world_file)
    tl = attach_turning(link)
    if before is not None:
        before(tl)
    clock = FakeClock(0.04)
    sk = Survey("survey", **params)
    sk.setup(link=link, clock=clock, events=FakeEvents(), arm=at_standoff["arm"], world=load_world(world_file), executor=None, turning=tl)
    bb = bb_client(Q_KEY, FEED_KEY, "survey")
    bb.set(Q_KEY, bb0[Q_KEY])
    bb.set(FEED_KEY, bb0[FEED_KEY])
    status = tick_tree(sk, link, clock, max_ticks=20000)
    return status, sk, bb


def test_the_blades_visited_are_measured_and_the_placed_defects_found(at_standoff: dict, world_file: Path) -> None:
    status, sk, bb = _survey(at_standoff, world_file, count=5)
    assert status == S.SUCCESS, sk.failure_reason
    sv = bb.get("survey")
    by = {e["blade"]: e for e in sv["blades"]}
    assert sorted(by) == [f"ipc_r1/{k:02d}" for k in range(5)]
    assert sv["datum"] == "checked" and sv["n_blades"] == 5 and sv["defects"] == 3
    truth = {"ipc_r1/00": (0.8, 3.0, 0.6), "ipc_r1/02": (0.5, 2.0, 0.6), "ipc_r1/03": (1.2, 4.0, 0.61)}
    for blade, (depth, width, span) in truth.items():
        e = by[blade]
        assert e["kind"] == "notch" and e["depth_mm"] == pytest.approx(depth, abs=0.06), e
        assert e["length_mm"] == pytest.approx(width, abs=0.3) and e["span_position"] == pytest.approx(span, abs=0.01)
        assert e["decision"] is None and e["repair"] is None
    for blade in ("ipc_r1/01", "ipc_r1/04"):  # no false positive on a clean blade
        assert by[blade]["kind"] is None and by[blade]["depth_mm"] is None
    assert by["ipc_r1/03"]["angle_deg"] == pytest.approx(-30.0)


def test_a_rotor_slipping_a_fraction_of_a_pitch_is_caught_by_the_cameras(at_standoff: dict, world_file: Path) -> None:
    status, sk, _ = _survey(at_standoff, world_file, before=lambda tl: tl.tool.inject("slip", math.radians(0.4)), count=3)
    assert status == S.FAILURE
    assert "blade identity: at -10.00 deg the cameras do not see the leading edge of ipc_r1/01" in sk.failure_reason
    assert "a blade missed or counted twice" in sk.failure_reason


def test_a_rotor_slipping_whole_pitches_is_caught_by_the_datum_blade(at_standoff: dict, world_file: Path) -> None:
    """Every turn slips back a whole pitch: the cameras see a good edge each time (blade 00 twice
    over); the datum blade, turned back to at the end, is not the notched blade it was."""
    status, sk, _ = _survey(at_standoff, world_file, before=lambda tl: tl.tool.inject("slip", 2 * math.pi / 36), count=3)
    assert status == S.FAILURE
    assert "blade identity: the datum blade ipc_r1/00 does not look as it did" in sk.failure_reason
    assert "the count slipped by whole blades" in sk.failure_reason


def test_a_stall_stops_the_survey_naming_the_blade(at_standoff: dict, world_file: Path) -> None:
    status, sk, _ = _survey(at_standoff, world_file, before=lambda tl: tl.tool.inject("stall"), count=3, datum_check=False)
    assert status == S.FAILURE
    assert "survey stopped at blade ipc_r1/01 (1 of 3 measured): turning tool fault: rotor stalled" in sk.failure_reason
