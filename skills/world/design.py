"""Placing the guide exit: the base-frame pose in the engine frame that brings a path's end to
a stand-off in front of a blade's leading edge, and the insertion check the mock-up is built to.

The shipped mock-up's ``guide_exit`` came from :func:`place_exit` with the paper's navigation
path. :func:`follow_the_leader_body` is the approximation the world tests use to check that
the arm clears every vane and wall along the insertion: the arm's centreline is the path
behind the tip.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np

from skills.models.paths import load_path
from skills.world.model import World

__all__ = ["path_frames", "place_exit", "follow_the_leader_body", "load_paper_path"]


def _rot(axis: np.ndarray, ang: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(ang) * K + (1.0 - math.cos(ang)) * K @ K


def load_paper_path(step_mm: float = 1.0) -> np.ndarray:
    """The paper's navigation path (Axinte et al., Sec. VI.B: Trent XWB, to IPC stage 1), (N, 3)
    mm in the base frame from the exit, from ``missions/paths/trent_xwb_ipc_stage1.yaml``."""
    f = resources.files("missions") / "paths" / "trent_xwb_ipc_stage1.yaml"
    return np.asarray(load_path(str(f)).points_mm(step_mm), dtype=float)


def path_frames(points_mm: np.ndarray) -> np.ndarray:
    """Rotation-minimising frames along a path (N, 3, 3): columns x (heading), y, z; the first
    frame is the identity (the exit frame), so no torsion is added along the way."""
    P = np.asarray(points_mm, dtype=float)
    H = np.diff(P, axis=0)
    H = H / np.linalg.norm(H, axis=1)[:, None]
    H = np.vstack([H[:1], H])
    F = np.eye(3)
    first = H[0]
    ax = np.cross(np.array([1.0, 0.0, 0.0]), first)
    if np.linalg.norm(ax) > 1e-12:
        F = _rot(ax, math.asin(min(1.0, float(np.linalg.norm(ax))))) @ F
    out = np.empty((len(P), 3, 3))
    out[0] = F
    for i in range(1, len(P)):
        a, b = H[i - 1], H[i]
        ax = np.cross(a, b)
        s = float(np.linalg.norm(ax))
        if s > 1e-12:
            F = _rot(ax, math.atan2(s, float(a @ b))) @ F
        out[i] = F
    return out


def place_exit(
    world: World, points_mm: np.ndarray, blade: str, span_position: float, standoff_mm: float, tcp_offset_mm: float
) -> np.ndarray:
    """engine_from_base (4x4) that puts the path's end (the tip disk) so that the TCP
    (``tcp_offset_mm`` further along the final heading) is ``standoff_mm`` in front of the
    blade's leading edge at ``span_position``, looking downstream along the engine axis with
    the tip's z radial (image y along the span).
    """
    frames = path_frames(points_mm)
    Fb = frames[-1]
    row, k = world.blade(blade)
    phi = row.angle_of(k)
    e_r = np.array([0.0, -math.sin(phi), math.cos(phi)])
    e_a = np.array([1.0, 0.0, 0.0])
    Fe = np.column_stack([e_a, np.cross(e_r, e_a), e_r])
    R = Fe @ Fb.T
    le = np.array([row.axial_position_mm, 0.0, 0.0]) + (row.hub_radius_mm + span_position * row.span_mm) * e_r
    tip = le - (standoff_mm + tcp_offset_mm) * e_a
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tip - R @ np.asarray(points_mm, dtype=float)[-1]
    return T


def follow_the_leader_body(
    points_mm: np.ndarray,
    feed_mm: float,
    total_length_mm: float,
    section_starts_mm: np.ndarray,
    section_radii_mm: np.ndarray,
    ee_length_mm: float,
    step_mm: float = 2.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm's body at a feed when its centreline is the path behind the tip.

    Arc length s along the arm (0 at the base) lies at path arc ``u = s - (L - feed)``; the
    part with u < 0 is in the guide and left out. The end-effector continues straight along
    the last heading for ``ee_length_mm`` with the tip's radius.

    Returns:
        (points (N, 3) base frame, radii (N,), section index (N,)).
    """
    P = np.asarray(points_mm, dtype=float)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    u_path = np.concatenate([[0.0], np.cumsum(seg)])
    feed = min(float(feed_mm), float(u_path[-1]))
    u = np.arange(0.0, feed + 1e-9, step_mm)
    if u[-1] < feed:
        u = np.append(u, feed)
    pts = np.column_stack([np.interp(u, u_path, P[:, i]) for i in range(3)])
    s = u + (total_length_mm - feed)
    sec = np.clip(np.searchsorted(section_starts_mm, s, side="right") - 1, 0, len(section_starts_mm) - 1)
    rad = np.asarray(section_radii_mm)[sec]
    if len(pts) >= 2:
        h = pts[-1] - pts[-2]
        h = h / np.linalg.norm(h)
    else:
        h = np.array([1.0, 0.0, 0.0])
    ee = pts[-1] + np.outer(np.arange(step_mm, ee_length_mm + 1e-9, step_mm), h)
    n_sec = len(section_starts_mm)
    pts = np.vstack([pts, ee])
    rad = np.concatenate([rad, np.full(len(ee), section_radii_mm[-1])])
    sec = np.concatenate([sec, np.full(len(ee), n_sec - 1)])
    return pts, rad, sec
