"""World files with chosen defects, and the stereo pair in front of a blade's leading edge, for
the tests of the measurement (``tests/test_world_defects.py``) and of inspect's re-approach."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tests.support import REPO

MISSIONS = REPO / "missions"


def defect_line(blade: str, kind: str, depth_mm: float, width_mm: float, span: float, shape: str = "") -> str:
    """One ``defects`` entry of a world file (flow style)."""
    sh = f", shape: {shape}" if kind == "notch" else ""
    return f"{{blade: {blade}, kind: {kind}, span_position: {span}, width_mm: {width_mm}, depth_mm: {depth_mm}{sh}}}"


def world_with_defects(path: Path, defects: Sequence[str]) -> Path:
    """The shipped mock-up with its defects replaced by ``defects`` (lines of :func:`defect_line`; none: a clean engine), written to ``path``."""
    src = (MISSIONS / "worlds" / "trent_ipc_mockup.yaml").read_text()
    body = "".join(f"  - {d}\n" for d in defects) if defects else "  []\n"
    txt, n = re.subn(r"defects:.*?\n\naccess_port", "defects:\n" + body + "\naccess_port", src, flags=re.S)
    assert n == 1
    if not defects:
        txt = txt.replace("defects:\n  []\n", "defects: []\n")
    path.write_text(txt)
    return path


def notch_world(tmp_path: Path, blade: str, shape: str, depth_mm: float, width_mm: float, span: float) -> Path:
    """The shipped mock-up with its one notch replaced by this one (``tmp_path/world.yaml``)."""
    return world_with_defects(tmp_path / "world.yaml", [defect_line(blade, "notch", depth_mm, width_mm, span, shape)])


def view_pose_base(world: Any, blade: str, span: float, standoff_mm: float) -> np.ndarray:
    """A TCP pose (base frame, 4x4) ``standoff_mm`` in front of the blade's leading edge at
    ``span``, looking downstream along the engine axis, image rows along the span."""
    Eb = world.edge_frame(blade, span, base=False)
    e_r = Eb[:3, 0]
    v = np.array([1.0, 0.0, 0.0])
    z = e_r - (e_r @ v) * v
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = v, np.cross(z, v), z, Eb[:3, 3] - standoff_mm * v
    return world.base_from_engine @ T


def measure_at(renderer: Any, world: Any, blade: str, span: float, standoff_mm: float, seed: int = 1) -> Any:
    """Render the pair from :func:`view_pose_base` (the world's defects as built) and measure it."""
    from skills.world.measure import measure_defect

    sp = renderer.render_stereo(view_pose_base(world, blade, span, standoff_mm), seed=seed)
    return measure_defect(
        sp.left, sp.right, world=world, blade=blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
