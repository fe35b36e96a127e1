"""``onwing plan-path`` and the ``plan_path`` skill."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import py_trees
import pytest

from executive.cli import main as cli_main
from skills.models.arm import Arm
from skills.world import DEFAULT_WORLD, load_world
from tests.support.fakes import FakeEvents, InlineExecutor
from tests.support.skill_env import plan_path_skill

WORLD = str(DEFAULT_WORLD)


def test_cli_plans_writes_a_path_file_and_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from skills.models.paths import load_path

    out = tmp_path / "notch.yaml"
    rc = cli_main(["plan-path", "--world", WORLD, "--target", "blade=ipc_r1/00 look=notch", "--no-follow", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "path to camera 15 mm from the leading edge of ipc_r1/00" in text and "body clearance" in text
    spec = load_path(out)
    assert 1000.0 < spec.length_mm < Arm.default().total_length_mm


def test_cli_json_report_for_an_unreachable_target_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["plan-path", "--world", WORLD, "--target", "blade=ipc_r2/06 span=50%", "--no-follow", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert rep["ok"] is False and rep["failure"] == "target_unreachable" and "out of reach" in rep["reason"]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--target", "blade=ipc_r9/00 span=50%"], "no row 'ipc_r9'"),
        (["--target", "blade=ipc_r1/00"], "span"),
        (["--target", "blade=ipc_r1/01 look=notch"], "no defect"),
        (["--target", "blade=ipc_r1/00 span=0.5", "--planner", "astar"], "not one of"),
        (["--target", "blade=ipc_r1/00 span=0.5", "--clearance-mm", "-1"], "positive"),
    ],
)
def test_cli_bad_input_exits_2_with_a_message(args: list[str], words: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["plan-path", "--world", WORLD, "--no-follow", *args])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err


def test_cli_bad_world_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "w.yaml"
    bad.write_text("name: w\nannulus: {stations: []}\n")
    rc = cli_main(["plan-path", "--world", str(bad), "--target", "blade=ipc_r1/00 span=0.5", "--no-follow"])
    err = capsys.readouterr().err
    assert rc == 2 and "w.yaml" in err and "annulus" in err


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
