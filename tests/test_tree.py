"""Trees built from mission YAML behave as the equivalent hand-built py_trees trees.

Table-driven: each row is a YAML tree and the same tree built directly with py_trees (from
the same test skills); both are ticked side by side and every node's status must agree on
every tick. Our own nodes (mission-clock timeout, guard, check, set, include) are checked
against the statuses they must produce. On failure the tree is printed with its statuses.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from tests.support.missions import TFail, TFlaky, TForever, TOk, write_mission

pytestmark = pytest.mark.usefixtures("test_registry")

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING
seq = py_trees.composites.Sequence
sel = py_trees.composites.Selector
par = py_trees.composites.Parallel
pol = py_trees.common.ParallelPolicy


def ok(n: int = 1, name: str = "t_ok") -> TOk:
    return TOk(name=name, ticks=n)


def fail(n: int = 1, name: str = "t_fail") -> TFail:
    return TFail(name=name, ticks=n)


CASES: list[tuple[str, str, Callable[[], py_trees.behaviour.Behaviour], int, Status]] = [
    (
        "sequence_all_succeed",
        "sequence: {children: [{t_ok: {ticks: 2}}, {t_ok: {ticks: 1}}]}",
        lambda: seq("sequence", memory=True, children=[ok(2), ok(1, "t_ok_2")]),
        4,
        S,
    ),
    (
        "sequence_fails_fast",
        "sequence: {children: [{t_fail: {ticks: 2}}, {t_ok: {}}]}",
        lambda: seq("sequence", memory=True, children=[fail(2), ok()]),
        3,
        F,
    ),
    (
        "sequence_no_memory",
        "sequence: {memory: false, children: [{t_ok: {ticks: 1}}, {t_ok: {ticks: 3}}]}",
        lambda: seq("sequence", memory=False, children=[ok(1), ok(3, "t_ok_2")]),
        5,
        S,
    ),
    (
        "selector_falls_back",
        "selector: {children: [{t_fail: {ticks: 2}}, {t_ok: {ticks: 2}}]}",
        lambda: sel("selector", memory=True, children=[fail(2), ok(2)]),
        5,
        S,
    ),
    (
        "selector_all_fail",
        "selector: {children: [{t_fail: {}}, {t_fail: {ticks: 2}}]}",
        lambda: sel("selector", memory=True, children=[fail(1), fail(2, "t_fail_2")]),
        4,
        F,
    ),
    (
        "selector_no_memory_reticks_first",
        "selector: {memory: false, children: [{t_fail: {}}, {t_ok: {ticks: 3}}]}",
        lambda: sel("selector", memory=False, children=[fail(1), ok(3)]),
        4,
        S,
    ),
    (
        "parallel_success_on_all",
        "parallel: {children: [{t_ok: {ticks: 1}}, {t_ok: {ticks: 3}}]}",
        lambda: par("parallel", policy=pol.SuccessOnAll(synchronise=True), children=[ok(1), ok(3, "t_ok_2")]),
        4,
        S,
    ),
    (
        "parallel_success_on_all_one_fails",
        "parallel: {children: [{t_forever: {}}, {t_fail: {ticks: 2}}]}",
        lambda: par("parallel", policy=pol.SuccessOnAll(synchronise=True), children=[TForever(name="t_forever"), fail(2)]),
        3,
        F,
    ),
    (
        "parallel_success_on_one",
        "parallel: {policy: success_on_one, children: [{t_forever: {}}, {t_ok: {ticks: 2}}]}",
        lambda: par("parallel", policy=pol.SuccessOnOne(), children=[TForever(name="t_forever"), ok(2)]),
        3,
        S,
    ),
    (
        "parallel_success_on_selected",
        "parallel: {policy: success_on_selected, selected: [slow], children: [{t_ok: {ticks: 1}}, {t_ok: {ticks: 3, name: slow}}]}",
        None,  # built below: SuccessOnSelected needs the child objects
        4,
        S,
    ),
    (
        "retry_until_success",
        "retry: {attempts: 3, child: {t_flaky: {fail_times: 2}}}",
        lambda: py_trees.decorators.Retry("retry", TFlaky(name="t_flaky", fail_times=2), num_failures=3),
        4,
        S,
    ),
    (
        "retry_gives_up",
        "retry: {attempts: 2, child: {t_flaky: {fail_times: 5}}}",
        lambda: py_trees.decorators.Retry("retry", TFlaky(name="t_flaky", fail_times=5), num_failures=2),
        3,
        F,
    ),
    (
        "repeat_count",
        "repeat: {count: 3, child: {t_ok: {ticks: 2}}}",
        lambda: py_trees.decorators.Repeat("repeat", ok(2), num_success=3),
        7,
        S,
    ),
    (
        "repeat_stops_on_failure",
        "repeat: {count: -1, child: {t_flaky: {fail_times: 0}}}",
        lambda: py_trees.decorators.Repeat("repeat", TFlaky(name="t_flaky", fail_times=0), num_success=-1),
        5,
        R,
    ),
    ("invert_failure", "invert: {child: {t_fail: {ticks: 2}}}", lambda: py_trees.decorators.Inverter("invert", fail(2)), 3, S),
    ("invert_success", "invert: {child: {t_ok: {}}}", lambda: py_trees.decorators.Inverter("invert", ok()), 2, F),
]


def _selected_case() -> py_trees.behaviour.Behaviour:
    fast, slow = ok(1), ok(3, "slow")
    return par("parallel", policy=pol.SuccessOnSelected(children=[slow], synchronise=True), children=[fast, slow])


def _tick_both(a: py_trees.behaviour.Behaviour, b: py_trees.behaviour.Behaviour, n: int) -> list[str]:
    problems = []
    for i in range(n):
        if a.status in (S, F) and i > 0 and b.status == a.status:
            break
        a.tick_once()
        b.tick_once()
        sa, sb = T.statuses(a), T.statuses(b)
        if sa != sb:
            problems.append(f"tick {i + 1}: yaml {sa}\n          py_trees {sb}")
    return problems


@pytest.mark.parametrize(("case", "yaml_tree", "factory", "ticks", "final"), CASES, ids=[c[0] for c in CASES])
def test_yaml_tree_behaves_as_py_trees(tmp_path: Path, case: str, yaml_tree: str, factory, ticks: int, final: Status) -> None:
    mission = load_mission(write_mission(tmp_path, yaml_tree), load_models=False)
    ours = T.build_tree(mission.root)
    theirs = factory() if factory is not None else _selected_case()
    for node in ours.iterate():
        node.setup(clock=MissionClock("lockstep", 50))
    problems = _tick_both(ours, theirs, ticks)
    shown = f"\nours:\n{T.render(ours)}\npy_trees:\n{T.render(theirs)}"
    assert not problems, "\n".join(problems) + shown
    assert ours.status == final, f"expected {final} after {ticks} ticks" + shown


def _run(root: py_trees.behaviour.Behaviour, clock: MissionClock, n: int) -> list[Status]:
    for node in root.iterate():
        node.setup(clock=clock)
    out = []
    for _ in range(n):
        root.tick_once()
        out.append(root.status)
        clock.advanced(clock.tick_period_s)
        if root.status != R:
            break
    return out


def test_timeout_uses_mission_clock_not_wall_time(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, "timeout: {seconds: 0.1, child: {t_forever: {}}}"), load_models=False)
    root = T.build_tree(m.root)
    clock = MissionClock("lockstep", 50)  # 20 ms ticks, no wall time involved
    statuses = _run(root, clock, 50)
    assert statuses[-1] == F, T.render(root)
    assert len(statuses) == 6, f"0.1 s at 50 Hz: fails on the 6th tick (t = 0.1 s), got {len(statuses)}\n{T.render(root)}"
    child = root.children[0]
    assert child.status == Status.INVALID and child.terminated == Status.INVALID, "the timed-out child is halted"
    assert "timed out" in T.failure_reason(root)


def test_timeout_passes_through_success(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, "timeout: {seconds: 1.0, child: {t_ok: {ticks: 3}}}"), load_models=False)
    root = T.build_tree(m.root)
    assert _run(root, MissionClock("lockstep", 50), 10) == [R, R, S]


def test_timeout_does_not_count_paused_time() -> None:
    wall = [0.0]
    clock = MissionClock("realtime", 50, wall=lambda: wall[0], sleep=lambda s: None)
    child = TForever(name="f")
    root = T.MissionTimeout("timeout", child, seconds=1.0)
    root.setup(clock=clock)
    root.tick_once()
    wall[0] = 0.5
    clock.pause()
    wall[0] = 100.0  # a long pause
    clock.resume()
    root.tick_once()
    assert root.status == R, "paused time must not count toward the timeout"
    wall[0] = 101.0
    root.tick_once()
    assert root.status == F


def test_guard_expression_halts_child_when_false(tmp_path: Path) -> None:
    m = load_mission(
        write_mission(tmp_path, 'guard: {expression: "go == True", child: {t_forever: {}}}', extra="blackboard: {go: true}\n"),
        load_models=False,
    )
    root = T.build_tree(m.root)
    bb = py_trees.blackboard.Client(name="test")
    bb.register_key("go", access=py_trees.common.Access.WRITE)
    bb.set("go", True)
    root.tick_once()
    root.tick_once()
    child = root.children[1]
    assert root.status == R and child.status == R and child.ticks == 2, T.render(root)
    bb.set("go", False)
    root.tick_once()
    assert root.status == F, T.render(root)
    assert child.status == Status.INVALID and child.terminated == Status.INVALID, "guard halts its child"
    assert child.ticks == 2, "the child is not ticked once the condition fails"
    assert "go == True" in T.failure_reason(root)


def test_guard_condition_node(tmp_path: Path) -> None:
    m = load_mission(write_mission(tmp_path, "guard: {condition: {t_fail: {ticks: 3}}, child: {t_forever: {}}}"), load_models=False)
    root = T.build_tree(m.root)
    for _ in range(2):
        root.tick_once()
    assert root.status == R, "a RUNNING condition holds"
    root.tick_once()
    assert root.status == F and root.children[1].status == Status.INVALID, T.render(root)


def test_check_and_set(tmp_path: Path) -> None:
    tree = """
