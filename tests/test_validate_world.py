"""The validator knows the world and the robot: blades and rows, plan_path targets, robot limits,
the fields of blackboard entries, names nothing writes, the column inside an expression, tabs.

These use the real skills, robot and world (cheap to load: no solver is built)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from executive.mission import check_mission
from skills.behaviours import registry

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "missions" / "robots" / "slender_25dof.yaml"
WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"


def errors_of(tmp: Path, tree_lines: list[str], *, world: bool = True, extra: str = "") -> tuple[str, list[str]]:
    """(file text, errors) of a mission with the real robot and world and a sequence of these children."""
    text = f"robot: {ROBOT}\n" + (f"world: {WORLD}\n" if world else "") + extra + "tree:\n  sequence:\n    children:\n"
    text += "".join(f"      - {line}\n" for line in tree_lines)
    p = tmp / "m.yaml"
    p.write_text(text)
    mission, errors = check_mission(p)
    assert (mission is None) == bool(errors)
    return text, [str(e) for e in errors]


def located(text: str, err: str, line_no: int, needle: str, skip: int = 0) -> None:
    """``err`` is at line ``line_no`` (1-based) and at the column of ``needle`` on it (its skip-th occurrence)."""
    line = text.splitlines()[line_no - 1]
    col = -1
    for _ in range(skip + 1):
        col = line.index(needle, col + 1)
    assert f"m.yaml:{line_no}:{col + 1}:" in err, f"expected {line_no}:{col + 1} ({needle!r} in {line!r}), got {err}"


def one(errors: list[str], *needles: str) -> str:
    hits = [e for e in errors if all(n in e for n in needles)]
    assert len(hits) == 1, f"expected one error with {needles}, got:\n" + "\n".join(errors)
    return hits[0]


# ----------------------------------------------------------------------------- blades and rows
def test_a_blade_the_world_does_not_have_is_refused_with_the_range(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ["inspect: {blade: ipc_r1/99}"])
    e = one(errs, "'ipc_r1/99' is not an aerofoil of world", "has aerofoils 00..35, not 99", "use ipc_r1/00 .. ipc_r1/35")
    located(text, e, 6, "ipc_r1/99")


def test_a_misspelt_row_gets_did_you_mean(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ["inspect: {blade: ipcr1/07}"])
    one(errs, "no row 'ipcr1'", "did you mean 'ipc_r1/07'?")


def test_blades_of_the_world_are_fine(tmp_path: Path) -> None:
    assert errors_of(tmp_path, ["inspect: {blade: ipc_r1/35}", "inspect: {blade: ipc_s1/51}"])[1] == []


def test_a_blade_without_a_world_is_an_error(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ["inspect: {blade: ipc_r1/00}"], world=False)
    one(errs, "but the mission has no world", "add world:")


# ----------------------------------------------------------------------------- plan_path targets
def test_target_word_misspelt_is_located_and_suggested(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ['plan_path: {target: "blade=ipc_r1/00 look=notchh"}'])
    e = one(errs, "look='notchh': use edge or notch", "did you mean 'look=notch'?")
    located(text, e, 6, "look=notchh")


def test_target_unknown_key_gets_did_you_mean(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ['plan_path: {target: "blade=ipc_r1/00 lok=notch"}'])
    one(errs, "unknown target key(s) lok", "did you mean 'look'?")


def test_target_blade_is_resolved_in_the_world(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ['plan_path: {target: "blade=ipc_r1/99 look=notch"}'])
    e = one(errs, "'ipc_r1/99' is not an aerofoil", "has aerofoils 00..35")
    located(text, e, 6, "ipc_r1/99")


def test_target_looking_at_a_notch_the_blade_does_not_have(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ['plan_path: {target: "blade=ipc_r1/05 look=notch"}'])
    one(errs, "blade ipc_r1/05 has no defect to look at")


def test_good_targets_pass(tmp_path: Path) -> None:
    targets = ["blade=ipc_r1/00 look=notch for=blend", "blade=ipc_r1/07 span=60% standoff_mm=15", "tcp_mm=1062,-223,343 heading=1,0,0"]
    assert errors_of(tmp_path, [f'plan_path: {{target: "{t}", path_key: p{i}}}' for i, t in enumerate(targets)])[1] == []


def test_plan_path_without_a_world_is_an_error(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ['plan_path: {target: "blade=ipc_r1/00 look=notch"}'], world=False)
    one(errs, "names a plan_path target", "but the mission has no world")


# ----------------------------------------------------------------------------- the robot's limits
def test_values_above_what_the_robot_file_allows(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ["uncoil: {feed_mm: 1290}", "spindle: {rpm: 12000}"])
    e = one(errs, "1290 mm is more than the robot's total_length_mm of 1270 mm", "use at most 1270 mm")
    located(text, e, 6, "feed_mm")
    e = one(errs, "12000 rpm is more than the robot's end_effector.spindle_max_rpm of 10000 rpm", str(ROBOT))
    located(text, e, 7, "rpm")


# ----------------------------------------------------------------------------- blackboard names and fields
def test_a_field_the_writer_does_not_declare_gets_did_you_mean_at_its_column(tmp_path: Path) -> None:
    text, errs = errors_of(
        tmp_path, ["inspect: {blade: ipc_r1/00}", 'check: {expression: "defect is not None and defect.depth_mmm > 0.2"}']
    )
    e = one(errs, "blackboard entry 'defect' has no field 'depth_mmm'", "inspect writes", "did you mean 'defect.depth_mm'?")
    located(text, e, 7, "depth_mmm")


def test_declared_fields_follow_a_renamed_entry(tmp_path: Path) -> None:
    ok = ["inspect: {blade: ipc_r1/00, defect_key: d7}", 'check: {expression: "d7.depth_mm > 0.2 and d7.span_position < 0.9"}']
    assert errors_of(tmp_path, ok)[1] == []
    _text, errs = errors_of(tmp_path, ["inspect: {blade: ipc_r1/00, defect_key: d7}", 'check: {expression: "d7.dpth_mm > 0.2"}'])
    one(errs, "'d7' has no field 'dpth_mm'", "did you mean 'd7.depth_mm'?")


def test_initial_mappings_are_checked_and_other_values_are_not(tmp_path: Path) -> None:
    extra = "blackboard: {limits: {depth_mm: 1.0}, anything: null}\n"
    text, errs = errors_of(tmp_path, ['check: {expression: "limits.dept_mm < 2 and anything.x > 1"}'], extra=extra)
    assert len(errs) == 1, errs
    located(text, one(errs, "'limits' has no field 'dept_mm'", "did you mean 'limits.depth_mm'?"), 7, "dept_mm")


def test_item_reads_are_fields_too(tmp_path: Path) -> None:
    _text, errs = errors_of(
        tmp_path,
        [
            "tip_follow: {path_file: " + str(REPO / "missions/paths/trent_xwb_ipc_stage1.yaml") + "}",
            "check: {expression: \"navigation['max_drift'] < 5\"}",
        ],
    )
    one(errs, "'navigation' has no field 'max_drift'", "did you mean 'navigation.max_drift_mm'?")


def test_a_name_nothing_writes_gets_did_you_mean_at_the_expressions_column(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ["inspect: {blade: ipc_r1/00}", 'check: {expression: "defect is not None and defect_fund"}'])
    e = one(errs, "reads blackboard entry 'defect_fund' before anything writes it", "did you mean 'defect_found'?")
    located(text, e, 7, "defect_fund")
    assert ".check.expression:" in e


def test_the_column_follows_the_quote_style(tmp_path: Path) -> None:
    text, errs = errors_of(tmp_path, ["check: {expression: 'x > 1'}", "check: {expression: y > 1}"])
    located(text, one(errs, "'x'"), 6, "x >")
    located(text, one(errs, "'y'"), 7, "y >")


# ----------------------------------------------------------------------------- tabs
def test_a_tab_gets_its_own_message(tmp_path: Path) -> None:
    p = tmp_path / "m.yaml"
    p.write_text(f"robot: {ROBOT}\ntree:\n  sequence:\n    children:\n\t- hold: {{}}\n")
    mission, errors = check_mission(p)
    assert mission is None and len(errors) == 1
    e = str(errors[0])
    assert e.startswith(f"{p}:5:1:") and "a tab character in the indentation" in e
    assert e.endswith("(YAML indents with spaces only: replace the tab with spaces)"), e


def test_a_tab_in_an_included_file_too(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text("tree:\n  sequence:\n    children:\n    \t- hold: {}\n")
    p = tmp_path / "m.yaml"
    p.write_text(f"robot: {ROBOT}\ntree:\n  include: {{file: s.yaml}}\n")
    _mission, errors = check_mission(p)
    assert [str(e) for e in errors if "tab character" in str(e) and str(e).startswith(f"{tmp_path / 's.yaml'}:4:5:")], errors


def test_a_tab_inside_a_quoted_value_is_no_error(tmp_path: Path) -> None:
    _text, errs = errors_of(tmp_path, ['check: {name: "a\tb", expression: "True"}'])
    assert errs == []


# ----------------------------------------------------------------------------- the declarations
def test_the_declared_defect_fields_are_what_inspect_writes() -> None:
    from skills.behaviours.inspect import DEFECT_FIELDS, defect_record
    from skills.world.measure import Defect

    rec = defect_record(Defect(0.3, 1.0, 0.5, 0.01, standoff_mm=15.0, blade="ipc_r1/00", span_length_mm=130.0))
    # added by Inspect.update: the arm's state, and how many measurements it made and how far it moved closer
    written = {*rec, "feed_mm", "camera_model_offset_mm", "tries", "approach_mm"}
    assert written == set(DEFECT_FIELDS)
    assert registry.get("inspect").fields == {"{defect_key}": DEFECT_FIELDS}


def test_the_declared_blend_plan_fields_are_the_plans() -> None:
    from skills.models.blendplan import plan_blend

    assert set(registry.get("blend").fields["blend_plan"]) == set(plan_blend(0.3, 1.0, 0.5).as_dict())


def test_register_refuses_an_example_that_is_not_the_node_as_written() -> None:
    with pytest.raises(ValueError, match="the example must be the node as written"):
        registry.register("t_bad_example", example={"ticks": 2})
    with pytest.raises(ValueError, match="which it does not write"):
        registry.register("t_bad_fields", writes=("a",), fields={"b": ("x",)})
    with pytest.raises(ValueError, match="names='planet'"):
        registry.Param("p", str, "a parameter", names="planet")


def test_the_endoscope_limit_lies_within_the_executives_bound() -> None:
    """max_nudge_deg (the operator's limit, set in the mission) can never ask more than the
    executive accepts, so a nudge clipped to it is never refused for its size."""
    from executive.operator_queue import MAX_NUDGE_RAD

    p = registry.get("endoscope").param("max_nudge_deg")
    assert p is not None and p.maximum is not None and p.maximum <= math.degrees(MAX_NUDGE_RAD)
    assert p.default <= p.maximum
