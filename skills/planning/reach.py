"""Can the tip stage machine the blend from a planned stand-off? (the planner's machining check)

The ``blend`` skill machines with the last three sections (6 DoF, ``skills.solvers.machining_ik
.MachiningIK``) while the other nine hold the pose tip-following left them in. Whether the
cutter can follow the blend's path from there depends on that pose: a nearly straight tip stage
cannot move its TCP along its own axis (a singular pose), and the DLS solver then lags the
plunge into the chord. This module predicts the outcome for a planned path before anything
moves:

1. **Tip stage on the path.** Under follow-the-leader the arm lies on the path. After the
   blend's own approach (straight along the tool's heading until the cutter is just clear of
   the edge, as :class:`skills.behaviours.blend.Blend` does) the tip stage covers the last 150 mm of the
   path so extended. Its six bending angles are fitted to that piece of path (least squares on
   the backbone points, the proximal sections straight in the model).
2. **The cut.** The blend's cutter-centre targets (lead-in, the circular passes, lead-out and
   the way back, at the blend's spacing, from :mod:`skills.models.blendplan`) are tracked from that
   pose with the solvers' own :class:`~skills.solvers.machining_ik.MachiningIK`, exactly as the
   skill does (the cutter's axis held within 1 deg to the cut's frame, the one the tool turns
   into from the holding pose: ``MachiningIK.cut_frame``); the result
   is the largest tracking error and the reach margin: the smallest singular value of the tool
   stage's TCP Jacobian along the cut (mm/rad; near 0 = singular).

Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skills.models.arm import Arm
from skills.planning.curves import arc_lengths

__all__ = ["BlendEnvelope", "ReachResult", "blend_envelope", "tool_stage_q", "blend_reach"]

#: sections of the tool stage (the blend's machining mode)
N_TOOL = 3


@dataclass(frozen=True)
class BlendEnvelope:
    """The blend the stand-off must allow, in the blade's edge frame.

    Attributes:
        edge_T: 4x4 edge frame in the base frame (x along the edge toward the tip, y into the
            chord; ``World.edge_frame``).
        passes_uv: cutter-centre targets (u, v) mm of each pass, lead-in and lead-out included.
        cutter_radius_mm: the cutter's radius.
        approach_mm: lead-in/out clear of the edge (the blend's ``approach_mm``).
        depth_mm, length_mm: the blend checked (defect + cleanup, or the operator's envelope).
    """

    edge_T: np.ndarray
    passes_uv: tuple[np.ndarray, ...]
    cutter_radius_mm: float
    approach_mm: float
    depth_mm: float
    length_mm: float

    def to_base(self, uv: np.ndarray) -> np.ndarray:
        """(M, 2) edge-frame points -> (M, 3) base frame."""
        a = np.asarray(uv, dtype=float).reshape(-1, 2)
        T = self.edge_T
        return T[:3, 3] + a[:, :1] * T[:3, 0] + a[:, 1:2] * T[:3, 1]


def blend_envelope(
    edge_T: np.ndarray,
    depth_mm: float,
    length_mm: float,
    *,
    cutter_diameter_mm: float,
    ratio: float = 4.0,
    cleanup_margin_mm: float = 0.1,
    depth_per_pass_mm: float = 0.15,
    approach_mm: float = 0.5,
    step_mm: float = 0.05,
) -> BlendEnvelope:
    """The blend ``skills.behaviours.blend`` would cut over a defect ``depth_mm`` deep and ``length_mm`` long.

    Raises:
        ValueError: a blend that cannot be planned (see :func:`skills.models.blendplan.plan_blend`).
    """
    from skills.models import blendplan as bp

    plan = bp.plan_blend(
        float(depth_mm),
        float(length_mm),
        0.5,
        ratio=ratio,
        cleanup_margin_mm=cleanup_margin_mm,
        cutter_diameter_mm=cutter_diameter_mm,
        depth_per_pass_mm=depth_per_pass_mm,
    )
    passes = []
    for d in plan.passes_mm:
        uv = bp.cutter_centre_path(plan, d, step_mm=step_mm)
        passes.append(np.vstack([uv[0] + [0.0, -approach_mm], uv, uv[-1] + [0.0, -approach_mm]]))
    return BlendEnvelope(
        np.asarray(edge_T, dtype=float), tuple(passes), 0.5 * cutter_diameter_mm, approach_mm, plan.depth_mm, plan.length_mm
    )


@dataclass
class ReachResult:
    """What the machining check found.

    Attributes:
        ok: every cutter target tracked within the tolerance.
        max_error_mm: largest distance of the model's TCP from its target.
        min_sigma_mm_rad: reach margin: smallest singular value of the tool stage's TCP
            Jacobian along the cut (0 at a singular pose).
        approach_mm: the blend's straight approach from the stand-off.
        tool_bend_deg: total bend of the tool stage at the holding pose.
        reason: why not ok ("" when ok).
    """

    ok: bool
    max_error_mm: float
    min_sigma_mm_rad: float
    approach_mm: float
    tool_bend_deg: float
    reason: str = ""


def _frame_on(points: np.ndarray, s: np.ndarray, at: float) -> tuple[np.ndarray, np.ndarray]:
    """Origin and rotation (columns x = tangent, y, z) of a frame on the polyline at arc ``at``."""
    o = np.array([np.interp(at, s, points[:, i]) for i in range(3)])
    a = np.array([np.interp(at + 2.0, s, points[:, i]) for i in range(3)])
    b = np.array([np.interp(at - 2.0, s, points[:, i]) for i in range(3)])
    x = a - b
    x /= np.linalg.norm(x)
    ref = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y = np.cross(ref, x)
    y /= np.linalg.norm(y)
    return o, np.column_stack([x, y, np.cross(x, y)])


def tool_stage_q(arm: Arm, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Fit the tool stage to the end of a path (the tip disk at the path's end).

    Returns:
        (q (12, 2): the proximal sections straight, the tool stage fitted; origin (3,) and
        rotation (3, 3) of the tool stage's base frame on the path (base frame); rms fit
        error mm).
    """
    from scipy.optimize import least_squares

    from skills.models.kinematics import backbone_layout, forward_kinematics

    P = np.asarray(points_mm, dtype=float)
    s = arc_lengths(P)
    n0 = arm.n_sections - N_TOOL
    L0 = float(arm.section_starts_mm[n0])
    L_tool = arm.total_length_mm - L0
    start = float(s[-1]) - L_tool
    if start < 2.0:
        raise ValueError(f"the path ({s[-1]:.0f} mm) is shorter than the tool stage ({L_tool:.0f} mm)")
    o, R = _frame_on(P, s, start)
    sec, arc = backbone_layout(arm)
    sel = np.flatnonzero(sec >= n0)[::4]
    u = arc[sel] - L0 + start
    want = np.stack([np.interp(u, s, P[:, i]) for i in range(3)], axis=1)
    want_fk = (want - o) @ R + np.array([L0, 0.0, 0.0])
    lim = np.repeat(arm.joint_limits_rad[n0:], 2) * 0.999

    def res(x: np.ndarray) -> np.ndarray:
        q = np.zeros((arm.n_sections, 2))
        q[n0:] = x.reshape(-1, 2)
        return (forward_kinematics(arm, q).backbone_mm[sel] - want_fk).reshape(-1)

    sol = least_squares(res, np.zeros(2 * N_TOOL), bounds=(-lim, lim), xtol=1e-10, ftol=1e-10, max_nfev=200)
    q = np.zeros((arm.n_sections, 2))
    q[n0:] = sol.x.reshape(-1, 2)
    rms = float(np.sqrt(np.mean(sol.fun.reshape(-1, 3) ** 2) * 3))
    return q, o, R, rms


def _tool_jacobian(arm: Arm, q: np.ndarray, n0: int, dq: float = 1e-6) -> np.ndarray:
    """3 x 6 Jacobian of the TCP position with respect to the tool stage's angles (central
    differences of the compiled forward kinematics: no symbolic Jacobian to build)."""
    from skills.models.kinematics import forward_kinematics

    J = np.zeros((3, 2 * N_TOOL))
    for j in range(2 * N_TOOL):
        qp, qm = q.copy(), q.copy()
        k, a = n0 + j // 2, j % 2
        qp[k, a] += dq
        qm[k, a] -= dq
        J[:, j] = (forward_kinematics(arm, qp).tcp_pose[:3, 3] - forward_kinematics(arm, qm).tcp_pose[:3, 3]) / (2 * dq)
    return J


def _line(a: np.ndarray, b: np.ndarray, step: float, n_min: int = 1) -> np.ndarray:
    n = max(1, int(n_min), int(math.ceil(float(np.linalg.norm(b - a)) / step)))
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


def blend_reach(
    arm: Arm,
    points_mm: np.ndarray,
    heading: np.ndarray,
    envelope: BlendEnvelope,
    *,
    tolerance_mm: float = 0.02,
    step_mm: float = 0.05,
) -> ReachResult:
    """Would the blend's cutter path be reachable from the stand-off at the end of ``points_mm``?

    Args:
        arm: the robot.
        points_mm: (N, 3) planned centreline from the exit to the tip disk at the stand-off.
        heading: (3,) tool heading at the stand-off.
        envelope: :func:`blend_envelope`.
        tolerance_mm: the blend's ``ik_tolerance_mm``.
        step_mm: spacing of the cutter's targets (the blend's ``path_step_mm``).
    """
    from skills.models.kinematics import forward_kinematics
    from skills.solvers.machining_ik import MachiningIK
    from skills.solvers.tool_path import TURN_STEP_RAD, frames_between, rotation_vector

    P = np.asarray(points_mm, dtype=float)
    h = np.asarray(heading, dtype=float) / np.linalg.norm(heading)
    T = envelope.edge_T
    ee = arm.end_effector.length_mm
    tcp = P[-1] + ee * h
    # the blend's approach: straight along the heading until the cutter is clear of the edge by approach_mm + 0.2
    clear_v = -(envelope.cutter_radius_mm + envelope.approach_mm + 0.2)
    hv = float(h @ T[:3, 1])
    v_now = float((tcp - T[:3, 3]) @ T[:3, 1])
    first = envelope.to_base(envelope.passes_uv[0])
    ahead = (clear_v - v_now) / hv if hv > 0.2 else float(np.min((first - tcp) @ h))
    if ahead > 0.5:
        n = max(1, int(math.ceil(ahead / 1.0)))
        P = np.vstack([P, P[-1] + np.outer(np.arange(1, n + 1) * (ahead / n), h)])
    else:
        ahead = 0.0
    q, o, R, _rms = tool_stage_q(arm, P)
    n0 = arm.n_sections - N_TOOL
    L0 = float(arm.section_starts_mm[n0])

    def to_fk(pb: np.ndarray) -> np.ndarray:
        return (np.asarray(pb) - o) @ R + np.array([L0, 0.0, 0.0])

    # the skill's own solver and tool frames: the holding pose's frame turned to the cut's
    # (MachiningIK.cut_frame) on the way to the first pass, held along the passes, turned back
    ik = MachiningIK(arm, q, tolerance_mm=tolerance_mm)
    hold = forward_kinematics(arm, q).tcp_pose[:3, 3].copy()
    passes = [to_fk(envelope.to_base(uv)) for uv in envelope.passes_uv]
    cut_frame = ik.cut_frame(np.vstack(passes))
    n_turn = max(1, int(math.ceil(float(np.linalg.norm(rotation_vector(ik.frame_start.T @ cut_frame))) / TURN_STEP_RAD)))
    last = hold.copy()
    worst = 0.0
    worst_axis = 0.0
    sigma = math.inf
    for k in range(len(passes) + 1):
        if k < len(passes):
            way = _line(last, passes[k][0], step_mm, n_turn if k == 0 else 1)[:-1]
            tg = np.vstack([way, passes[k]])
            frames = np.repeat(cut_frame[None], len(tg), axis=0)
            if k == 0:
                frames[: len(way)] = frames_between(ik.frame_start, cut_frame, len(way))
        else:
            tg = _line(last, hold, step_mm, n_turn)
            frames = frames_between(cut_frame, ik.frame_start, len(tg))
        for i, t in enumerate(tg):
            u = ik.update(t, frames[i])
            worst = max(worst, u.error_mm)
            worst_axis = max(worst_axis, u.axis_error_rad)
            if i % 25 == 0:
                sigma = min(sigma, float(np.linalg.svd(_tool_jacobian(arm, ik.q, n0), compute_uv=False)[-1]))
        last = tg[-1]
    bend = float(np.degrees(np.sum(np.linalg.norm(q[n0:], axis=1))))
    ok = worst <= tolerance_mm and worst_axis <= ik.axis_tolerance_rad
    why = (
        ""
        if ok
        else f"from this stand-off the last {N_TOOL} sections cannot follow the blend's cutter path with the cutter's axis held "
        f"(off by {worst:.2f} mm, the axis by {math.degrees(worst_axis):.1f} deg, limits {tolerance_mm:g} mm and "
        f"{math.degrees(ik.axis_tolerance_rad):g} deg; the tool stage is bent {bend:.0f} deg, reach margin {sigma:.1f} mm/rad)"
    )
    return ReachResult(ok, float(worst), float(sigma), float(ahead), bend, why)
