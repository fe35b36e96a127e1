"""Property-based fuzz of mission files: every broken mission is refused clearly and moves nothing.

Hypothesis generates broken missions from the shipped IPC inspection mission (the real skill
catalogue, robot and world): bad YAML, wrong types, unknown nodes and keys, NaN / inf / huge
numbers, deep nesting, alias bombs, include cycles, missing, binary and empty files. For each:

- the validator (:func:`executive.mission.check_mission`) returns errors, never raises; each
  error is a :class:`~skills.yamlio.FileError` that names one of the files involved, and
  located ones read ``file:line:col: ...``;
- ``onwing run`` on it (in-process, with the pack link, Zenoh and subprocesses replaced by
  spies) exits 2 with the errors on stderr, no traceback, and never creates a pack link, opens
  a Zenoh session or starts the pack;
- a sample goes through the real ``onwing validate`` command (exit 2, one summary per file, no
  traceback) and the real ``onwing run --connect`` against a real pack, which receives no
  command (its ``last_cmd_seq`` stays -1 and nothing ever fed its watchdog) until the same
  command runs a good mission.

The number of missions tried is printed at the end (``pytest -s``) for the README.
"""

from __future__ import annotations

import contextlib
import copy
import io
import re
import string
import subprocess
import sys
import time
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from executive import cli
from executive.mission import _skills, check_mission
from executive.schema import NODES
from skills.yamlio import FileError
from tests.support.fuzz import BASE, ROBOT
from tests.support.packproc import REPO, PackClient, start_pack, start_router
from tests.support.ports import free_port

# where the skill leaves are: BASE["tree"]["selector"]["children"][i]["sequence"]["children"][j]
LEAVES = [(0, j) for j in range(5)] + [(1, 0)]
SETTINGS = settings(
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
)

TRIED: list[Path] = []  # every mission file refused (for the CLI sample and the figures)
STATS = {"missions": 0, "errors": 0, "t0": time.monotonic(), "cpu0": time.process_time()}
ERR_LINE = re.compile(r"^(?P<file>.+?)(?::(?P<line>\d+):(?P<col>\d+))?: \S")


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    STATS["t0"], STATS["cpu0"] = time.monotonic(), time.process_time()
    d = tmp_path_factory.mktemp("fuzz_missions")
    (d / "bin.yaml").write_bytes(bytes(range(256)) * 4)
    return d


def _leaf(tree: dict[str, Any], where: tuple[int, int]) -> dict[str, Any]:
    i, j = where
    return tree["tree"]["selector"]["children"][i]["sequence"]["children"][j]


def _write(work: Path, text: str | bytes, name: str | None = None) -> Path:
    p = work / (name or f"m{len(TRIED):04d}.yaml")
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8")
    return p


def _dump(doc: Any) -> str:
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)


class _Spy:
    """Stands in for anything that would reach a pack; records every use."""

    calls: list[str] = []

    def __init__(self, what: str) -> None:
        self.what = what

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        _Spy.calls.append(self.what)
        raise AssertionError(f"a broken mission reached {self.what}")


