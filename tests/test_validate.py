"""Validation catches every class of mistake, each located at file:line:col, all at once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from executive.mission import check_mission
from tests.support.missions import ROBOT

pytestmark = pytest.mark.usefixtures("test_registry")

REPO = Path(__file__).resolve().parents[1]


def errors_of(tmp: Path, text: str, name: str = "m.yaml") -> list[str]:
    p = tmp / name
    p.write_text(text.replace("ROBOT", str(ROBOT)))
    mission, errors = check_mission(p, load_models=False)
    assert (mission is None) == bool(errors)
    return [str(e) for e in errors]


def one(errors: list[str], *needles: str) -> str:
    hits = [e for e in errors if all(n in e for n in needles)]
    assert len(hits) == 1, f"expected one error with {needles}, got:\n" + "\n".join(errors)
    return hits[0]


def test_good_mission_has_no_errors(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  sequence:\n    children:\n      - t_write: {key: a}\n      - t_read: {key: a}\n"
    assert errors_of(tmp_path, text) == []


def test_yaml_syntax_error_is_located(tmp_path: Path) -> None:
    errs = errors_of(tmp_path, "robot: ROBOT\ntree:\n  sequence: {children: [\n    {t_ok: {}\n")
    assert len(errs) == 1
    assert errs[0].startswith(f"{tmp_path / 'm.yaml'}:") and "YAML syntax error" in errs[0]
    line = int(errs[0].split(":")[1])
    assert line in (4, 5)


TREE_ERRORS = [
    # (tree line 5, needles, the text the error must point at)
    ("      - t_okk: {}", ("unknown node type 't_okk'", "did you mean 't_ok'?"), "t_okk"),
    ("      - sequense: {children: [{t_ok: {}}]}", ("unknown node type 'sequense'", "did you mean 'sequence'?"), "sequense"),
    ("      - t_params: {}", ("needs parameter 'length_mm'",), "t_params"),
    ("      - t_params: {length_mm: 5, lenght: 3}", ("has no parameter 'lenght'", "did you mean 'length_mm'?"), "lenght"),
    ("      - t_params: {length_mm: fast}", ("expected a number mm, got 'fast'",), "length_mm"),
    ("      - t_params: {length_mm: 5, count: 2.5}", ("expected a whole number",), "count"),
    ("      - t_params: {length_mm: 500}", ("500 mm is out of range", "[0, 100] mm"), "length_mm"),
    ("      - t_params: {length_mm: 5, mode: fats}", ("'fats' is not one of fast, slow", "did you mean 'fast'?"), "mode"),
    ("      - t_params: {length_mm: 5, flag: 1}", ("expected true or false",), "flag"),
    ("      - t_params: {length_mm: 5, xyz_mm: [1, 2]}", ("has 2 items, expected 3",), "xyz_mm"),
    ("      - t_params: {length_mm: 5, path_file: nowhere.yaml}", ("file 'nowhere.yaml' not found",), "path_file"),
    ("      - retry: {child: {t_ok: {}}}", ("retry needs parameter 'attempts'",), "retry"),
    ("      - retry: {attempts: 0, child: {t_ok: {}}}", ("0 is out of range",), "attempts"),
    ("      - timeout: {seconds: 1}", ("timeout needs a child",), "timeout"),
    ("      - timeout: {seconds: -1, child: {t_ok: {}}}", ("-1 s is out of range",), "seconds"),
    ("      - repeat: {count: 0, child: {t_ok: {}}}", ("count 0 would never run",), "count"),
    ("      - guard: {child: {t_ok: {}}}", ("exactly one of expression or condition",), "guard"),
    ('      - guard: {expression: "a >", child: {t_ok: {}}}', ("does not parse",), "expression"),
    ('      - check: {expression: "__import__(1)"}', ("not allowed",), "expression"),
    ("      - sequence: {children: []}", ("needs a non-empty list of children",), "sequence"),
    ("      - parallel: {policy: success_on_selected, selected: [nope], children: [{t_ok: {}}]}", ("'nope' names no child",), "nope"),
    ("      - parallel: {policy: success_on_some, children: [{t_ok: {}}]}", ("not one of", "did you mean 'success_on_one'?"), "policy"),
    ("      - {t_ok: {}, t_fail: {}}", ("expected a node, got a mapping with 2 keys",), "{t_ok"),
    ("      - t_ok: 3", ("must be a mapping",), "t_ok"),
]


@pytest.mark.parametrize(("line", "needles", "anchor"), TREE_ERRORS, ids=[n[0] for _, n, _ in TREE_ERRORS])
def test_node_errors_are_located(tmp_path: Path, line: str, needles: tuple[str, ...], anchor: str) -> None:
    text = f"robot: ROBOT\ntree:\n  sequence:\n    children:\n{line}\n"
    errs = errors_of(tmp_path, text)
    e = one(errs, *needles)
    where = f"5:{line.index(anchor) + 1}"
    assert e.startswith(f"{tmp_path / 'm.yaml'}:{where}:"), e
    assert "(" in e and e.endswith(")"), f"every error says what to do: {e}"


def test_top_level_errors(tmp_path: Path) -> None:
    text = "robott: ROBOT\ntick_hz: 5000\npack: {connect: 'nonsense', robot_id: 'a/b'}\nblackboard: {1x: 2}\ntree:\n  t_ok: {}\n"
    errs = errors_of(tmp_path, text)
    one(errs, "m.yaml:1:1:", "unknown mission key 'robott'", "did you mean 'robot'?")
    one(errs, "the mission needs 'robot'")
    one(errs, "m.yaml:2:1:", "5000 Hz is out of range")
    one(errs, "m.yaml:3:8:", "invalid Zenoh endpoint")
    one(errs, "m.yaml:3:29:", "invalid robot id")
    one(errs, "m.yaml:4:14:", "invalid blackboard name '1x'")


def test_robot_file_missing_relative_to_mission(tmp_path: Path) -> None:
    sub = tmp_path / "m"
    sub.mkdir()
    errs = errors_of(sub, "robot: robots/none.yaml\ntree: {t_ok: {}}\n")
    e = one(errs, "file 'robots/none.yaml' not found")
    assert str(sub / "robots" / "none.yaml") in e and ":1:1:" in e


def test_all_errors_reported_at_once(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  sequence:\n    children:\n      - t_okk: {}\n      - t_params: {length_mm: -1}\n      - t_read: {key: nope}\n"
    errs = errors_of(tmp_path, text)
    assert len(errs) == 3, errs
    assert [e.split(":")[1] for e in errs] == ["5", "6", "7"]


# --------------------------------------------------------------------- dataflow
def test_read_before_write_in_sequence_order(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  sequence:\n    children:\n      - t_read: {key: d}\n      - t_write: {key: d}\n"
    e = one(errors_of(tmp_path, text), "reads blackboard entry 'd' before anything writes it")
    assert ":5:9:" in e and "t_write writes it" in e


def test_write_then_read_is_fine_and_initial_values_count(tmp_path: Path) -> None:
    text = "robot: ROBOT\nblackboard: {d0: 1}\ntree:\n  sequence:\n    children:\n      - t_read: {key: d0}\n      - t_write: {key: d}\n      - t_read: {key: d}\n"
    assert errors_of(tmp_path, text) == []


def test_selector_alternatives_do_not_guarantee_writes(tmp_path: Path) -> None:
    text = (
        "robot: ROBOT\ntree:\n  sequence:\n    children:\n"
        "      - selector: {children: [{t_write: {key: a}}, {t_write: {key: b}}]}\n"
        "      - t_read: {key: a}\n"
    )
    one(errors_of(tmp_path, text), ":6:9:", "reads blackboard entry 'a'")
    both = (
        "robot: ROBOT\ntree:\n  sequence:\n    children:\n"
        "      - selector: {children: [{t_write: {key: a}}, {sequence: {children: [{t_ok: {}}, {t_write: {key: a}}]}}]}\n"
        "      - t_read: {key: a}\n"
    )
    assert errors_of(tmp_path, both) == [], "every alternative writes a"


def test_selector_later_child_cannot_rely_on_earlier_failed_one(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  selector:\n    children:\n      - t_write: {key: a}\n      - t_read: {key: a}\n"
    one(errors_of(tmp_path, text), ":6:9:", "'a'")


def test_parallel_siblings_and_invert(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  parallel:\n    children:\n      - t_write: {key: a}\n      - t_read: {key: a}\n"
    one(errors_of(tmp_path, text), ":6:9:", "'a'")
    inv = "robot: ROBOT\ntree:\n  sequence:\n    children:\n      - invert: {child: {t_write: {key: a}}}\n      - t_read: {key: a}\n"
    one(errors_of(tmp_path, inv), ":6:9:", "'a'")


def test_expressions_are_reads_but_existence_tests_are_not(tmp_path: Path) -> None:
    text = (
        'robot: ROBOT\ntree:\n  sequence:\n    children:\n      - check: {expression: "a is None"}\n      - check: {expression: "b > 1"}\n'
    )
    errs = errors_of(tmp_path, text)
    # located at the name inside the expression (line 6, column of the b), not at the node
    assert len(errs) == 1 and "'b'" in errs[0] and f":6:{text.splitlines()[5].index('b > 1') + 1}:" in errs[0], errs


def test_placeholder_keys_follow_params(tmp_path: Path) -> None:
    text = "robot: ROBOT\ntree:\n  sequence:\n    children:\n      - t_write: {key: defect_b7}\n      - t_read: {key: defect_b7}\n      - t_read: {key: defect}\n"
    errs = errors_of(tmp_path, text)
    assert len(errs) == 1 and "'defect'" in errs[0]


# --------------------------------------------------------------------- includes
def test_include_cycle(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("tree:\n  include: {file: b.yaml}\n")
    (tmp_path / "b.yaml").write_text("tree:\n  sequence:\n    children:\n      - include: {file: a.yaml}\n")
    errs = errors_of(tmp_path, "robot: ROBOT\ntree:\n  include: {file: a.yaml}\n")
    e = one(errs, "include cycle")
    assert e.startswith(f"{tmp_path / 'b.yaml'}:4:19:"), e
    assert "a.yaml -> b.yaml -> a.yaml" in e


def test_include_of_itself(tmp_path: Path) -> None:
    errs = errors_of(tmp_path, "robot: ROBOT\ntree:\n  include: {file: m.yaml}\n")
    one(errs, "m.yaml:3:13:", "include cycle: m.yaml -> m.yaml")


def test_include_params_and_errors_inside_the_included_file(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(
        "params: {count: null}\ntree:\n  sequence:\n    children:\n      - t_ok: {ticks: '${count}'}\n      - t_okk: {}\n"
    )
    errs = errors_of(tmp_path, "robot: ROBOT\ntree:\n  include: {file: s.yaml, params: {cuont: 1}}\n")
    one(errs, "m.yaml:3:36:", "declares no parameter 'cuont'", "did you mean 'count'?")
    one(errs, "m.yaml:3:3:", "needs parameter 'count'")
    one(errs, f"{tmp_path / 's.yaml'}:6:9:", "unknown node type 't_okk'")


def test_include_file_missing(tmp_path: Path) -> None:
    one(errors_of(tmp_path, "robot: ROBOT\ntree:\n  include: {file: nope.yaml}\n"), ":3:13:", "file 'nope.yaml' not found")


# --------------------------------------------------------------------- CLI
def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "executive.cli", *args], capture_output=True, text=True, cwd=str(cwd), timeout=60)


def test_the_real_catalogue_imports_in_a_fresh_process() -> None:
    """The CLI tests below and ``onwing run`` need every shipped skill: a catalogue that does not
    import fails here with its traceback (it is never a reason to skip)."""
    r = subprocess.run(
        [sys.executable, "-c", "import skills.behaviours.catalog"], capture_output=True, text=True, cwd=str(REPO), timeout=120
    )
    assert r.returncode == 0, f"skills/behaviours/catalog.py does not import:\n{r.stderr[-3000:]}"


def test_cli_validate_and_run_exit_2_without_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"robot: {ROBOT}\ntree:\n  sequence:\n    children:\n      - no_such_skill: {{}}\n      - sequence: {{children: []}}\n")
    r = _cli("validate", str(bad), cwd=REPO)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith(str(bad))]
    assert any(":5:9:" in ln and "unknown node type 'no_such_skill'" in ln for ln in lines), r.stderr
    assert any(":6:9:" in ln and "non-empty list of children" in ln for ln in lines), r.stderr
    assert "Traceback" not in r.stderr
    out = tmp_path / "runs"
    r = _cli("run", str(bad), "--headless", "--out", str(out), cwd=REPO)
    assert r.returncode == 2 and "nothing was started" in r.stderr, r.stderr
    assert not out.exists(), "a bad mission must not start a pack, a recording or a journal"


# --------------------------------------------------------------------- robustness
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_names = st.sampled_from(
    [
        "sequence",
        "selector",
        "parallel",
        "retry",
        "timeout",
        "repeat",
        "invert",
        "guard",
        "check",
        "set",
        "include",
        "t_ok",
        "t_params",
        "t_read",
        "children",
        "child",
        "name",
        "attempts",
        "seconds",
        "expression",
        "file",
        "x",
    ]
)
_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**12), 10**12), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)
)
_values = st.recursive(
    _scalars, lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(_names, inner, max_size=3)), max_leaves=12
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tree=_values)
def test_any_tree_gets_errors_never_a_traceback(tmp_path: Path, tree: object) -> None:
    import yaml

    p = tmp_path / "fuzz.yaml"
    p.write_text(yaml.safe_dump({"robot": str(ROBOT), "tree": tree}))
    mission, errors = check_mission(p, load_models=False)
    assert (mission is None) == bool(errors)
    for e in errors:
        assert str(e).startswith(str(p)) and e.message
