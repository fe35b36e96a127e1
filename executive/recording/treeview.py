"""The behaviour tree in the recording: the ``tree/status`` table and the ``tree/graph`` drawing.

``tree/status`` is a Markdown table of every node's status, the active path marked;
``tree/graph`` (:class:`TreeGraph`) draws the tree as a graph, laid out as a tree and each node
coloured by its status at the time under the cursor, so scrubbing the timeline replays the tree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import rerun as rr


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


#: node colours by status in the tree graph: done well, failed, running, not run (or halted)
STATUS_RGB = {
    "SUCCESS": (70, 170, 90),
    "FAILURE": (215, 60, 60),
    "RUNNING": (240, 180, 40),
    "INVALID": (95, 100, 110),
}
#: the graph's layout, in the graph view's scene units: a label's width per character, the gap
#: between columns, the height of a row
GRAPH_CHAR_W = 7.5
GRAPH_COLUMN_GAP = 36.0
GRAPH_ROW_STEP = 30.0


class TreeGraph:
    """The tree drawn as a graph (``tree/graph``): nodes laid out as a tree, edges parent to child.

    Depth runs left to right, one column per level as wide as its longest name; each leaf has
    its own row, in tree order, and a parent sits level with the middle of its children (so a
    sequence reads top to bottom in the order it runs). The layout is worked out once from the
    node paths; :meth:`nodes` colours them by status.

    Args:
        paths: node paths (``root/insert/uncoil``), parents before children, siblings in order.
    """

    def __init__(self, paths: Sequence[str]) -> None:
        self.paths = list(paths)
        known = set(self.paths)
        children: dict[str, list[str]] = {}
        roots = []
        for p in self.paths:
            parent = p.rsplit("/", 1)[0] if "/" in p else None
            if parent in known:
                children.setdefault(parent, []).append(p)
            else:
                roots.append(p)
        self.edge_list = [(p, c) for p, cs in children.items() for c in cs]
        rows: dict[str, float] = {}
        depth: dict[str, int] = {}
        row = 0

        def place(p: str, d: int) -> float:
            nonlocal row
            depth[p] = d
            kids = children.get(p, [])
            if not kids:
                y = row * GRAPH_ROW_STEP
                row += 1
            else:
                ys = [place(c, d + 1) for c in kids]
                y = 0.5 * (ys[0] + ys[-1])
            rows[p] = y
            return y

        for r in roots:
            place(r, 0)
        widths = [0.0] * (max(depth.values(), default=-1) + 1)
        for p, d in depth.items():
            widths[d] = max(widths[d], GRAPH_CHAR_W * len(p.rsplit("/", 1)[-1]) + 16.0)
        left = [sum(widths[:d]) + GRAPH_COLUMN_GAP * d for d in range(len(widths))]
        self.positions = {p: (left[d] + 0.5 * widths[d], rows[p]) for p, d in depth.items()}
        #: (x min, x max, y min, y max) of the drawing, with a margin
        self.bounds = (
            -GRAPH_COLUMN_GAP,
            (left[-1] + widths[-1] + GRAPH_COLUMN_GAP) if widths else GRAPH_COLUMN_GAP,
            -GRAPH_ROW_STEP,
            max(row, 1) * GRAPH_ROW_STEP,
        )

    def covers(self, nodes: Mapping[str, str]) -> bool:
        """True when every node of ``nodes`` has a place in this layout."""
        return all(p in self.positions for p in nodes)

    def edges(self) -> rr.GraphEdges:
        """The parent-to-child edges (static: the tree's shape does not change)."""
        return rr.GraphEdges(self.edge_list, graph_type="directed")

    def nodes(self, statuses: Mapping[str, str], active: Sequence[str]) -> rr.GraphNodes:
        """Every node at its place, labelled with its name, coloured by its status (the active path lighter)."""
        on_path = set(active_paths(active)) if active else set()
        colors = []
        for p in self.paths:
            rgb = STATUS_RGB.get(statuses.get(p, "INVALID"), STATUS_RGB["INVALID"])
            colors.append(tuple(min(255, c + 40) for c in rgb) if p in on_path else rgb)
        return rr.GraphNodes(
            node_ids=self.paths,
            positions=[self.positions[p] for p in self.paths],
            labels=[p.rsplit("/", 1)[-1] for p in self.paths],
            colors=colors,
            show_labels=True,
        )
