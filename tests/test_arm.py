"""The robot file and the Arm loader: the shipped arm, and located errors for bad files."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from skills.models.arm import DEFAULT_ROBOT, Arm
from skills.yamlio import FileError

TEXT = DEFAULT_ROBOT.read_text()
SEC1 = "  - {stage: base,   length_mm: 149.333333, outer_diameter_mm: 40.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: -41.25}"


def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def _load_variant(tmp_path: Path, old: str, new: str) -> tuple[Path, str]:
    assert old in TEXT, old
    text = TEXT.replace(old, new, 1)
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return p, text


def test_default_arm_matches_the_paper() -> None:
    arm = Arm.default()
    assert arm.n_sections == 12 and arm.n_dof == 24
    assert arm.total_length_mm == pytest.approx(1270.0, abs=1e-5)  # paper IV.A
    assert arm.section_lengths_mm.shape == (12,)
    assert arm.sections[0].outer_diameter_mm == 40.0 and arm.sections[-1].outer_diameter_mm == 13.0
    assert [s.stage for s in arm.sections] == ["base"] * 3 + ["middle"] * 6 + ["tip"] * 3
    assert sum(s.length_mm for s in arm.sections[-3:]) == pytest.approx(150.0)  # tip stage 150 mm
    assert all(s.n_segments == 10 for s in arm.sections)
    assert np.allclose(arm.joint_limits_rad, math.radians(90.0))
    assert arm.drum.gear_ratio == 236.0 and arm.spool.stroke_mm == 200.0
    assert arm.drum.encoder_step_mm == pytest.approx(0.0005)
    assert arm.end_effector.mass_g == 45.0
    # segment = 2 joints + 2 disks
    for s in arm.sections:
        assert 2 * (s.joint_length_mm + s.disk_thickness_mm) == pytest.approx(s.segment_length_mm)
    with pytest.raises(ValueError):
        arm.section_lengths_mm[0] = 1.0  # read-only
    assert Arm.load(DEFAULT_ROBOT) is Arm.default()  # cached


def test_joint_stiffness_units() -> None:
    s = Arm.default().sections[0]  # lamella 4.5 x 1.0 mm, 1.5 mm long
    i_twin = 2 * 4.5 * 1.0**3 / 12
    assert s.joint_second_moment_mm4 == pytest.approx(i_twin)
    assert s.joint_stiffness_nmm_per_rad == pytest.approx(s.effective_bending_modulus_mpa * i_twin / 1.5)
    assert s.section_stiffness_nmm_per_rad == pytest.approx(s.joint_stiffness_nmm_per_rad / 10)
    assert s.effective_bending_modulus_mpa <= s.youngs_modulus_mpa


@pytest.mark.parametrize(
    ("old", "new", "field", "needle"),
    [
        # missing field
        (SEC1, SEC1.replace(" mass_g: 120.0,", ""), "sections[0].mass_g", SEC1),
        ("segments_per_section: 10\n", "", "segments_per_section", None),
        # negative
        (SEC1, SEC1.replace("length_mm: 149.333333", "length_mm: -149.3"), "sections[0].length_mm", SEC1),
        ("  pretension_n: 20.0 ", "  pretension_n: -1.0 ", "cable.pretension_n", "  pretension_n:"),
        # inconsistent
        (SEC1, SEC1.replace("length_mm: 149.333333", "length_mm: 20.0"), "sections[0].length_mm", SEC1),
        (SEC1, SEC1.replace("cable_radius_mm: 17.5", "cable_radius_mm: 21.0"), "sections[0].cable_radius_mm", SEC1),
        (
            "outer_diameter_mm: 40.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: 41.25}",
            "outer_diameter_mm: 45.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: 41.25}",
            "sections[1].outer_diameter_mm",
            "outer_diameter_mm: 45.0",
        ),
        (SEC1, SEC1.replace("cable_angle_deg: -41.25", "cable_angle_deg: 41.25"), "sections[1].cable_angle_deg", None),
        ("  pretension_n: 20.0 ", "  pretension_n: 130.0 ", "cable.pretension_n", "  pretension_n:"),
        ("bending_modulus_mpa: 8000", "bending_modulus_mpa: 80000", "stages.tip.joint.bending_modulus_mpa", "bending_modulus_mpa: 80000"),
        ("stage: base,   length_mm: 149.333333", "stage: bass,   length_mm: 149.333333", "sections[0].stage", "stage: bass"),
        ("  length_mm: 20.0 ", "  length_mm: twenty ", "end_effector.length_mm", "length_mm: twenty"),
    ],
)
def test_bad_files_name_file_line_and_field(tmp_path: Path, old: str, new: str, field: str, needle: str | None) -> None:
    p, text = _load_variant(tmp_path, old, new)
    with pytest.raises(FileError) as ei:
        Arm.load(p)
    e = ei.value
    assert e.file == str(p)
    assert field in e.field
    assert e.line > 0
    msg = str(e)
    assert msg.startswith(f"{p}:{e.line}:")
    assert field in msg
    if needle is not None:
        assert e.line == _line_of(text, needle if needle in text else new)


def test_missing_file_and_syntax_error(tmp_path: Path) -> None:
    with pytest.raises(FileError, match="not found"):
        Arm.load(tmp_path / "nope.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nsections: [\n")
    with pytest.raises(FileError) as ei:
        Arm.load(p)
    assert re.match(rf"{re.escape(str(p))}:\d+:\d+: .*syntax", str(ei.value))
