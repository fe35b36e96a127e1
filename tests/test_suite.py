"""The test suite's own rules: helpers live in tests/support (never in a test module another one
imports), the shared fixtures are defined once, and a test run that leaves a process running
fails (tests/conftest.py; proven here on inner pytest runs)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import psutil

from tests.support import REPO

TESTS = REPO / "tests"


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def _rel(path: Path) -> str:
    return path.relative_to(REPO).as_posix()


def test_no_test_module_imports_another_test_module_or_the_conftest() -> None:
    found = set()
    for path in sorted(TESTS.rglob("*.py")):
        for mod in _imports(path):
            last = mod.split(".")[-1]
            if mod.startswith("tests.") and (last.startswith("test_") or last == "conftest"):
                found.add((_rel(path), mod))
    assert not found, f"move the helpers these import into tests/support (fixtures into tests/conftest.py): {sorted(found)}"


def test_bench_imports_only_tests_support() -> None:
    bad = sorted(
        (_rel(p), mod)
        for p in (REPO / "bench").glob("*.py")
        for mod in _imports(p)
        if (mod == "tests" or mod.startswith("tests.")) and not (mod == "tests.support" or mod.startswith("tests.support."))
    )
    assert not bad, f"bench/ imports test code outside tests/support: {bad}"
    assert any(mod.startswith("tests.support") for p in (REPO / "bench").glob("*.py") for mod in _imports(p)), "the check saw no import"


def test_helpers_are_not_named_like_tests() -> None:
    assert (TESTS / "support" / "__init__.py").is_file()
    named = [_rel(p) for p in (TESTS / "support").rglob("test_*.py")]
    assert not named, f"a helper named test_* is collected as a test module: {named}"
    helpers_outside = [
        _rel(p) for p in TESTS.glob("*.py") if not p.name.startswith("test_") and p.name not in ("__init__.py", "conftest.py")
    ]
    assert not helpers_outside, f"helpers belong in tests/support: {helpers_outside}"


def test_arm_and_world_fixtures_are_defined_once_in_the_conftest() -> None:
    where: dict[str, list[str]] = {"arm": [], "world": []}
    for path in sorted(TESTS.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and node.name in where and node.decorator_list:
                where[node.name].append(_rel(path))
    assert where == {"arm": ["tests/conftest.py"], "world": ["tests/conftest.py"]}, where


# ----------------------------------------------------------------------------- stray processes
def _inner_pytest(tmp_path: Path, body: str) -> subprocess.CompletedProcess[str]:
    """``python -m pytest`` on one test file in ``tmp_path``, with this suite's conftest as a plugin."""
    (tmp_path / "test_inner.py").write_text(textwrap.dedent(body), encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest", "test_inner.py"]
    return subprocess.run(cmd, cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=120)


def _running_with(text: str) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and any(text in a for a in p.info["cmdline"] or []):
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


def test_an_inner_run_that_leaves_processes_running_fails_and_they_are_killed(tmp_path: Path) -> None:
    child, orphan = f"stray_child_{os.getpid()}", f"stray_orphan_{os.getpid()}"
    result = _inner_pytest(
        tmp_path,
        f"""
        import subprocess, sys, time

        def test_starts_a_child_and_forgets_it():
            subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", "{child}"])

        def test_starts_a_grandchild_whose_parent_exits():
            # the grandchild is re-parented to init: only the environment marker ties it to the run
            code = "import subprocess, sys; subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(300)', '{orphan}'], start_new_session=True)"
            subprocess.run([sys.executable, "-c", code], check=True)
            time.sleep(0.2)
        """,
    )
    out = result.stdout + result.stderr
    assert "2 passed, 2 left running" in out, out
    assert result.returncode == 1, f"the inner run should fail (exit 1), got {result.returncode}:\n{out}"
    assert "processes left running" in out and child in out and orphan in out, out
    assert not _running_with(child) and not _running_with(orphan), "the session check kills what it reports"


def test_an_inner_run_that_stops_its_processes_passes(tmp_path: Path) -> None:
    marker = f"tidy_child_{os.getpid()}"
    result = _inner_pytest(
        tmp_path,
        f"""
        import subprocess, sys

        def test_starts_a_child_and_stops_it():
            p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", "{marker}"])
            p.terminate()
            p.wait(10)
        """,
    )
    out = result.stdout + result.stderr
    assert result.returncode == 0 and "1 passed" in out and "processes left running" not in out, out