def _run_cli(path: Path, work: Path) -> tuple[int, str, tuple[Any, list[FileError]]]:
    """``onwing run`` in-process with every way to a pack replaced by spies; also returns what
    the validator it called returned."""
    err = io.StringIO()
    seen: list[tuple[Any, list[FileError]]] = []

    def validator(*args: Any, **kwargs: Any) -> tuple[Any, list[FileError]]:
        out = check_mission(*args, **kwargs)
        seen.append(out)
        return out

    with (
        mock.patch("executive.mission.check_mission", validator),
        mock.patch("executive.packlink.PackLink", _Spy("PackLink")),
        mock.patch("executive.packlink.open_session", _Spy("open_session")),
        mock.patch("zenoh.open", _Spy("zenoh.open")),
        mock.patch("subprocess.Popen", _Spy("subprocess.Popen")),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        rc = cli.main(["run", str(path), "--headless", "--no-record", "--out", str(work / "runs")])
    assert len(seen) == 1, "onwing run must validate the mission once, first"
    return rc, err.getvalue(), seen[0]


def refused(path: Path, work: Path, *, located: bool = True, files: set[str] | None = None) -> list[FileError]:
    """Assert ``path`` is refused clearly by ``onwing run`` (the validator it runs first, then
    its exit code and stderr) and that nothing reached a pack; return the errors."""
    n_calls = len(_Spy.calls)
    rc, err, (mission, errors) = _run_cli(path, work)
    assert mission is None and errors, f"{path} was accepted:\n{path.read_text(errors='replace')[:2000]}"
    allowed = {str(path), *(files or set())}
    for e in errors:
        assert isinstance(e, FileError)
        assert e.message.strip(), e
        assert str(e).startswith(e.file)
        if e.file not in allowed:  # a file the mission names (robot, world, path): must exist or be named
            assert Path(e.file).exists() or e.file in path.read_text(errors="replace"), e
    if located:
        assert any(e.line >= 1 and e.col >= 1 for e in errors), [str(e) for e in errors]
    assert rc == 2, err
    assert "Traceback" not in err and len(_Spy.calls) == n_calls
    assert "nothing was started" in err
    lines = err.strip().splitlines()
    assert len(lines) == len(errors) + 1
    for line in lines[:-1]:
        assert ERR_LINE.match(line), line
    TRIED.append(path)
    STATS["missions"] += 1
    STATS["errors"] += len(errors)
    return errors


def test_the_base_mission_is_valid(work: Path) -> None:
    mission, errors = check_mission(_write(work, _dump(BASE), "base.yaml"))
    assert errors == [] and mission is not None


# ----------------------------------------------------------------------------- bad YAML
_YAML_CHARS = list(":[]{}\t&*!|>'\"%@`,#-?")


@settings(SETTINGS, max_examples=100)
@given(data=st.data())
def test_bad_yaml_is_located(work: Path, data: st.DataObject) -> None:
    text = _dump(BASE)
    kind = data.draw(st.sampled_from(["insert", "tab_indent", "truncate_flow", "delete", "unclosed_quote"]))
    lines = text.splitlines(keepends=True)
    if kind == "insert":
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(0, len(text)))
            text = text[:i] + data.draw(st.sampled_from(_YAML_CHARS)) * data.draw(st.integers(1, 3)) + text[i:]
    elif kind == "tab_indent":
        indented = [i for i, ln in enumerate(lines) if ln.startswith("  ")]
        i = data.draw(st.sampled_from(indented))
        lines[i] = "\t" + lines[i].lstrip(" ")
        text = "".join(lines)
    elif kind == "truncate_flow":
        flat = yaml.safe_dump(BASE, default_flow_style=True, width=10_000)
        text = flat[: data.draw(st.integers(1, len(flat) - 2))]
    elif kind == "delete":
        spots = [m.start() for m in re.finditer(r"[:\]}\-]", text)]
        for i in sorted(data.draw(st.lists(st.sampled_from(spots), min_size=1, max_size=4, unique=True)), reverse=True):
            text = text[:i] + text[i + 1 :]
    else:
        i = data.draw(st.sampled_from([m.end() for m in re.finditer(r": ", text)]))
        text = text[:i] + data.draw(st.sampled_from(["'", '"'])) + text[i:]
    try:
        yaml.safe_load(text)
        assume(False)  # still valid YAML: not this test's case
    except yaml.YAMLError:
        pass
    errs = refused(_write(work, text), work)
    assert any("YAML" in e.message for e in errs)


# ----------------------------------------------------------------------------- wrong types
def _wrong_for(kind: type) -> st.SearchStrategy[Any]:
    text = st.text(string.ascii_letters + " _-", min_size=1, max_size=12)
    num = st.one_of(st.integers(-1000, 1000), st.floats(-1e6, 1e6, allow_nan=False))
    lst = st.lists(st.integers(0, 9), min_size=0, max_size=3)
    dct = st.dictionaries(st.sampled_from(["a", "b", "x_mm"]), st.integers(0, 9), min_size=1, max_size=2)
    boolean = st.booleans()
    options: dict[type, list[st.SearchStrategy[Any]]] = {
        float: [text, lst, dct, boolean],
        int: [text, lst, dct, boolean, st.floats(0.1, 0.9)],
        str: [num, lst, dct, boolean],
        bool: [text, num, lst, dct],
        list: [text, num, dct, boolean],
        dict: [text, num, lst, boolean],
    }
    return st.one_of(*options[kind])


