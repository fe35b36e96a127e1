"""docs/missions.md is generated from the schema and the registry, and the committed copy is current."""

from __future__ import annotations

from executive.docsgen import DOC_PATH, missions_markdown, product_skills
from executive.schema import NODES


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