sequence:
  children:
    - set: {values: {depth_mm: 0.3, label: b7}}
    - check: {expression: "depth_mm > 0.2 and label == 'b7' and missing is None"}
    - invert: {child: {check: {expression: "depth_mm * 2 < 0.5"}}}
"""
    root = T.build_tree(load_mission(write_mission(tmp_path, tree), load_models=False).root)
    for _ in range(3):
        root.tick_once()
    assert root.status == S, T.render(root)


def test_check_reports_values_when_false(tmp_path: Path) -> None:
    root = T.build_tree(
        load_mission(write_mission(tmp_path, 'check: {expression: "n > 2"}', extra="blackboard: {n: 1}\n"), load_models=False).root
    )
    bb = py_trees.blackboard.Client(name="t")
    bb.register_key("n", access=py_trees.common.Access.WRITE)
    bb.set("n", 1)
    root.tick_once()
    assert root.status == F
    assert "n=1" in T.failure_reason(root)


def test_include_with_params_and_remapped_keys(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "part.yaml").write_text(
        "params: {key: null, value: 2.5, ticks: 1}\n"
        "tree:\n"
        "  sequence:\n"
        "    name: part_${key}\n"
        "    children:\n"
        "      - t_write: {key: '${key}', value: '${value}'}\n"
        "      - t_ok: {ticks: '${ticks}'}\n"
    )
    tree = """