@settings(SETTINGS, max_examples=100)
@given(data=st.data())
def test_wrong_types_are_refused(work: Path, data: st.DataObject) -> None:
    doc = copy.deepcopy(BASE)
    skills = _skills()
    where = data.draw(st.sampled_from(["top", "leaf", "composite"]))
    if where == "top":
        key = data.draw(st.sampled_from(["mission", "description", "robot", "world", "tick_hz", "blackboard", "tree"]))
        kind = {"tick_hz": float, "blackboard": dict, "tree": dict}.get(key, str)
        doc[key] = data.draw(_wrong_for(kind))
    elif where == "leaf":
        leaf = _leaf(doc, data.draw(st.sampled_from(LEAVES[:4])))
        (skill, params) = next(iter(leaf.items()))
        p = data.draw(st.sampled_from([p for p in skills[skill].params if p.type in (float, str, bool, list)]))
        params[p.name] = data.draw(_wrong_for(p.type))
    else:
        body = doc["tree"]["selector"]
        field = data.draw(st.sampled_from(["name", "memory", "children"]))
        body[field] = data.draw(_wrong_for({"name": str, "memory": bool, "children": list}[field]))
    refused(_write(work, _dump(doc)), work)


# ----------------------------------------------------------------------------- unknown names
_known = set(NODES) | set(_skills())
_ident = st.from_regex(r"[a-z][a-z_]{2,14}", fullmatch=True)


@settings(SETTINGS, max_examples=80)
@given(data=st.data())
def test_unknown_nodes_fields_and_keys_are_refused(work: Path, data: st.DataObject) -> None:
    doc = copy.deepcopy(BASE)
    kind = data.draw(st.sampled_from(["node", "skill_param", "top_key", "composite_field", "pack_key"]))
    if kind == "node":
        name = data.draw(_ident.filter(lambda s: s not in _known))
        w = data.draw(st.sampled_from(LEAVES))
        leaf = _leaf(doc, w)
        (old, body) = next(iter(leaf.items()))
        leaf.clear()
        leaf[name] = body
    elif kind == "skill_param":
        leaf = _leaf(doc, data.draw(st.sampled_from(LEAVES[:5])))
        (skill, params) = next(iter(leaf.items()))
        names = {p.name for p in _skills()[skill].params} | {"name"}
        params[data.draw(_ident.filter(lambda s: s not in names))] = data.draw(st.integers(0, 9))
    elif kind == "top_key":
        doc[data.draw(_ident.filter(lambda s: s not in BASE and s != "params"))] = data.draw(st.integers(0, 9))
    elif kind == "composite_field":
        doc["tree"]["selector"][data.draw(_ident.filter(lambda s: s not in ("name", "memory", "children")))] = 1
    else:
        doc["pack"] = {data.draw(_ident.filter(lambda s: s not in ("connect", "robot_id"))): "x"}
    refused(_write(work, _dump(doc)), work)


# ----------------------------------------------------------------------------- numbers
@settings(SETTINGS, max_examples=100)
@given(data=st.data())
def test_nan_inf_huge_and_out_of_range_numbers_are_refused(work: Path, data: st.DataObject) -> None:
    doc = copy.deepcopy(BASE)
    leaf = _leaf(doc, data.draw(st.sampled_from(LEAVES[:4])))
    (skill, params) = next(iter(leaf.items()))
    p = data.draw(st.sampled_from([p for p in _skills()[skill].params if p.type is float]))
    assert p.maximum is not None and p.minimum is not None
    value = data.draw(
        st.one_of(
            st.sampled_from([float("nan"), float("inf"), float("-inf")]),
            st.integers(309, 3000).map(lambda k: 10**k),  # beyond any float
            st.integers(309, 3000).map(lambda k: -(10**k)),
            st.floats(p.maximum * 1.001 + 1e-9, 1e308, allow_nan=False, allow_infinity=False),
            st.floats(-1e308, p.minimum - 1e-6 - abs(p.minimum) * 1e-3, allow_nan=False, allow_infinity=False),
        )
    )
    if data.draw(st.booleans()):
        params[p.name] = value
    else:
        doc["tick_hz"] = value if not isinstance(value, float) or value != value or abs(value) > 1000 else 1e6
    refused(_write(work, _dump(doc)), work)


