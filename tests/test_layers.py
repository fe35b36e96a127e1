"""The layout holds: the import contracts pass and fail when broken, no long functions, no name
twice, every skill's test beside its name."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("skills", "executive", "hw_sim")
MAX_FUNCTION_LINES = 150


def _lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("lint-imports")
    assert exe, "import-linter is not installed (pip install -e '.[test]')"
    env = {"PYTHONPATH": str(root), "PATH": str(Path(sys.executable).parent)}
    return subprocess.run([exe, "--config", str(root / "pyproject.toml")], cwd=root, capture_output=True, text=True, env=env, timeout=120)


def _copy_tree(dst: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", dst / "pyproject.toml")
    return dst


def test_the_import_contracts_hold() -> None:
    r = _lint_imports(REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    text = " ".join(r.stdout.split())
    for name in (LAYERS, SIMULATOR, NOT_IMPORTED, ACYCLIC):
        assert f"{name} KEPT" in text, r.stdout


LAYERS = "layers: executive > behaviours > planning > solvers | world > models > pack | yamlio"
SIMULATOR = "the simulator uses the models, the world and the pack contract only"
NOT_IMPORTED = "nothing imports the simulator (it is started as a process)"
ACYCLIC = "no import cycles between sibling modules"


@pytest.mark.parametrize(
    ("module", "line", "broken"),
    [
        ("skills/models/arm.py", "import skills.behaviours.registry", LAYERS),
        ("skills/solvers/sbend.py", "import skills.world.model", LAYERS),
        ("skills/behaviours/hold.py", "import executive.journal", LAYERS),
        ("hw_sim/motors.py", "import skills.solvers.tip_follower", SIMULATOR),
        ("executive/runner.py", "import hw_sim.sim", NOT_IMPORTED),
        ("skills/world/model.py", "import skills.world.cameras", ACYCLIC),
    ],
)
def test_a_contract_broken_on_purpose_fails(tmp_path: Path, module: str, line: str, broken: str) -> None:
    root = _copy_tree(tmp_path)
    f = root / module
    f.write_text(f.read_text() + f"\n{line}  # broken on purpose\n")
    r = _lint_imports(root)
    assert r.returncode != 0, r.stdout
    assert f"{broken} BROKEN" in " ".join(r.stdout.split()), r.stdout


def _functions() -> list[tuple[str, str, int]]:
    out = []
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            for n in ast.walk(ast.parse(p.read_text(), filename=str(p))):
                if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert n.end_lineno is not None
                    out.append((str(p.relative_to(REPO)), n.name, n.end_lineno - n.lineno + 1))
    return out


def test_no_function_is_longer_than_150_lines() -> None:
    funcs = _functions()
    assert len(funcs) > 500  # the walk found the code
    long = [f"{path}::{name} ({n} lines)" for path, name, n in funcs if n > MAX_FUNCTION_LINES]
    assert not long, "split these into their stages: " + ", ".join(long)


def test_no_two_modules_share_a_name() -> None:
    names = Counter(p.name for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    twice = sorted(n for n, c in names.items() if c > 1)
    assert not twice, f"module names used at more than one level: {twice}"


#: modules of skills/behaviours that are not one skill (the motion bases have test_skill_motion.py;
#: stereo, the pair's capture and measurement, and approach, inspect's move closer, are tested
#: through the skills that use them: test_skill_inspect.py, test_inspect_adaptive.py)
NOT_SKILLS = {"__init__", "base", "registry", "catalog", "stereo", "approach"}


def test_every_skill_has_its_test_beside_its_name() -> None:
    behaviours = {p.stem for p in (REPO / "skills" / "behaviours").glob("*.py")}
    assert {"tip_follow", "uncoil", "inspect", "motion"} <= behaviours  # the glob found the skills
    tests = {p.stem.removeprefix("test_skill_") for p in (REPO / "tests").glob("test_skill_*.py")}
    untested = sorted(behaviours - NOT_SKILLS - tests)
    assert not untested, f"skills without tests/test_skill_<skill>.py: {untested}"
    stray = sorted(tests - behaviours)
    assert not stray, f"tests/test_skill_<name>.py with no skills/behaviours/<name>.py: {stray}"
