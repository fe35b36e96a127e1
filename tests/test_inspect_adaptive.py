"""``inspect`` re-approaches on its own when a measurement is too uncertain (issue 22's case).

The mock-up's notch moved to blade ``ipc_r1/01`` (0.5 mm deep, 2.2 mm wide, V-shaped, at 45 %
of the span) and ``missions/ipc_stage1_inspect_planned.yaml`` retargeted at that blade: the
planned path arrives with the cameras where the first measurement is too uncertain; inspect
moves closer along the view axis and measures it within 0.05 mm without the operator. Both
files are made in the test's tmp dir (the shipped ones are unchanged).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support import REPO
from tests.support.defects import notch_world
from tests.support.sim_missions import explain, run_mission

MISSIONS = REPO / "missions"


def retargeted_mission(tmp_path: Path, world: Path, blade: str) -> Path:
    """``missions/ipc_stage1_inspect_planned.yaml`` aimed at ``blade`` of ``world`` (``tmp_path/m.yaml``)."""
    src = (MISSIONS / "ipc_stage1_inspect_planned.yaml").read_text()
    src = src.replace("ipc_r1/00", blade)
    src = src.replace("robot: robots/slender_25dof.yaml", f"robot: {MISSIONS / 'robots' / 'slender_25dof.yaml'}")
    src = src.replace("world: worlds/trent_ipc_mockup.yaml", f"world: {world}")
    src = src.replace("path_file: paths/trent_xwb_ipc_stage1.yaml", f"path_file: {MISSIONS / 'paths' / 'trent_xwb_ipc_stage1.yaml'}")
    assert blade in src and str(world) in src
    out = tmp_path / "m.yaml"
    out.write_text(src)
    return out


@pytest.mark.timeout(1200)
@pytest.mark.xfail(
    strict=True,
    reason=(
        "known failure, issue 22 open: with each edge row taken against the reference pair's own row "
        "(h19-loop) the 0.5 mm V notch reads 0.507 +- 0.075 mm from 10.3 mm (+-0.033 before that change), "
        "so inspect gives up after moving closer"
    ),
)
def test_issue22_notch_on_blade_01_measured_within_0p05_mm(tmp_path: Path) -> None:
    import py_trees

    world = notch_world(tmp_path, "ipc_r1/01", "v", 0.5, 2.2, 0.45)
    res, root, link = run_mission(retargeted_mission(tmp_path, world, "ipc_r1/01"))
    bb = py_trees.blackboard.Blackboard
    d = bb.get("/defect") if bb.exists("/defect") else None
    print(f"defect: {d!r}")
    assert res.outcome == "succeeded", explain(res, root)
    assert d is not None and d["blade"] == "ipc_r1/01"
    assert abs(float(d["depth_mm"]) - 0.5) <= 0.05, d
    assert abs(float(d["length_mm"]) - 2.2) <= 0.15, d
    assert float(d["uncertainty_mm"]) <= 0.05, d
    assert abs(float(d["span_position"]) - 0.45) <= 0.01, d
    assert d["shape"] == "v"
    assert link.feed == pytest.approx(0.0, abs=0.1), explain(res, root)
