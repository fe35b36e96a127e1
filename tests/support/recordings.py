"""Made-up pack frames for the recorder's tests: telemetry, the simulator's truth, a camera frame; a
stereo pair of the notched blade rendered from a stand-off; a small fake run recorded end to end."""

from __future__ import annotations

import dataclasses

import numpy as np

from executive.recording import Recorder
from skills.models import insertion, kinematics
from skills.models.arm import Arm
from skills.pack.protocol import SCHEMA, CameraFrame, Telemetry, Truth
from skills.world import load_world
from skills.world.model import World


def telemetry(
    i: int, state: str = "ok", faults: list[str] | None = None, feed_mm: float | None = None, spools: list[float] | None = None
) -> Telemetry:
    """Telemetry frame ``i``: spools creeping 0.01 mm a frame, tensions 5-9.7 N, feed 0.5 mm a frame unless given."""
    return Telemetry(
        schema=SCHEMA,
        seq=i,
        sim_time_s=0.02 * i,
        state=state,
        faults=faults or [],
        spool_pos_mm=spools if spools is not None else [0.01 * i + k for k in range(24)],
        spool_vel_mm_s=[0.0] * 24,
        spool_err_mm=[0.0] * 24,
        tension_n=[5.0 + 0.1 * k for k in range(48)],
        drum_feed_mm=0.5 * i if feed_mm is None else feed_mm,
        drum_vel_mm_s=25.0,
        spindle_rpm=100.0 * i,
        spindle_on=i > 0,
        watchdog_ok=True,
        last_cmd_seq=i,
    )


def truth(i: int, bb: np.ndarray) -> Truth:
    """The simulator's truth at frame ``i``: the backbone ``bb`` (N, 3) shifted 0.2 mm, its tip at the last point."""
    tip = np.eye(4)
    tip[:3, 3] = bb[-1]
    return Truth(
        schema=SCHEMA,
        seq=i,
        sim_time_s=0.02 * i,
        q_rad=[0.0] * 24,
        backbone_mm=(bb + 0.2).ravel().tolist(),
        tip_pose=tip.ravel().tolist(),
        payload_g=0.0,
    )


def frame(camera: str, value: int) -> CameraFrame:
    """A 64x48 camera frame of a diagonal ramp offset by ``value``, the camera 1270 mm out along x."""
    w, h = 64, 48
    pose = np.eye(4)
    pose[:3, 3] = [1270.0, 0.0, 0.0]
    return CameraFrame(
        schema=SCHEMA,
        camera=camera,
        sim_time_s=0.0,
        width=w,
        height=h,
        pixels=((np.add.outer(np.arange(h), np.arange(w)) * 2 + value) % 256).astype(np.uint8).tobytes(),
        pose=pose.ravel().tolist(),
        fx=50.0,
        fy=50.0,
        cx=32.0,
        cy=24.0,
    )


def tcp_at_notch(world: World, standoff_mm: float) -> np.ndarray:
    """The TCP pose (base frame) looking at the world's notch along the engine axis from ``standoff_mm``, image y along the span."""
    (d,) = world.defects
    E = world.edge_frame(d.blade, d.span_position, base=False)
    v = np.array([1.0, 0.0, 0.0])
    z = E[:3, 0] - (E[:3, 0] @ v) * v
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = v, np.cross(z, v), z, E[:3, 3] - standoff_mm * v
    return world.base_from_engine @ T


def notch_frames(world: World, arm: Arm, standoff_mm: float = 15.0, seed: int = 1) -> dict[str, CameraFrame]:
    """The tip cameras' frames (left, right) of the notched blade from ``standoff_mm``, as the pack sends them."""
    from skills.world.cameras import Renderer

    sp = Renderer(world, arm.end_effector.cameras).render_stereo(tcp_at_notch(world, standoff_mm), seed=seed)
    K = sp.intrinsics
    out = {}
    for cam, img, pose in (("left", sp.left, sp.left_pose), ("right", sp.right, sp.right_pose)):
        out[cam] = CameraFrame(
            schema=SCHEMA,
            camera=cam,
            sim_time_s=0.0,
            width=K.width,
            height=K.height,
            pixels=np.ascontiguousarray(img).tobytes(),
            pose=np.asarray(pose).ravel().tolist(),
            fx=K.fx,
            fy=K.fy,
            cx=K.cx,
            cy=K.cy,
        )
    return out


def lifted(arm: Arm, dz_mm: float) -> insertion.ShapeEstimate:
    """The straight arm's estimate, fully out, raised by ``dz_mm``."""
    est = insertion.placed_shape(arm, np.zeros((12, 2)), arm.total_length_mm)
    return dataclasses.replace(est, backbone_mm=est.backbone_mm + [0.0, 0.0, dz_mm])


def run_fake_mission(
    arm: Arm, path, n_ticks: int, outcome: str = "SUCCESS", captures: int = 2, world=None, channel_entities: bool = False
) -> Recorder:
    """A small run: uncoil then inspect, with telemetry, truth and estimate every tick."""
    rec = Recorder(path, recording_name="fake-mission", flush_interval_s=0.05, channel_entities=channel_entities)
    path_pts = np.column_stack([np.linspace(0, 300, 20), np.zeros(20), np.linspace(0, 30, 20)])
    rec.log_static(arm, world or load_world(), mission_text="mission: fake\n", robot_text="name: slender_25dof\n", path_points_mm=path_pts)
    half = n_ticks // 2
    captured = 0
    for i in range(n_ticks):
        rec.begin_tick(i, 0.02 * i)
        q = np.full((12, 2), 0.001 * i)
        bb = kinematics.forward_kinematics(arm, q).backbone_mm
        rec.log_telemetry(telemetry(i, feed_mm=arm.total_length_mm))  # fully out: every section drawn
        rec.log_truth(truth(i, bb))
        rec.log_estimate(insertion.placed_shape(arm, q, arm.total_length_mm))
        rec.log_metrics(drift_mm=0.01 * i, tip_error_mm=0.02 * i, clearance_mm=5.0 - 0.01 * i, insertion_mm=0.5 * i, unused=None)
        last = i == n_ticks - 1
        nodes = {
            "mission": outcome if last else "RUNNING",
            "mission/uncoil": "SUCCESS" if i >= half else "RUNNING",
            "mission/inspect": (outcome if last else "RUNNING") if i >= half else "INVALID",
        }
        active = [] if last else (["mission", "mission/inspect"] if i >= half else ["mission", "mission/uncoil"])
        bb_changes = {"insertion_mm": f"{0.5 * (i // 5):.1f}"}
        rec.log_tree(nodes, active, bb_changes)
        if i >= half and captured < captures:
            rec.image("left", frame("left", 40 + captured))
            rec.image("right", frame("right", 80 + captured))
            captured += 1
        if i == half:
            rec.event("info", "uncoil done")
            rec.points("cutter_path", np.column_stack([np.linspace(0, 5, 10), np.zeros(10), np.zeros(10)]))
            rec.scalar("depth_mm", 0.4)
    rec.event("info" if outcome == "SUCCESS" else "error", f"mission {outcome.lower()}")
    rec.close()
    return rec
