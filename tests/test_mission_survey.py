"""missions/ipc_stage1_survey.yaml: it validates with its turning tool on stage ipc_r1; a turning
tool on a vane row or without a world is refused at its line; the survey's one entry per blade
reaches the run's results (``survey`` in ``onwing run --json``). The survey itself runs in
tests/test_skill_survey.py, the whole stage in bench/bench_survey.py."""

from __future__ import annotations

from pathlib import Path

from executive.mission import check_mission, load_mission
from executive.run_results import ResultLine, RunResults
from skills.behaviours.classify import Classify
from skills.behaviours.motion import Report
from skills.behaviours.registry import result_fields
from tests.support.sim_missions import MISSIONS


def test_the_survey_mission_validates_with_its_turning_tool() -> None:
    m = load_mission(MISSIONS / "ipc_stage1_survey.yaml")
    assert m.turning_tool == "ipc_r1" and m.name == "ipc_stage1_survey"


def test_a_turning_tool_on_a_vane_row_or_without_a_world_is_refused(tmp_path: Path) -> None:
    text = (MISSIONS / "ipc_stage1_survey.yaml").read_text()
    for r in ("robots/", "worlds/", "paths/"):
        text = text.replace(f" {r}", f" {MISSIONS / r}/")
    bad = tmp_path / "m.yaml"
    bad.write_text(text.replace("turning_tool: ipc_r1", "turning_tool: igv"))
    _m, errs = check_mission(bad)
    assert any("'igv' is not a rotor stage of world 'trent_ipc_mockup'" in str(e) and "ipc_r1, ipc_r2" in str(e) for e in errs), errs
    assert any(":27:" in str(e) for e in errs), errs  # at its line
    bad.write_text("\n".join(line for line in text.splitlines() if not line.startswith("world:")))
    _m, errs = check_mission(bad)
    assert any("a turning tool needs the mission's world" in str(e) for e in errs), errs


def test_the_survey_reaches_the_results_one_entry_per_blade() -> None:
    (res,) = Classify.spec.results
    blades = [
        {
            "blade": "ipc_r1/00",
            "kind": "notch",
            "depth_mm": 0.8,
            "length_mm": 3.0,
            "span_position": 0.6,
            "uncertainty_mm": 0.02,
            "decision": "blend",
            "repair": None,
        },
        {
            "blade": "ipc_r1/01",
            "kind": None,
            "depth_mm": None,
            "length_mm": None,
            "span_position": None,
            "uncertainty_mm": None,
            "decision": "serviceable",
            "repair": None,
        },
    ]
    fields = result_fields(res, Report(stage="ipc_r1", n_blades=2, defects=1, serviceable=1, blend=1, reject=0, blades=blades))
    out = RunResults([ResultLine("survey", "survey", "", "mission/classify", "classify", fields)]).as_json()
    assert out["survey"] == blades
    assert RunResults.from_json(out).survey() == blades
