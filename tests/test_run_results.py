"""The run's results in words: each skill's declared results read off the blackboard, their limits checked."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive.run_results import RunResults, collect_results, results_lines
from skills.behaviours import registry
from skills.behaviours.base import Skill
from skills.behaviours.motion import InsertionRecord, Report
from skills.behaviours.registry import Limit, Param, Result, result_fields, result_text

MEASURE = Result(
    "{key}",
    "measure",
    "{depth_mm:.2f} mm deep at {span:.0%} of the span on {blade}",
    ("depth_mm", "span", "blade", "extra.count"),
    limits=(Limit("depth_mm", "<=", "max_depth_mm", "depth"),),
)


class _Measure(Skill):
    """Writes a measurement to ``key`` (test skill)."""

    def update(self) -> Status:
        self.bb.set(self.params["key"], Report(self.params["value"]), overwrite=True)
        return Status.SUCCESS


class _Plan(Skill):
    """Writes a plan and, unless told not to, the result that supersedes it (test skill)."""

    def update(self) -> Status:
        self.bb.set("plan", Report({"length_mm": 3.0}), overwrite=True)
        if self.params["make"]:
            self.bb.set("made", Report({"length_mm": 3.1}), overwrite=True)
        return Status.SUCCESS


@pytest.fixture
def skills() -> Iterator[None]:
    """Two test skills declaring results, registered for one test."""
    registry.register(
        "r_measure",
        params=(
            Param("key", str, "entry", default="m"),
            Param("value", dict, "what it measured", default={}),
            Param("max_depth_mm", float, "limit", unit="mm", default=None),
        ),
        writes=("{key}", "internal"),
        results=(MEASURE,),
    )(_Measure)
    registry.register(
        "r_plan",
        params=(Param("make", bool, "make it", default=True),),
        writes=("plan", "made"),
        results=(
            Result("made", "made", "{length_mm:.1f} mm", ("length_mm",)),
            Result("plan", "planned", "{length_mm:.1f} mm, not made", ("length_mm",), unless="made"),
        ),
    )(_Plan)
    try:
        yield
    finally:
        for name in ("r_measure", "r_plan"):
            registry._REGISTRY.pop(name, None)
        py_trees.blackboard.Blackboard.storage.clear()


def test_a_result_reads_in_words_and_its_fields_are_plain() -> None:
    value = Report({"depth_mm": 0.8013, "span": 0.6, "blade": "ipc_r1/00", "extra": {"count": 3}, "profile": np.zeros(40)})
    f = result_fields(MEASURE, value)
    assert f == {"depth_mm": 0.8013, "span": 0.6, "blade": "ipc_r1/00", "count": 3}  # a dotted field by its last name; no array
    assert result_text(MEASURE, f) == "0.80 mm deep at 60% of the span on ipc_r1/00"
    # missing, None and non-finite values read n/a, never raise
    f = result_fields(MEASURE, {"depth_mm": math.inf, "span": None})
    assert f["depth_mm"] is None and f["blade"] is None
    assert result_text(MEASURE, f) == "n/a mm deep at n/a of the span on n/a"
    # an entry that is a plain number is its own field
    clear = Result("clearance_mm", "clearance", "{clearance_mm:.1f} mm", ("clearance_mm",))
    assert result_text(clear, result_fields(clear, 6.52)) == "6.5 mm"


def test_a_wrong_declaration_is_refused_when_the_skill_registers() -> None:
    class _S(Skill):
        """A test skill."""

    params = (Param("lim", float, "a limit", default=1.0),)
    with pytest.raises(ValueError, match="not among the skill's writes"):
        registry.register("r_bad", params=params, writes=("a",), results=(Result("b", "b", "{x}", ("x",)),))(_S)
    with pytest.raises(ValueError, match=r"names \{y\}"):
        registry.register("r_bad", params=params, writes=("a",), results=(Result("a", "a", "{y}", ("x",)),))(_S)
    with pytest.raises(ValueError, match="limit"):
        registry.register(
            "r_bad", params=params, writes=("a",), results=(Result("a", "a", "{x}", ("x",), limits=(Limit("x", "<=", "nope", "x"),)),)
        )(_S)
    with pytest.raises(ValueError, match=r"fields \['y'\] are not among the fields declared"):
        registry.register("r_bad", params=params, writes=("a",), fields={"a": ("x",)}, results=(Result("a", "a", "{y}", ("y",)),))(_S)
    assert "r_bad" not in registry._REGISTRY


def _tick(root: py_trees.behaviour.Behaviour) -> None:
    root.setup_with_descendants()
    for _ in range(10):
        root.tick_once()
        if root.status != Status.RUNNING:
            return


@pytest.mark.usefixtures("skills")
def test_results_come_from_the_writer_that_ran_with_its_limits() -> None:
    good = registry.get("r_measure").cls(  # type: ignore[union-attr]
        "inspect_a", key="m", value={"depth_mm": 0.8, "span": 0.6, "blade": "b/00"}, max_depth_mm=1.5
    )
    never = registry.get("r_measure").cls("inspect_b", key="m", value={"depth_mm": 9.0}, max_depth_mm=1.0)  # type: ignore[union-attr]
    deep = registry.get("r_measure").cls("deep", key="d", value={"depth_mm": 2.0, "span": 0.5, "blade": "b/01"}, max_depth_mm=1.5)  # type: ignore[union-attr]
    plan = registry.get("r_plan").cls("plan", make=True)  # type: ignore[union-attr]
    seq = py_trees.composites.Sequence("main", memory=True, children=[good, deep, plan])
    root = py_trees.composites.Selector("mission", memory=True, children=[seq, never])
    _tick(root)
    bb = dict(py_trees.blackboard.Blackboard.storage)
    bb["/use_planned"] = True  # set by the mission: no skill writes it
    bb["/internal"] = np.zeros(3)  # a skill's internal entry: never shown
    bb["/q_cmd"] = np.zeros((12, 2))
    res = collect_results(root, bb, ["m", "d", "plan", "made", "use_planned", "internal", "q_cmd", "unchanged_by_run"])
    by = {r.key: r for r in res.results}
    assert set(by) == {"m", "d", "made"}, "the plan is superseded by the result made"
    assert by["m"].node == "mission/main/inspect_a" and by["m"].text == "0.80 mm deep at 60% of the span on b/00"
    assert res.values == {"use_planned": True}
    checks = {(c.node, c.field): c for c in res.limits}
    assert checks[("mission/main/inspect_a", "depth_mm")].ok is True
    bad = checks[("mission/main/deep", "depth_mm")]
    assert bad.ok is False and bad.limit == 1.5 and bad.value == 2.0 and not res.limits_met
    lines = results_lines(res)
    assert lines[0] == "results" and any(ln.strip().startswith("measure") and "b/00" in ln for ln in lines)
    assert lines[-1].startswith("limits    1 of 2 NOT met: depth 2 mm (limit <= 1.5 mm: max_depth_mm of mission/main/deep)")
    text = "\n".join(lines)
    assert "array" not in text and "Report" not in text and "{" not in text, text
    # through JSON and back (the journal's results record, the report's source)
    again = RunResults.from_json(json.loads(json.dumps(res.as_json())))
    assert [r.text for r in again.results] == [r.text for r in res.results] and again.limits == res.limits


@pytest.mark.usefixtures("skills")
def test_a_plan_not_made_is_shown_as_the_plan() -> None:
    root = registry.get("r_plan").cls("plan", make=False)  # type: ignore[union-attr]
    _tick(root)
    res = collect_results(root, py_trees.blackboard.Blackboard.storage, ["plan"])
    assert [(r.label, r.text) for r in res.results] == [("planned", "3.0 mm, not made")]
    assert results_lines(res)[-1].endswith("3.0 mm, not made") and not any(ln.startswith("limits") for ln in results_lines(res))


def _typical(name: str) -> object:
    """A value a product skill's field typically holds (a number, the blade, how it was compared)."""
    if name in ("blade",):
        return "ipc_r1/00"
    if name in ("target", "compared", "shape"):
        return "profile against the image of the plan"
    if name in ("steps", "n_passes", "passes_done"):
        return 6
    return 0.6


def test_every_product_skill_reads_in_words() -> None:
    from executive.docsgen import product_skills

    seen = 0
    for spec in product_skills().values():
        for res in spec.results:
            text = result_text(res, {n: _typical(n) for n in res.field_names()})
            assert "{" not in text and "n/a" not in text and re.search(r"\d", text), (spec.name, text)
            assert res.label and all(p in {x.name for x in spec.params} for p in (lim.param for lim in res.limits))
            seen += 1
    assert seen >= 7, "inspect, blend (made and planned), verify_blend, tip_follow, endoscope, plan_path, check_clearance"


def test_a_blackboard_value_s_repr_never_reaches_the_summary() -> None:
    """The demo's internals (an insertion record, q_cmd, a path's points) are no result of any skill."""
    root = py_trees.behaviours.Success("mission")
    bb = {
        "/insertion_record": InsertionRecord([(0.0, np.zeros((12, 2)))]),
        "/q_cmd": np.zeros((12, 2)),
        "/planned": Report({"points_mm": np.zeros((5, 3))}),
    }
    res = collect_results(root, bb, list(bb))
    assert res.results == [] and res.values == {} and results_lines(res) == []
