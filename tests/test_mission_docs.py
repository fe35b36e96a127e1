"""docs/missions.md is generated from the schema and the registry, the committed copy is current, and
every example in it passes the mission validator."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from executive.docsgen import DOC_PATH, example_problems, missions_markdown, product_skills
from executive.schema import NODES

REPO = Path(__file__).resolve().parents[1]


def test_committed_docs_are_up_to_date() -> None:
    text = missions_markdown()
    assert DOC_PATH.read_text(encoding="utf-8") == text, "docs/missions.md is out of date: run `onwing docs`"


def test_docs_have_every_node_and_skill_with_an_example() -> None:
    text = missions_markdown()
    for name in NODES:
        section = text.split(f"#### `{name}`", 1)
        assert len(section) == 2, f"node {name} is not documented"
        assert "```yaml" in section[1].split("#### ", 1)[0], f"node {name} has no example"
    for name in product_skills():
        section = text.split(f"### `{name}`", 1)
        assert len(section) == 2, f"skill {name} is not documented"
        assert f"```yaml\n{name}:" in section[1], f"skill {name} has no example"
    assert "`t_ok`" not in text, "test skills are not product skills"


def test_every_example_in_the_docs_validates() -> None:
    assert example_problems() == []


def test_an_example_that_does_not_paste_fails_at_its_line() -> None:
    good = missions_markdown()
    block = "```yaml\nhold: {duration_s: 2.0}\n```"
    assert block in good, "the hold example is the node as written in a mission"
    bad = good.replace(block, "```yaml\nhold:\n  hold: {duration_s: 2.0}\n```")  # the example wrapped twice
    line = bad[: bad.index("hold:\n  hold:")].count("\n") + 1
    problems = example_problems(bad)
    assert len(problems) == 1, problems
    assert problems[0].startswith(f"missions.md:{line} (the example under '`hold`'):"), problems
    assert "skill 'hold' has no parameter 'hold'" in problems[0]


def test_examples_are_checked_against_the_world() -> None:
    bad = missions_markdown().replace("inspect: {blade: ipc_r1/00, max_uncertainty_mm: 0.05}", "inspect: {blade: ipc_r1/99}")
    problems = example_problems(bad)
    assert len(problems) == 1 and "'ipc_r1/99' is not an aerofoil" in problems[0], problems


def test_docs_check_runs_the_examples(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "executive.cli", "docs", "--check"], capture_output=True, text=True, cwd=str(REPO), timeout=300
    )
    assert r.returncode == 0, r.stderr
    assert f"its {missions_markdown().count('```yaml')} examples validate" in r.stdout
    out = tmp_path / "missions.md"
    out.write_text("stale\n")
    r = subprocess.run(
        [sys.executable, "-m", "executive.cli", "docs", "--check", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=300,
    )
    assert r.returncode == 1 and "is out of date" in r.stderr
