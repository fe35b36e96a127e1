"""The robot file's calibration block: it parses, bad values fail at file:line:col, and the models use it.

The controller's models must use the calibrated values in the one place each belongs:
the spools' zeros and scales in the insertion model's spool map (``insertion.spools_for``,
``config_from_spools``), the levers in the cable geometry, the bend compliance in the
deflection, the exit's misalignment in ``drum.exit_transform``, the guide in the drum's geometry.
An uncalibrated robot file behaves exactly as before.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from executive.characterisation import identification as I
from executive.characterisation.robot_file import write_calibrated
from skills.models import cables, drum, insertion, statics
from skills.models.arm import DEFAULT_ROBOT, Arm, Calibration
from skills.yamlio import FileError

BLOCK = """
calibration:
  identified: "a test"
  spool_zero_mm: {zeros}
  spool_scale: {scales}
  exit_offset_mm: [0.1, -0.2]
  exit_angle_deg: [0.05, -0.1]
  guide_length_mm: 251.0
"""


def _with_block(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(DEFAULT_ROBOT.read_text() + text)
    return p


def _q(arm: Arm) -> np.ndarray:
    q = arm.zero_q()
    q[10] = np.radians([12.0, -5.0])
    q[4] = np.radians([3.0, 2.0])
    return q


def test_the_calibration_block_parses_with_its_units(tmp_path: Path) -> None:
    zeros = [0.0] * 24
    zeros[7] = 0.05
    scales = [1.0] * 24
    scales[3] = 1.002
    arm = Arm.load(_with_block(tmp_path, BLOCK.format(zeros=zeros, scales=scales)))
    cal = arm.calibration
    assert arm.is_calibrated and cal.identified == "a test"
    assert cal.spool_zeros(24)[7] == 0.05 and cal.spool_scales(24)[3] == 1.002
    assert cal.exit_offset_mm == (0.1, -0.2)
    assert cal.exit_angle_rad == pytest.approx((math.radians(0.05), math.radians(-0.1)))
    assert drum.guide_length_mm(arm) == 251.0
    assert not Arm.default().is_calibrated and Arm.default().calibration.is_identity


@pytest.mark.parametrize(
    ("block", "field", "needle"),
    [
        ("calibration:\n  spool_zero_mm: [0.1, 0.2]\n", "calibration.spool_zero_mm", "list of 24"),
        ("calibration:\n  spool_scale: [" + ", ".join(["1.0"] * 23 + ["1.5"]) + "]\n", "calibration.spool_scale[23]", "out of range"),
        ("calibration:\n  exit_angle_deg: [0.0, 12.0]\n", "calibration.exit_angle_deg[1]", "out of range"),
        ("calibration:\n  exit_offset_mm: [0.0, oops]\n", "calibration.exit_offset_mm[1]", "expected a number"),
        ("calibration:\n  spool_zero: [0.0]\n", "calibration.spool_zero", "unknown field"),
        ("calibration:\n  drum_feed_scale: 1.5\n", "calibration.drum_feed_scale", "out of range"),
        (
            "calibration:\n  bend_compliance_scale: [" + ", ".join(["1.0"] * 11 + ["-1.0"]) + "]\n",
            "calibration.bend_compliance_scale[11]",
            ">= 0",
        ),
        ("calibration:\n  design: {section_length_mm: [1.0]}\n", "calibration.design.section_length_mm", "list of 12"),
        ("calibration: 3\n", "calibration", "mapping"),
    ],
)
def test_bad_calibration_values_name_file_line_and_field(tmp_path: Path, block: str, field: str, needle: str) -> None:
    p = _with_block(tmp_path, "\n" + block)
    with pytest.raises(FileError) as e:
        Arm.load(p)
    err = e.value
    assert err.field == field and needle in str(err), str(err)
    lines = p.read_text().splitlines()
    assert err.line > 0 and field.split(".")[-1].split("[")[0] in lines[err.line - 1], (err.line, lines[err.line - 1])
    assert str(err).startswith(f"{p}:{err.line}:{err.col}:")


def test_a_spool_zero_offset_shifts_spools_for_exactly(arm: Arm) -> None:
    zero = np.zeros(24)
    zero[21] = 0.0375
    cal = dataclasses.replace(arm, calibration=Calibration(spool_zero_mm=tuple(zero)))
    q = _q(arm)
    for feed in (arm.total_length_mm, 700.0):
        base = insertion.spools_for(arm, q, feed)
        shifted = insertion.spools_for(cal, q, feed)
        np.testing.assert_array_equal(np.delete(shifted, 21), np.delete(base, 21))  # nothing else moves
        assert shifted[21] - base[21] == pytest.approx(0.0375, rel=0, abs=1e-12)  # the encoder reads the offset (to rounding)
        # and reading the spools back takes it off again: the same configuration
        np.testing.assert_allclose(
            insertion.config_from_spools(cal, shifted, feed), insertion.config_from_spools(arm, base, feed), atol=1e-12
        )


def test_a_spool_scale_divides_the_encoder_reading(arm: Arm) -> None:
    scale = np.ones(24)
    scale[2] = 1.004
    cal = dataclasses.replace(arm, calibration=Calibration(spool_scale=tuple(scale)))
    q = _q(arm)
    f = arm.total_length_mm
    np.testing.assert_allclose(insertion.spools_for(cal, q, f) * scale, insertion.spools_for(arm, q, f), rtol=0, atol=1e-12)


def test_the_uncalibrated_file_gives_exactly_todays_models(arm: Arm, tmp_path: Path) -> None:
    ident = dataclasses.replace(arm, calibration=Calibration())
    q = _q(arm)
    for feed in (arm.total_length_mm, 500.0):
        np.testing.assert_array_equal(insertion.spools_for(ident, q, feed), insertion.spools_for(arm, q, feed))
        np.testing.assert_array_equal(drum.exit_transform(ident, feed), drum.exit_transform(arm, feed))
    np.testing.assert_array_equal(statics.deflection_q(arm, q), statics.gravity_sag_q(arm, q))
    assert arm.as_designed() is arm


def test_the_levers_scale_the_spool_map_per_section_and_axis(arm: Arm) -> None:
    lever = np.ones(24)
    lever[2 * 9] = 0.97  # section 10's beta1
    cal = dataclasses.replace(arm, calibration=Calibration(cable_lever_scale=tuple(lever)))
    q = arm.zero_q()
    q[9] = np.radians([10.0, 0.0])
    s0, s1 = cables.spool_positions(arm, q), cables.spool_positions(cal, q)
    assert s1[18] == pytest.approx(0.97 * s0[18], rel=2e-3)  # its own pair: the lever's gain (the taper term is not scaled)
    assert not np.allclose(s1[20:], s0[20:])  # the distal cables' coupling through it: scaled too
    np.testing.assert_array_equal(s1[:18], s0[:18])  # the proximal sections' spools do not see it
    q2 = arm.zero_q()
    q2[9] = np.radians([0.0, 10.0])  # a bend of the other axis only: the beta1 lever plays no part
    np.testing.assert_allclose(cables.spool_positions(cal, q2), cables.spool_positions(arm, q2), rtol=0, atol=1e-12)


def test_the_bend_compliance_is_made_up_for_and_read_back(arm: Arm) -> None:
    cal = dataclasses.replace(arm, calibration=Calibration(bend_compliance_scale=tuple([2.0] * 12)))
    q = _q(arm)
    f = arm.total_length_mm
    s_cal, s_nom = insertion.spools_for(cal, q, f), insertion.spools_for(arm, q, f)
    # the stretch of the cables takes some of a bend off: the spools pull further for the same shape
    assert abs(s_cal[20]) > abs(s_nom[20]) + 0.05
    np.testing.assert_allclose(insertion.config_from_spools(cal, s_cal, f), q, atol=1e-9)


def test_the_exit_misalignment_composes_onto_the_tilt(arm: Arm) -> None:
    cal = dataclasses.replace(arm, calibration=Calibration(exit_offset_mm=(0.2, -0.1), exit_angle_rad=(1e-3, -2e-3)))
    f = 900.0
    T0, T1 = drum.exit_transform(arm, f), drum.exit_transform(cal, f)
    np.testing.assert_allclose(T1, drum.misalignment_transform(cal) @ T0, atol=1e-15)
    heading = T1[:3, :3] @ T0[:3, :3].T @ np.array([1.0, 0.0, 0.0])
    expected = (math.cos(1e-3) * math.cos(-2e-3), math.sin(1e-3) * math.cos(-2e-3), math.sin(-2e-3))
    np.testing.assert_allclose(heading, expected, atol=1e-12)  # the misalignment's own heading, whatever the tilt
    tcp0 = insertion.tcp_pose_base(arm, _q(arm), f)[:3, 3]
    tcp1 = insertion.tcp_pose_base(cal, _q(arm), f)[:3, 3]
    assert np.linalg.norm(tcp1 - tcp0) > 0.5  # a milliradian at the exit moves the TCP by its lever


def test_the_drum_feed_scale_converts_between_the_arm_and_the_drum(arm: Arm) -> None:
    cal = dataclasses.replace(arm, calibration=Calibration(drum_feed_scale=1.001))
    assert insertion.drum_feed_mm(cal, 1001.0) == pytest.approx(1000.0)
    assert insertion.arm_feed_mm(cal, insertion.drum_feed_mm(cal, 733.0)) == pytest.approx(733.0)
    assert insertion.drum_feed_mm(arm, 733.0) == 733.0


def test_a_calibrated_file_round_trips_and_gives_its_design_back(arm: Arm, tmp_path: Path) -> None:
    v = I.nominal_values(arm)
    v["section_length_mm"][5] += 0.12
    v["spool_zero_mm"][9] = -0.04
    v["cable_lever_scale"][6] = 0.965
    v["exit_angle_rad"][:] = (5e-4, -1e-3)
    v["compliance_scale"][0] = 2.3
    v["bend_compliance_scale"][:] = 1.9
    v["coil_radius_mm"][0] = 125.4
    out = tmp_path / "cal.yaml"
    written = write_calibrated(DEFAULT_ROBOT, I.calibrated_arm(arm, v, "test"), out, ["when and how"])
    assert written.sections[5].length_mm == pytest.approx(v["section_length_mm"][5], abs=1e-9)
    assert written.calibration.spool_zeros(24)[9] == pytest.approx(-0.04)
    assert written.calibration.lever_scales(24)[6] == pytest.approx(0.965)
    assert written.compliance_scale == pytest.approx(2.3) and written.drum.coil_radius_mm == pytest.approx(125.4)
    text = out.read_text()
    assert text.startswith("# calibrated: when and how") and "CHOICE" in text  # the nominal file's comments kept
    assert written.as_designed() == arm  # the simulator builds its arm from the design, exactly
    # ... so a pack configured with the design file describes the arm the calibrated mission names
    assert written.design_sha256() == arm.design_sha256()
    other = dataclasses.replace(arm, sections=(dataclasses.replace(arm.sections[0], length_mm=150.0), *arm.sections[1:]))
    assert other.design_sha256() != arm.design_sha256()
    # calibrating the calibrated file again replaces its block and header
    again = write_calibrated(out, I.calibrated_arm(written, v, "again"), tmp_path / "cal2.yaml", ["second"])
    assert (tmp_path / "cal2.yaml").read_text().count("calibration:") == 1 and again.as_designed() == arm