sequence:
  children:
    - include: {file: sub/part.yaml, params: {key: alpha, value: 7.0}}
    - include: {file: sub/part.yaml, params: {key: beta, ticks: 2}, name: second}
    - t_read: {key: alpha}
    - t_read: {key: beta}
"""
    m = load_mission(write_mission(tmp_path, tree), load_models=False)
    root = T.build_tree(m.root)
    paths = T.node_paths(root)
    assert "sequence/part_alpha/t_write" in paths and "sequence/second/t_ok" in paths, list(paths)
    for _ in range(10):
        root.tick_once()
        if root.status != R:
            break
    assert root.status == S, T.render(root)
    bb = py_trees.blackboard.Blackboard
    assert bb.get("alpha") == 7.0 and bb.get("beta") == 2.5


def test_node_paths_and_active_path(tmp_path: Path) -> None:
    m = load_mission(
        write_mission(tmp_path, "sequence: {name: main, children: [{t_ok: {}}, {retry: {attempts: 2, child: {t_forever: {}}}}]}"),
        load_models=False,
    )
    root = T.build_tree(m.root)
    root.tick_once()
    root.tick_once()
    assert T.active_path(root) == ["main", "retry", "t_forever"]
    st = T.statuses(root)
    assert st == {"main": "RUNNING", "main/t_ok": "SUCCESS", "main/retry": "RUNNING", "main/retry/t_forever": "RUNNING"}