# ----------------------------------------------------------------------------- structure
@settings(SETTINGS, max_examples=50)
@given(data=st.data())
def test_deep_nesting_and_alias_bombs_are_refused(work: Path, data: st.DataObject) -> None:
    kind = data.draw(st.sampled_from(["deep_flow", "deep_block", "alias_bomb", "self_alias"]))
    bottom = data.draw(st.sampled_from(["{no_such_skill: {}}", "{hold: {duration_s: fast}}", "{hold: {duration_s: .nan}}"]))
    if kind == "deep_flow":
        depth = data.draw(st.integers(20, 1500))
        deco = data.draw(st.sampled_from(["invert: {child: %s}", "retry: {attempts: 2, child: %s}", "sequence: {children: [%s]}"]))
        t = bottom
        for _ in range(depth):
            t = "{" + deco % t + "}"
        text = f"robot: {ROBOT}\ntree: {t}\n"
    elif kind == "deep_block":
        depth = data.draw(st.integers(20, 300))
        out, ind = [], "  "
        for _ in range(depth):
            out.append(f"{ind}invert:\n{ind}  child:")
            ind += "    "
        text = f"robot: {ROBOT}\ntree:\n" + "\n".join(out) + f" {bottom}\n"
    elif kind == "alias_bomb":
        width = data.draw(st.integers(10, 16))
        levels = data.draw(st.integers(5, 8))
        lines = ["a0: &a0 [" + ", ".join(["x"] * width) + "]"]
        for k in range(1, levels):
            lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * width) + "]")
        text = f"robot: {ROBOT}\n" + "\n".join(lines) + f"\ntree: {{sequence: {{children: *a{levels - 1}}}}}\n"
    else:
        text = f"robot: {ROBOT}\ntree: &t {{sequence: {{children: [*t]}}}}\n"
    t0 = time.monotonic()
    refused(_write(work, text), work)
    took = time.monotonic() - t0
    assert took < 10.0, (
        f"refusing a {kind} took {took:.1f} s: the bound is 10 s (an alias bomb once took 82 s; refusals take well under 1 s)"
    )


# ----------------------------------------------------------------------------- includes and files
@settings(SETTINGS, max_examples=60)
@given(data=st.data())
def test_include_cycles_and_bad_includes_are_refused(work: Path, data: st.DataObject) -> None:
    n = len(TRIED)
    kind = data.draw(st.sampled_from(["cycle", "missing", "not_a_subtree", "bad_yaml", "binary", "missing_param", "unknown_param"]))
    files: set[str] = set()

    def sub(i: int) -> Path:
        return work / f"inc{n:04d}_{i}.yaml"

    if kind == "cycle":
        k = data.draw(st.integers(1, 5))
        for i in range(k):
            body: dict[str, Any] = {"sequence": {"children": [{"hold": {"duration_s": 1.0}}, {"include": {"file": sub((i + 1) % k).name}}]}}
            sub(i).write_text(_dump({"tree": body}))
            files.add(str(sub(i)))
        target = sub(0).name
    elif kind == "missing":
        target = data.draw(_ident) + ".yaml"
    else:
        content: str | bytes = {
            "not_a_subtree": _dump(data.draw(st.sampled_from([[1, 2], "text", {"params": {}}, {"trees": {}}]))),
            "bad_yaml": "tree: {sequence: {children: [\n",
            "binary": b"\xff\xfe\x00tree",
            "missing_param": _dump({"params": {"blade": None}, "tree": {"inspect": {"blade": "${blade}"}}}),
            "unknown_param": _dump({"params": {}, "tree": {"hold": {"duration_s": 1.0}}}),
        }[kind]
        p = sub(0)
        p.write_bytes(content) if isinstance(content, bytes) else p.write_text(content)
        files.add(str(p))
        target = p.name
    inc: dict[str, Any] = {"file": target}
    if kind == "unknown_param":
        inc["params"] = {data.draw(_ident): 1}
    doc = copy.deepcopy(BASE)
    doc["tree"]["selector"]["children"][0]["sequence"]["children"].insert(data.draw(st.integers(0, 5)), {"include": inc})
    errs = refused(_write(work, _dump(doc)), work, files=files, located=kind != "binary")
    if kind == "cycle":
        assert any("include cycle" in e.message for e in errs)


