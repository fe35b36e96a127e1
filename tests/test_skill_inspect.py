"""inspect against the fake pack with a fake measurement: off-tick capture and measurement,
the defect record or a clear failure, a camera that fails, no world or no blade.

The world's measurement has its own tests; here it is replaced by a function returning real
:class:`~skills.world.measure.Defect` records, as ``measure_defect`` would.
"""

from __future__ import annotations

import pytest

import skills.behaviours.inspect
import skills.behaviours.stereo
from skills.behaviours.inspect import Inspect
from skills.behaviours.motion import FEED_KEY, Q_KEY
from skills.models.arm import Arm
from skills.pack.protocol import CameraFrame
from skills.world import World
from skills.world.measure import Defect
from tests.support.fakes import tick_tree
from tests.support.skill_env import S
from tests.support.skill_env import bb_client as _bb
from tests.support.skill_env import measured_defect as _defect
from tests.support.skill_env import skill_env as _env


@pytest.mark.parametrize(
    ("measured", "ok", "why"),
    [
        (_defect(0.8, 3.0, 0.6, 0.02), True, ""),
        (_defect(0.8, 3.0, 0.6, 0.2), False, "too uncertain: +-0.200 mm > 0.05 mm"),
        (_defect(0.0, 0.0, 0.0, 0.05, found=False), False, "no defect found"),
        (_defect(0.01, 0.5, 0.6, 0.01), False, "no defect found on the leading edge in view (deepest 0.010 mm"),
    ],
)
def test_inspect_measures_or_fails_clearly(
    arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, measured: Defect, ok: bool, why: str
) -> None:
    seen: list[tuple[str, str]] = []

    def measure_defect(left: CameraFrame, right: CameraFrame, **_kw: object) -> Defect:
        seen.append((left.camera, right.camera))
        return measured

    monkeypatch.setattr(skills.behaviours.stereo, "measure_defect", measure_defect)
    link, clock, ev, kw = _env(arm, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    status = tick_tree(sk, link, clock)
    assert seen == [("left", "right")]
    assert link.setpoints == []  # inspect never moves the arm
    b = _bb("defect", "defect_found")
    if ok:
        assert status == S.SUCCESS
        d = b.get("defect")
        assert (d["depth_mm"], d["length_mm"], d["span_position"], d["uncertainty_mm"]) == (0.8, 3.0, 0.6, 0.02)
        assert d["blade"] == "ipc_r1/00" and b.get("defect_found") is True
        assert [c for c, _f in ev.images] == ["left", "right"]
    else:
        assert status == S.FAILURE and why in sk.failure_reason
        assert b.get("defect_found") is False


def test_inspect_fails_when_a_camera_fails(arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(skills.behaviours.stereo, "measure_defect", lambda *a, **k: _defect(0.8, 3, 0.6, 0.01))
    link, clock, _ev, kw = _env(arm, capture=False, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE
    assert sk.failure_reason.startswith("camera: camera 'left' did not answer")


def test_inspect_needs_a_world_and_a_blade(arm: Arm, world: World) -> None:
    link, clock, _ev, kw = _env(arm)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE and "no world model" in sk.failure_reason
    link, clock, _ev, kw = _env(arm, world=world)
    sk = Inspect("inspect2")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE and "name the blade" in sk.failure_reason


@pytest.mark.parametrize(
    ("params", "standoff_mm", "why"),
    [
        ({"max_tries": 1}, 15.0, "1 measurement (max_tries 1)"),
        ({}, 0.0, "no stand-off measured to approach from"),
        ({"approach_standoff_mm": 20.0}, 15.0, "already within approach_standoff_mm 20 mm"),
    ],
)
def test_inspect_says_why_it_did_not_move_closer(
    arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, params: dict, standoff_mm: float, why: str
) -> None:
    """An uncertain measurement that inspect cannot improve by moving closer fails as before, with why it did not."""
    monkeypatch.setattr(
        skills.behaviours.stereo,
        "measure_defect",
        lambda *a, **k: _defect(0.8, 3.0, 0.6, 0.2, standoff_mm=standoff_mm, centre_base_mm=(0.0, 0.0, 1.0)),
    )
    link, clock, _ev, kw = _env(arm, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00", **params)
    sk.setup(**kw)
    b = _bb(Q_KEY, FEED_KEY)
    b.set(Q_KEY, arm.zero_q())
    b.set(FEED_KEY, 0.0)
    assert tick_tree(sk, link, clock) == S.FAILURE
    assert link.setpoints == []
    assert "measurement too uncertain: +-0.200 mm > 0.05 mm" in sk.failure_reason and why in sk.failure_reason, sk.failure_reason
