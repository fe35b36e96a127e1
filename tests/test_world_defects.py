"""Defects of every kind and size the world holds, found and sized by the one measurement, and
none reported on a clean blade.

The defects, blades and spans here are not the shipped mock-up's: each test writes its own world
file. The stereo pair is rendered 15 mm in front of the defect (the planned stand-off), looking
downstream, as the simulated pack's cameras would see it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skills.models.arm import Arm
from skills.world import load_world
from skills.world.cameras import Renderer
from skills.world.material import BladeMaterial
from skills.yamlio import FileError
from tests.support.defects import defect_line, measure_at, world_with_defects


def test_erosion_and_dent_load_with_their_profiles(tmp_path: Path) -> None:
    w = load_world(
        world_with_defects(
            tmp_path / "w.yaml",
            [defect_line("ipc_r1/04", "erosion", 0.3, 8.0, 0.35), defect_line("ipc_r1/04", "dent", 0.6, 3.0, 0.7)],
        )
    )
    ero, dent = w.defects_on("ipc_r1/04")
    assert (ero.kind, ero.shape, dent.kind, dent.shape) == ("erosion", "", "dent", "")
    span = w.row("ipc_r1").span_mm
    m = BladeMaterial(w, "ipc_r1/04", window_mm=(0.0, span))
    w_e = 0.35 * span + np.array([-4.5, -3.0, -2.0, 0.0, 2.0, 3.0, 4.5])
    # erosion: material gone, flat over the middle half, each end tapering over 2 mm to nothing; no bend
    assert m.depth_at(w_e) == pytest.approx([0.0, 0.15, 0.3, 0.3, 0.3, 0.15, 0.0], abs=1e-3)
    assert np.all(m.bend_at(w_e) == 0.0)
    # a dent: no material gone, the nose bent back along a bell
    w_d = 0.7 * span + np.array([-1.5, -0.75, 0.0, 0.75, 1.5])
    assert np.all(m.depth_at(w_d) == 0.0)
    assert m.bend_at(w_d) == pytest.approx([0.0, 0.3, 0.6, 0.3, 0.0], abs=1e-3)


@pytest.mark.parametrize(
    ("entry", "where", "why"),
    [
        ("{blade: ipc_r1/04, kind: erosion, span_position: 0.5, width_mm: 20.0, depth_mm: 0.2}", "width_mm", "outside the 2-12 mm"),
        ("{blade: ipc_r1/04, kind: dent, span_position: 0.5, width_mm: 3.0, depth_mm: 1.5}", "depth_mm", "deeper than the 1 mm"),
        ("{blade: ipc_r1/04, kind: erosion, span_position: 0.5, width_mm: 6.0, depth_mm: 0.2, shape: u}", "shape", "has no shape"),
        ("{blade: ipc_r1/04, kind: crack, span_position: 0.5, width_mm: 3.0, depth_mm: 0.2}", "kind", "unknown defect kind 'crack'"),
    ],
)
def test_a_defect_the_world_cannot_hold_is_refused_at_its_field(tmp_path: Path, entry: str, where: str, why: str) -> None:
    with pytest.raises(FileError) as e:
        load_world(world_with_defects(tmp_path / "w.yaml", [entry]))
    assert f"defects[0].{where}" in str(e.value) and why in str(e.value), str(e.value)


# kind, shape, depth, length, blade, span: corners of the range the world holds and points inside it
CASES = [
    ("notch", "v", 0.3, 1.6, "ipc_r1/14", 0.22),
    ("notch", "u", 1.2, 4.4, "ipc_r1/27", 0.78),
    ("notch", "v", 1.5, 1.0, "ipc_r1/33", 0.85),
    ("notch", "u", 0.6, 2.5, "ipc_r1/08", 0.15),
    ("erosion", "", 0.25, 7.0, "ipc_r1/30", 0.55),
    ("erosion", "", 0.35, 5.0, "ipc_r1/19", 0.4),
]


@pytest.mark.timeout(900)
@pytest.mark.parametrize(("kind", "shape", "depth", "length", "blade", "span"), CASES)
def test_each_kind_is_found_and_sized(tmp_path: Path, kind: str, shape: str, depth: float, length: float, blade: str, span: float) -> None:
    world = load_world(world_with_defects(tmp_path / "w.yaml", [defect_line(blade, kind, depth, length, span, shape)]))
    arm = Arm.default()
    m = measure_at(Renderer(world, arm.end_effector.cameras), world, blade, span, 15.0)
    print(
        f"{kind} {shape} {depth} x {length} mm at {span}: {m.kind}/{m.shape} {m.depth_mm:.3f} x {m.length_mm:.3f} mm, +-{m.uncertainty_mm:.3f}"
    )
    assert m.found and m.kind == kind
    if kind == "notch":
        assert m.shape == shape
    assert abs(m.depth_mm - depth) <= 0.05
    assert abs(m.length_mm - length) <= (0.2 if kind == "erosion" else 0.15)
    assert abs(m.span_position - span) * world.row("ipc_r1").span_mm <= 0.1


@pytest.mark.timeout(1500)
def test_no_defect_reported_on_any_clean_blade_of_stage_1(tmp_path: Path) -> None:
    """Every blade of IPC stage 1 in a clean engine, at a span no shipped defect has: no false positive."""
    world = load_world(world_with_defects(tmp_path / "clean.yaml", []))
    arm = Arm.default()
    r = Renderer(world, arm.end_effector.cameras)
    row = world.row("ipc_r1")
    found = []
    for k in range(row.count):
        span = 0.2 + 0.6 * k / (row.count - 1)
        m = measure_at(r, world, row.blade_name(k), span, 15.0, seed=k)
        if m.found:
            found.append(f"{row.blade_name(k)}: {m.kind} {m.depth_mm:.3f} mm")
    print(f"false positives: {len(found)} of {row.count} clean blades {found}")
    assert found == []
