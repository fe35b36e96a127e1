"""The behaviour tree as the recording's ``tree/status`` document: every node's status, the active path marked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def tree_markdown(nodes: Mapping[str, str], active: Sequence[str]) -> str:
    """A Markdown table of every node in tree order (parents first, siblings as given), the active path in bold.

    Args:
        nodes: node path (``root/insert/uncoil``) -> status, in the order the nodes were first seen.
        active: the active path, as node paths from the root or as node names from the root.
    """
    paths = list(nodes)
    known = set(paths)
    children: dict[str, list[str]] = {}
    roots = []
    for p in paths:
        parent = p.rsplit("/", 1)[0] if "/" in p else None
        if parent in known:
            children.setdefault(parent, []).append(p)
        else:
            roots.append(p)
    on_path = set(active_paths(active))
    lines = ["| node | status |", "|---|---|"]
    stack = list(reversed(roots))
    while stack:
        p = stack.pop()
        depth = p.count("/")
        name = p.rsplit("/", 1)[-1]
        shown = f"**{name}**" if p in on_path else name
        lines.append(f"| {'&nbsp;' * 4 * depth}{shown} | {nodes[p]} |")
        stack.extend(reversed(children.get(p, [])))
    lines.append("")
    names = [a.rsplit("/", 1)[-1] for a in active]
    lines.append("active: " + (" → ".join(names) or "-"))
    return "\n".join(lines)


def active_paths(active: Sequence[str]) -> list[str]:
    """Node paths of an active path given as names from the root (``[main, t_fail]``) or as paths."""
    if all(b.startswith(a + "/") for a, b in zip(active, active[1:], strict=False)):
        return list(active)
    out, acc = [], ""
    for name in active:
        acc = f"{acc}/{name}" if acc else name
        out.append(acc)
    return out
