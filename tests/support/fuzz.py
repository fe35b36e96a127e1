"""The mission the fuzz tests (``tests/test_fuzz_missions.py``) and ``bench/bench_fuzz.py`` break
in every way: the shipped IPC inspection (uncoil, navigate, inspect, retract, with a fallback),
as a dict, on the shipped robot, world and path."""

from __future__ import annotations

from typing import Any

from tests.support import REPO

MISSIONS = REPO / "missions"
ROBOT = str(MISSIONS / "robots" / "slender_25dof.yaml")
WORLD = str(MISSIONS / "worlds" / "trent_ipc_mockup.yaml")
PATH = str(MISSIONS / "paths" / "trent_xwb_ipc_stage1.yaml")

BASE: dict[str, Any] = {
    "mission": "fuzz_base",
    "description": "uncoil, navigate, inspect, retract",
    "robot": ROBOT,
    "world": WORLD,
    "pack": "embedded",
    "tick_hz": 50,
    "blackboard": {"defect_found": False},
    "tree": {
        "selector": {
            "name": "mission",
            "children": [
                {
                    "sequence": {
                        "name": "inspect_blade",
                        "children": [
                            {"uncoil": {"feed_mm": 20.0}},
                            {"tip_follow": {"path_file": PATH, "drift_limit_mm": 10.0, "clearance_mm": 0.5}},
                            {"hold": {"duration_s": 1.0}},
                            {"inspect": {"blade": "ipc_r1/00", "max_uncertainty_mm": 0.05}},
                            {"retract": {}},
                        ],
                    }
                },
                {
                    "sequence": {
                        "name": "fallback",
                        "children": [{"retract": {}}, {"check": {"name": "inspected", "expression": "defect_found == True"}}],
                    }
                },
            ],
        }
    },
}