@settings(SETTINGS, max_examples=50)
@given(data=st.data())
def test_missing_binary_and_empty_files_are_refused(work: Path, data: st.DataObject) -> None:
    kind = data.draw(
        st.sampled_from(["robot", "world", "path_file", "robot_dir", "robot_binary", "mission_binary", "empty", "scalar", "comments"])
    )
    doc = copy.deepcopy(BASE)
    missing = str(work / (data.draw(_ident) + ".yaml"))
    located = True
    if kind in ("robot", "world"):
        doc[kind] = missing
    elif kind == "path_file":
        _leaf(doc, (0, 1))["tip_follow"]["path_file"] = missing
    elif kind == "robot_dir":
        doc["robot"] = str(work)
    elif kind == "robot_binary":
        doc["robot"] = str(work / "bin.yaml")
        located = False
    if kind == "mission_binary":
        text: str | bytes = data.draw(st.binary(min_size=1, max_size=200).filter(lambda b: not _utf8(b))) + b"\xff"
        located = False
    elif kind == "empty":
        text = data.draw(st.sampled_from(["", "\n", "   \n\n"]))
    elif kind == "scalar":
        text = data.draw(st.sampled_from(["42\n", "just text\n", "- a\n- b\n", "null\n", "[1, 2]\n"]))
    elif kind == "comments":
        text = "# only a comment\n" * data.draw(st.integers(1, 5))
    else:
        text = _dump(doc)
    refused(_write(work, text), work, located=located, files={str(work / "bin.yaml")})


def _utf8(b: bytes) -> bool:
    try:
        b.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


# ----------------------------------------------------------------------------- the real commands
def test_onwing_validate_refuses_a_sample_with_exit_2_and_no_traceback(work: Path) -> None:
    sample = TRIED[:: max(1, len(TRIED) // 60)] or [_write(work, "tree: {nope: {}}\n", "fallback.yaml")]
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "validate", "--quiet", *map(str, sample)],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    summaries = [ln for ln in proc.stderr.splitlines() if re.search(r": \d+ problems?$", ln)]
    assert len(summaries) == len(sample)


def test_onwing_run_on_broken_missions_sends_nothing_to_a_real_pack(work: Path) -> None:
    broken = [
        _write(work, "robot: " + ROBOT + "\ntree: {sequence: {children: [{uncoil: {feed_mm: .nan}}]}}\n", "run_nan.yaml"),
        _write(work, "robot: " + ROBOT + "\ntree: {sequence: {children: [{uncoil: {feed_mm: 20}}, {blendd: {}}]}}\n", "run_unknown.yaml"),
        _write(work, "robot: " + ROBOT + "\ntree: {sequence: {children: [{uncoil: {feed_mm: 20}}, \n", "run_syntax.yaml"),
    ]
    port = free_port()
    # one interpreter runs `onwing run --connect` on each file (the CLI's own main, real Zenoh)
    script = (
        "import sys\nfrom executive import cli\n"
        "for p in sys.argv[2:]:\n"
        "    rc = cli.main(['run', p, '--connect', sys.argv[1], '--id', 'fz1', '--headless', '--no-record', '--out', 'runs'])\n"
        "    print('EXIT', rc, flush=True)\n"
    )
    with start_router(port), start_pack(port, "fz1", timeout_s=60.0) as pack:
        proc = subprocess.run(
            [sys.executable, "-c", script, f"tcp/127.0.0.1:{port}", *map(str, broken)],
            capture_output=True,
            text=True,
            cwd=str(work),
            timeout=60,
        )
        assert proc.stdout.split() == ["EXIT", "2"] * len(broken), proc.stdout + proc.stderr
        assert "Traceback" not in proc.stderr and proc.stderr.count("nothing was started") == len(broken), proc.stderr
        with PackClient(port, "fz1") as c:
            tel = c.state()
        assert pack.proc.poll() is None
        assert tel.last_cmd_seq == -1 and not tel.watchdog_ok and tel.state == "hold" and tel.sim_time_s == 0.0
        # the same command on a good mission does reach the pack
        good = _write(work, "robot: " + ROBOT + "\ntree: {sequence: {children: [{wait: {duration_s: 0.1}}]}}\n", "run_good.yaml")
        proc = subprocess.run(
            [sys.executable, "-c", script, f"tcp/127.0.0.1:{port}", str(good)], capture_output=True, text=True, cwd=str(work), timeout=120
        )
        assert proc.stdout.splitlines()[-1] == "EXIT 0" and "outcome   SUCCEEDED" in proc.stdout, proc.stdout + proc.stderr
        with PackClient(port, "fz1") as c:
            tel = c.state()
        assert tel.last_cmd_seq > 0 and tel.sim_time_s >= 0.1, tel


def test_figures() -> None:
    """Print the figures for the README (run with -s)."""
    took, cpu = time.monotonic() - STATS["t0"], time.process_time() - STATS["cpu0"]
    print(
        f"\nmission fuzz: {STATS['missions']} broken missions, {STATS['errors']} errors reported, all refused, "
        f"{took:.1f} s wall ({cpu:.1f} s CPU in the test process)"
    )
    if STATS["missions"]:
        assert STATS["missions"] >= 500
