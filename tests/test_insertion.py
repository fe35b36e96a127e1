"""The one insertion model: a run (the executive and its recorder), the recovery and the simulator
see the same shape for the same spools and feed."""

from __future__ import annotations

import numpy as np
import pytest

from executive import recovery
from executive.recording import Recorder, read_recording, section_path
from hw_sim.shape import ShapeModel
from skills.models import drum, insertion
from skills.models.arm import Arm
from skills.pack.protocol import SCHEMA, Telemetry
from skills.solvers.tip_follower import body_world


def _bent_out_of_the_guide(arm: Arm, feed_mm: float) -> np.ndarray:
    q = np.zeros((arm.n_sections, 2))
    out = ~insertion.unfed_sections(arm, feed_mm)
    q[out] = np.linspace([0.10, -0.05], [-0.04, 0.12], int(out.sum()))
    return q


# a feed with sections behind the exit and a visible coil exit error (the straddling section mid-way)
FEEDS_MM = (527.0, 812.0)


@pytest.mark.parametrize("feed_mm", FEEDS_MM)
def test_the_exit_error_is_part_of_the_shape_at_these_feeds(arm: Arm, feed_mm: float) -> None:
    err = drum.exit_error(arm, feed_mm)
    assert abs(err.dy_mm) > 0.05 or abs(err.dz_mm) > 0.05, err  # else the agreement below could not tell the models apart
    assert insertion.held_sections(arm, feed_mm).any()


@pytest.mark.parametrize("feed_mm", FEEDS_MM)
def test_the_simulator_and_the_estimate_agree(arm: Arm, feed_mm: float) -> None:
    q = _bent_out_of_the_guide(arm, feed_mm)
    spools = insertion.spools_for(arm, q, feed_mm)
    est = insertion.shape_from_spools(arm, spools, feed_mm)
    sim = ShapeModel(arm, payload_g=0.0).compute(spools, feed_mm)
    np.testing.assert_allclose(est.q, q, atol=1e-8)
    np.testing.assert_allclose(sim.backbone_mm, est.backbone_mm, atol=1e-6)
    np.testing.assert_allclose(sim.tcp_pose, est.tcp_pose, atol=1e-6)
    # and the placement is the coil's exit error, not a bare shift along x
    bare = insertion.backbone_base(arm, q, feed_mm, exit_error=False)
    assert np.abs(bare - est.backbone_mm).max() > 0.05


@pytest.mark.parametrize("feed_mm", FEEDS_MM)
def test_the_recovery_and_the_recorder_see_the_same_tip(arm: Arm, feed_mm: float, tmp_path) -> None:
    q = _bent_out_of_the_guide(arm, feed_mm)
    spools = insertion.spools_for(arm, q, feed_mm)
    est = insertion.shape_from_spools(arm, spools, feed_mm)

    sp = recovery.Setpoint(tick=1, spools_mm=tuple(spools.tolist()), feed_mm=feed_mm)
    _feeds, tips = recovery.tip_path_mm(arm, [sp])
    np.testing.assert_allclose(tips[-1], est.backbone_mm[-1], atol=1e-6)
    body = recovery.exposed_body_mm(est)
    np.testing.assert_allclose(body, est.backbone_mm[est.exposed], atol=0)

    rec = Recorder(tmp_path / "i.rrd", recording_name="insertion")
    rec.log_static(arm)
    rec.begin_tick(0, 0.0)
    tel = Telemetry(
        schema=SCHEMA,
        seq=0,
        sim_time_s=0.0,
        state="ok",
        faults=[],
        spool_pos_mm=spools.tolist(),
        spool_vel_mm_s=[0.0] * 24,
        spool_err_mm=[0.0] * 24,
        tension_n=[10.0] * 48,
        drum_feed_mm=feed_mm,
        drum_vel_mm_s=0.0,
        spindle_rpm=0.0,
        spindle_on=False,
        watchdog_ok=True,
        last_cmd_seq=0,
    )
    rec.log_telemetry(tel)
    rec.close()
    c = read_recording(rec.path)
    tip = c.rows("world/arm/tip", "Points3D:positions")[0][1][0]
    np.testing.assert_allclose(tip, est.backbone_mm[-1], atol=1e-3)  # float32 in the file
    last = np.asarray(c.rows(section_path(arm.n_sections - 1), "LineStrips3D:strips")[0][1][0])
    np.testing.assert_allclose(last[-1], est.backbone_mm[-1], atol=1e-3)


def test_the_follower_places_its_body_with_the_same_model(arm: Arm) -> None:
    feed = FEEDS_MM[1]
    q = _bent_out_of_the_guide(arm, feed)
    T = drum.exit_transform(arm, feed)
    np.testing.assert_allclose(body_world(arm, q, feed, T), insertion.backbone_base(arm, q, feed), atol=1e-9)
    np.testing.assert_allclose(body_world(arm, q, feed), insertion.backbone_base(arm, q, feed, exit_error=False), atol=1e-9)


def test_base_and_model_frames_round_trip(arm: Arm) -> None:
    rng = np.random.default_rng(4)
    p = rng.normal(scale=100.0, size=(20, 3))
    for feed in (0.0, 300.0, FEEDS_MM[0]):
        back = insertion.base_to_fk(arm, insertion.fk_to_base(arm, p, feed), feed)
        np.testing.assert_allclose(back, p, atol=1e-9)


def test_held_and_unfed_sections(arm: Arm) -> None:
    ends = np.cumsum(arm.section_lengths_mm)
    feed = arm.total_length_mm - ends[2] - 10.0  # 10 mm of section 4 behind the exit
    held = insertion.held_sections(arm, feed)
    unfed = insertion.unfed_sections(arm, feed)
    assert held.tolist() == [True] * 3 + [False] * 9
    assert unfed.tolist() == [True] * 4 + [False] * 8
    q = np.ones((12, 2))
    assert np.all(insertion.hold_behind(arm, q, feed)[:3] == 0) and np.all(insertion.hold_behind(arm, q, feed)[3:] == 1)


def test_a_run_records_the_shape_of_the_spools_and_feed_the_pack_reports(arm: Arm, tmp_path) -> None:
    """The executive gives the recorder the telemetry and keeps no estimate of its own: the shape a
    run records is the insertion model's (and so the simulator's) for the pack's spools and feed."""
    import py_trees

    from executive.clock import MissionClock
    from executive.runner import Executive
    from tests.support.fakes import FakeLink

    feed = FEEDS_MM[0]
    q = _bent_out_of_the_guide(arm, feed)
    link = FakeLink(arm=arm, feed0_mm=feed, q0=q)
    est = insertion.shape_from_spools(arm, link.spools, feed)
    np.testing.assert_allclose(est.q, q, atol=1e-8)
    rec = Recorder(tmp_path / "run.rrd", recording_name="run")
    rec.log_static(arm)
    ex = Executive(py_trees.behaviours.Running("still"), link, MissionClock("lockstep", 50, source=lambda: link.t), recorder=rec, arm=arm)
    assert ex.run(max_ticks=3).outcome == "halted"
    rec.close()
    c = read_recording(rec.path)
    tips = [v[0] for _t, v in c.rows("world/arm/tip", "Points3D:positions")]
    assert len(tips) >= 1
    for tip in tips:
        np.testing.assert_allclose(tip, est.backbone_mm[-1], atol=1e-3)  # float32 in the file
    np.testing.assert_allclose(ShapeModel(arm, payload_g=0.0).compute(link.spools, feed).tcp_pose[:3, 3], est.tcp_pose[:3, 3], atol=1e-6)
