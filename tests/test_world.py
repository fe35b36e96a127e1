"""World files: loading the shipped mock-up, refusing bad values with the field named, frames, meshes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from skills.world import load_world
from skills.world.meshes import world_meshes
from skills.world.model import DEFAULT_WORLD
from skills.yamlio import FileError


def _write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(DEFAULT_WORLD.read_text())
    mutate(data)
    p = tmp_path / "w.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def test_shipped_mockup_has_the_estimated_trent_figures(world):
    r1 = world.row("ipc_r1")
    s1 = world.row("ipc_s1")
    assert (r1.kind, r1.count, s1.kind, s1.count) == ("blade", 36, "vane", 52)
    assert 360 < r1.hub_radius_mm < 380 and 490 < r1.tip_radius_mm < 505
    assert 40 <= r1.aerofoil.axial_extent_mm[1] - r1.aerofoil.axial_extent_mm[0] <= 50
    mid = 0.5 * (s1.hub_radius_mm + s1.tip_radius_mm)
    assert 48 < mid * s1.pitch_rad < 56  # vane pitch at mid-radius ~52 mm
    assert 25 <= s1.throat_mm(mid) <= 35
    # row gaps 12-20 mm
    rows = world.rows
    for a, b in zip(rows[:-1], rows[1:]):
        gap = (b.axial_position_mm + b.aerofoil.axial_extent_mm[0]) - (a.axial_position_mm + a.aerofoil.axial_extent_mm[1])
        assert 12 <= gap <= 20, (a.name, b.name, gap)
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    assert d.blade == "ipc_r1/00" and d.depth_mm < d.width_mm


def test_engine_from_base_is_a_rigid_transform_and_round_trips(world):
    T = world.engine_from_base
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    p = np.array([[10.0, -3.0, 7.0], [500.0, 20.0, -40.0]])
    assert np.allclose(world.to_base(world.to_engine(p)), p)
    assert np.allclose(world.to_engine(np.zeros((1, 3)))[0], world.access_port.centre_mm, atol=1e-6)


def test_blade_local_coordinates_round_trip_and_edge_frame(world):
    unw = np.array([[0.0, 0.0, 10.0], [5.0, 1.0, 60.0]])
    e = world.blade_local_to_engine("ipc_r1/03", unw)
    assert np.allclose(world.point_to_blade_local("ipc_r1/03", e), unw, atol=1e-9)
    E = world.edge_frame("ipc_r1/00", 0.6, base=False)
    assert np.allclose(E[:3, :3] @ E[:3, :3].T, np.eye(3), atol=1e-9)
    row = world.row("ipc_r1")
    assert math.isclose(np.hypot(E[1, 3], E[2, 3]), row.hub_radius_mm + 0.6 * row.span_mm, abs_tol=1e-9)
    # y (v) runs into the chord: a point 1 mm along it is 1 mm into the section
    q = world.point_to_blade_local("ipc_r1/00", (E[:3, 3] + E[:3, 1]).reshape(1, 3))[0]
    assert math.isclose(q[0], 1.0, abs_tol=1e-3)


def test_meshes_cover_every_surface_and_carry_the_notch(world):
    meshes = world_meshes(world)
    n_foils = sum(r.count for r in world.rows)
    assert len(meshes) == n_foils + 2 and "annulus/inner" in meshes and "ipc_s1/51" in meshes
    assert meshes["ipc_r1/00"].faces.shape[0] > 10 * meshes["ipc_r1/01"].faces.shape[0]  # fine stations at the notch
    # the notched blade lacks material at the notch: its LE there is 0.8 mm back
    row = world.row("ipc_r1")
    v = world.point_to_blade_local("ipc_r1/00", meshes["ipc_r1/00"].vertices)
    at_notch = np.abs(v[:, 2] - 0.6 * row.span_mm) < 0.01
    assert math.isclose(v[at_notch, 0].min(), 0.8, abs_tol=0.01)
    away = np.abs(v[:, 2] - 0.3 * row.span_mm) < 3.0
    assert v[away, 0].min() < 1e-9
    lo, hi = meshes["annulus/outer"].bounds
    assert math.isclose(hi[2], world.annulus.outer_radius_mm.max(), rel_tol=1e-3)


@pytest.mark.parametrize(
    ("mutate", "field", "words"),
    [
        (lambda d: d["rows"][2].update(chord_mm=120.0), "rows[2].chord_mm", "does not fit its"),
        (lambda d: d["rows"][0].update(count=300), "rows[0].chord_mm", "pitch"),
        (lambda d: d["defects"][0].update(depth_mm=40.0), "defects[0].depth_mm", "deeper than the blade"),
        (lambda d: d["defects"][0].update(width_mm=400.0), "defects[0].width_mm", "runs off"),
        (lambda d: d["defects"][0].update(blade="ipc_r1/36"), "defects[0].blade", "00..35"),
        (lambda d: d["defects"][0].update(shape="w"), "defects[0].shape", "unknown notch shape"),
        (lambda d: d["annulus"]["stations"][1].update(outer_radius_mm=100.0), "annulus.stations[1].outer_radius_mm", "not outside"),
        (lambda d: d["annulus"]["stations"][2].update(x_mm=-500.0), "annulus.stations[2].x_mm", "increase"),
        (lambda d: d["rows"][1].update(axial_position_mm=1060.0), "rows[1].axial_position_mm", "overlaps"),
        (lambda d: d["guide_exit"].update(z_axis=[1.0, 0.0, 0.0]), "guide_exit.z_axis", "perpendicular"),
        (lambda d: d["guide_exit"].update(position_mm=[0.0, 0.0, 0.0]), "guide_exit.position_mm", "access port"),
        (lambda d: d["rows"][0].update(kind="stator"), "rows[0].kind", "'vane' or 'blade'"),
        (lambda d: d.update(colour="red"), "colour", "unknown field"),
    ],
)
def test_bad_values_name_the_field(tmp_path, mutate, field, words):
    p = _write(tmp_path, mutate)
    with pytest.raises(FileError) as ei:
        load_world(p)
    err = ei.value
    assert err.field == field and words in str(err) and err.line > 0
    assert str(err).startswith(str(p))


def test_missing_file_is_a_file_error(tmp_path):
    with pytest.raises(FileError, match="file not found"):
        load_world(tmp_path / "nope.yaml")
