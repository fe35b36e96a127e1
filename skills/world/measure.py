"""Measuring a leading-edge notch from the tip cameras' stereo pair.

The pair is rectified (parallel cameras, see ``skills.world.cameras``), so a point's two images
lie on the same row. Along every row the blade's leading edge is the first clear step from the
dark engine beyond to the near, brightly lit blade; it is located to a fraction of a
pixel (the 50 % crossing of the step in linear intensity, after undoing the sensor's gamma),
in both images, and triangulated. Each edge point is expressed in the blade's section
coordinates (chordwise u, spanwise w) using the nominal blade geometry of the world model: the
camera pose gives the orientation, the images give the position. A straight line fitted
robustly to u(w) is the undamaged edge; the notch is where the edge is set back from it.

On an undamaged, rounded edge lit from the camera the brightness falls off toward the
silhouette, so the measured edge lies a little on the nose (``u_sil``, replayed in the section
plane from the nominal section, the viewpoints and the shading model), while in the notch it is
the sharp corner of the cut face; the set-back seen is ``max(depth(w) - u_sil, 0)``. A notch model (elliptical ``u``,
straight-flanked ``v``, or the circular ``arc`` of a blend where that fits clearly better) is fitted to the set-back with
``scipy.optimize.least_squares``; the uncertainty is twice the standard error from the fit's
covariance, combined with the pixel footprint and a share of the silhouette correction.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from skills.models.arm import Cameras
from skills.pack.protocol import CameraFrame
from skills.world.cameras import Intrinsics, Renderer
from skills.world.material import BladeMaterial
from skills.world.meshes import section_rings_un
from skills.world.model import EROSION_TAPER, World

__all__ = [
    "Defect",
    "MeasurementError",
    "measure_defect",
    "edge_points",
    "expected_measurement",
    "reference_edge_u",
    "render_reference_pair",
]


#: where the pair places the undamaged edge's silhouette: span positions (mm from the hub) -> chordwise u (mm)
Silhouette = Callable[[np.ndarray], np.ndarray]


class MeasurementError(ValueError):
    """The images do not show a measurable leading edge (says why)."""


@dataclass(frozen=True)
class Defect:
    """A measured leading-edge notch.

    Attributes:
        depth_mm: depth into the chord.
        length_mm: length along the edge (the notch's mouth).
        span_position: centre along the span, 0 hub .. 1 tip.
        uncertainty_mm: about 2 sigma, for depth and length.
        found: False if no notch was seen (the other values are then 0).
        shape: the model that fitted best: ``u`` (elliptical notch), ``v`` (straight flanks),
            ``arc`` (a circular blend), ``erosion`` (flat, tapered ends) or ``dent`` (a bell).
        kind: what that model stands for (:data:`FIT_KINDS`): ``notch``, ``blend``, ``erosion``
            or ``dent``; "" when nothing was found.
        edge_offset_mm: where the undamaged edge's silhouette was taken to lie at the notch's
            centre (u_sil): chordwise from the apex, row by row from the reference pair.
        profile_silhouette_mm: per profile row, where the pair places the undamaged edge there
            (the reference pair's silhouette, chordwise from the apex; one value for every row
            with the section-plane replay).
        centre_base_mm: the notch's centre on the undamaged edge line, base frame.
        standoff_mm: distance from the left camera to the centre.
        rows: image rows that contributed.
        profile_w_mm, profile_depth_mm: the measured depth of the edge along the span (mm from
            the hub; where the edge is set back, the set-back plus ``edge_offset_mm``), averaged
            over 7 rows (a local quadratic, about 0.23 mm of span at 15 mm: one row alone
            scatters by ~0.01 mm); ``profile_depth_raw_mm`` row by row.
        profile_clean: per profile row, True where it and every row averaged into it are set
            back by more than ``notch_threshold_mm`` plus the margin asked for: there the
            profile is the cut's edge alone. Where a row averaged in is not (toward a notch's
            ends) the profile mixes the cut corner with the undamaged nose, a step of
            ``edge_offset_mm``, and a row's side of the threshold can flip with the noise.
        notch_threshold_mm: the set-back (mm) beyond which a row counts as in the notch.
        edge_noise_mm: the scatter (1 sigma, mm) of the undamaged edge's rows about its line.
        blade, span_length_mm: the blade measured and its span.
        edge_point_mm: the centre on the undamaged edge line, base frame (= centre_base_mm).
        span_dir, chord_dir: unit vectors along the edge (toward the tip) and into the chord
            at the centre, base frame.
    """

    depth_mm: float
    length_mm: float
    span_position: float
    uncertainty_mm: float
    found: bool = True
    shape: str = ""
    kind: str = ""
    centre_base_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    standoff_mm: float = 0.0
    rows: int = 0
    profile_w_mm: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    profile_depth_mm: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    profile_depth_raw_mm: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    profile_clean: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)
    notch_threshold_mm: float = 0.0
    edge_noise_mm: float = 0.0
    edge_offset_mm: float = 0.0
    profile_silhouette_mm: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    blade: str = ""
    span_length_mm: float = 0.0
    edge_point_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    span_dir: tuple[float, float, float] = (0.0, 0.0, 1.0)
    chord_dir: tuple[float, float, float] = (1.0, 0.0, 0.0)


def _linear(img: np.ndarray, gamma: float) -> np.ndarray:
    return 255.0 * np.power(np.asarray(img, dtype=np.float64) / 255.0, gamma)


def _row_edges(E: np.ndarray, x_pred: np.ndarray, side: int, window_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Subpixel position of the first clear step (dark -> bright toward ``side``) in each row near
    ``x_pred``; nan where none is clear. Also the (dark, bright) levels of each step."""
    H, W = E.shape
    g = cv2.Sobel(E, cv2.CV_64F, 1, 0, ksize=3) * side
    scale = max(float(np.percentile(E[::4, ::4], 99.5)), 1.0)  # exposure: thresholds are relative to it
    g_min, step_min = 0.4 * scale, 0.06 * scale
    out = np.full(H, np.nan)
    levels = np.full((H, 2), np.nan)
    for v in range(H):
        lo = int(max(2, x_pred[v] - window_px))
        hi = int(min(W - 3, x_pred[v] + window_px))
        if hi - lo < 8:
            continue
        gw = g[v, lo:hi]
        gmax = float(gw.max())
        if gmax < g_min:
            continue
        # the silhouette is the first clear step seen from the dark side (a dim cut face can
        # follow it with a stronger step to the blade's side)
        peaks = np.nonzero((gw[1:-1] >= gw[:-2]) & (gw[1:-1] >= gw[2:]) & (gw[1:-1] > 0.3 * gmax))[0] + 1
        if peaks.size == 0:
            continue
        j = lo + int(peaks[0] if side > 0 else peaks[-1])
        a0, a1 = (j - 9, j - 3) if side > 0 else (j + 4, j + 10)
        b0, b1 = (j + 4, j + 10) if side > 0 else (j - 9, j - 3)
        if min(a0, b0) < 0 or max(a1, b1) > W:
            continue
        sd, sb = np.sort(E[v, a0:a1]), np.sort(E[v, b0:b1])  # medians of the 6 pixels either side
        dark = 0.5 * float(sd[2] + sd[3])
        bright = 0.5 * float(sb[2] + sb[3])
        if bright - dark < step_min:
            continue
        mid = 0.5 * (dark + bright)
        seg = E[v, j - 4 : j + 5] * side
        xs = np.arange(j - 4, j + 5)
        s = seg - mid * side
        k = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
        if k.size == 0:
            continue
        kk = k[np.argmin(np.abs(k - 4))]
        f = -s[kk] / (s[kk + 1] - s[kk])
        out[v] = xs[kk] + f
        levels[v] = (dark, bright)
    return out, levels


def edge_points(
    left: np.ndarray,
    right: np.ndarray,
    K: Intrinsics,
    baseline_mm: float,
    x_pred: np.ndarray,
    side: int,
    disparity_pred: float,
    gamma: float = 2.2,
    right_in_left: np.ndarray | None = None,
) -> np.ndarray:
    """Triangulated leading-edge points, one per row, in the left camera's frame (N, 5):
    (row, X, Y, Z mm, dark/bright ratio of the step in the left image).

    The right camera is ``baseline_mm`` along the left's x (a rectified pair), or where
    ``right_in_left`` (its 4x4 pose in the left camera's frame) says: then each point is the
    midpoint of the shortest segment between the two rays (the edge is searched on the same row
    in both images; a pair a fraction of a pixel off rectification moves a near-vertical edge
    along the row by much less than that)."""
    EL, ER = _linear(left, gamma), _linear(right, gamma)
    xl, lev = _row_edges(EL, x_pred, side, 60.0)
    xr, _lev = _row_edges(ER, xl - disparity_pred, side, max(12.0, 0.15 * disparity_pred))
    v = np.arange(len(xl), dtype=float)
    ok = np.isfinite(xl) & np.isfinite(xr) & (xl - xr > 1.0)
    if right_in_left is None:
        d = xl[ok] - xr[ok]
        Z = K.fx * baseline_mm / d
        X = (xl[ok] - K.cx) * Z / K.fx
        Y = (v[ok] - K.cy) * Z / K.fy
        return np.column_stack([v[ok], X, Y, Z, lev[ok, 0] / lev[ok, 1]])
    M = np.asarray(right_in_left, dtype=float)
    yv = (v[ok] - K.cy) / K.fy
    dl = np.column_stack([(xl[ok] - K.cx) / K.fx, yv, np.ones(ok.sum())])
    # the right image's row of each point (its epipolar line is a fraction of a pixel off the
    # left's row when the pair is off rectification; a sloping edge, a blend's flank, moves
    # along the row by that much times its slope): at the rectified depth estimate
    Z0 = K.fx * baseline_mm / (xl[ok] - xr[ok])
    P_r = (dl * Z0[:, None] - M[:3, 3]) @ M[:3, :3]  # the point in the right camera's frame
    v_r = K.fy * P_r[:, 1] / P_r[:, 2] + K.cy
    fin = np.isfinite(xr)
    xr_at = np.interp(v_r, v[fin], xr[fin])
    near = np.abs(v_r - v[ok]) < 2.0  # (a larger offset is not a settling arm: keep the row)
    xr_at = np.where(near & np.isfinite(xr_at), xr_at, xr[ok])
    dr = np.column_stack([(xr_at - K.cx) / K.fx, (v_r - K.cy) / K.fy, np.ones(ok.sum())]) @ M[:3, :3].T
    o = M[:3, 3]
    a = np.einsum("ij,ij->i", dl, dl)
    b = np.einsum("ij,ij->i", dl, dr)
    c = np.einsum("ij,ij->i", dr, dr)
    e1, e2 = dl @ o, dr @ o
    den = np.maximum(a * c - b * b, 1e-15)
    s_l = (c * e1 - b * e2) / den
    s_r = (b * e1 - a * e2) / den
    P = 0.5 * (s_l[:, None] * dl + o + s_r[:, None] * dr)
    return np.column_stack([v[ok], P, lev[ok, 0] / lev[ok, 1]])


PROFILE_ROWS = 7  # rows averaged along the span for the edge profile (a local quadratic)


def _smooth_profile(d: np.ndarray) -> np.ndarray:
    """Savitzky-Golay average (quadratic, PROFILE_ROWS rows) of a profile sampled row by row."""
    if len(d) < PROFILE_ROWS + 2:
        return d.copy()
    from scipy.signal import savgol_filter

    return np.asarray(savgol_filter(d, PROFILE_ROWS, 2, mode="interp"))


def _clean_rows(in_notch: np.ndarray) -> np.ndarray:
    """Rows (sorted along the span) whose whole ``PROFILE_ROWS`` window lies in the notch."""
    h = PROFILE_ROWS // 2
    n = len(in_notch)
    out = np.zeros(n, dtype=bool)
    if n < PROFILE_ROWS:
        return out
    c = np.concatenate([[0], np.cumsum(in_notch.astype(int))])
    idx = np.arange(h, n - h)
    out[idx] = (c[idx + h + 1] - c[idx - h]) == PROFILE_ROWS
    return out


def _shape_f(shape: str, x: np.ndarray, depth_over_length: float = 0.25) -> np.ndarray:
    """Depth over maximum depth at x = (w - centre) / (length / 2): ``u`` an ellipse, ``v``
    straight flanks, ``arc`` the circular arc of a blend (its radius set by depth and length),
    ``erosion`` flat with half-cosine ends, ``dent`` a cosine bell (``skills.world.model.NotchSpec``'s kinds)."""
    inside = np.abs(x) < 1.0
    if shape == "erosion":
        f = 0.5 * (1.0 - np.cos(math.pi * np.clip((1.0 - np.abs(x)) / (2.0 * EROSION_TAPER), 0.0, 1.0)))
    elif shape == "dent":
        f = 0.5 * (1.0 + np.cos(math.pi * np.clip(x, -1.0, 1.0)))
    elif shape == "v":
        f = 1.0 - np.abs(x)
    elif shape == "arc":
        h = max(depth_over_length, 1e-6)  # depth in units of the length
        R = (0.25 + h * h) / (2.0 * h)
        f = (np.sqrt(np.clip(R * R - (0.5 * x) ** 2, 0.0, None)) - (R - h)) / h
    else:
        f = np.sqrt(np.clip(1.0 - x * x, 0.0, 1.0))
    return np.where(inside, np.clip(f, 0.0, None), 0.0)


def _ray_hits(e: np.ndarray, dirs: np.ndarray, ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hit of 2-D rays from ``e`` along ``dirs`` (N, 2) with a closed outline: (distance
    (N,) inf on a miss, edge index (N,))."""
    a = ring
    b = np.roll(ring, -1, axis=0)
    ab = b - a
    ea = a - e
    den = dirs[:, 0:1] * ab[None, :, 1] - dirs[:, 1:2] * ab[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ea[None, :, 0] * ab[None, :, 1] - ea[None, :, 1] * ab[None, :, 0]) / den
        s = (ea[None, :, 0] * dirs[:, 1:2] - ea[None, :, 1] * dirs[:, 0:1]) / den
    ok = (np.abs(den) > 1e-15) & (t > 0) & (s >= 0) & (s <= 1)
    t = np.where(ok, t, np.inf)
    j = np.argmin(t, axis=1)
    return t[np.arange(len(t)), j], j


def _edge_bias_u(
    world: World,
    blade: str,
    eyes_engine: tuple[np.ndarray, np.ndarray],
    light_engine: np.ndarray,
    point_engine: np.ndarray,
    fx: float,
    dark_ratio: float,
) -> float:
    """Chordwise position at which the stereo pair places an undamaged leading edge.

    On a rounded edge lit from the camera, brightness falls to nothing at the silhouette, so the
    50 % crossing of the edge step lies a little on the nose. This replays the image step in
    the section plane with the renderer's shading model (Lambert, inverse square, the meshed
    nominal section, a 1-pixel box filter, the background at ``dark_ratio`` of the plateau),
    finds the crossing for each camera and intersects the two rays, as the pair does.
    """
    row, _k = world.blade(blade)
    ring = section_rings_un(row, np.zeros(1))[0]
    nrm_edges = np.roll(ring, -1, axis=0) - ring
    nrm_edges = np.column_stack([nrm_edges[:, 1], -nrm_edges[:, 0]])
    nrm_edges /= np.maximum(np.linalg.norm(nrm_edges, axis=1), 1e-15)[:, None]
    pts = world.point_to_blade_local(blade, np.vstack([eyes_engine[0], eyes_engine[1], light_engine, point_engine]))
    lgt = pts[2, :2]
    rays_out = []
    step = 0.05 / fx  # 0.05 px in angle
    for e in (pts[0, :2], pts[1, :2]):
        d0 = -e / np.linalg.norm(e)
        rel = ring - e
        ang = np.arctan2(d0[0] * rel[:, 1] - d0[1] * rel[:, 0], rel @ d0)
        cand = [(float(ang[int(np.argmax(ang))]), int(np.argmax(ang))), (float(ang[int(np.argmin(ang))]), int(np.argmin(ang)))]
        th_sil, j_sil = min(cand, key=lambda c: ring[c[1], 0])
        inward = -1.0 if th_sil == cand[0][0] else 1.0  # rotating this way from the silhouette hits the blade
        th = th_sil + inward * np.arange(-6.0 / fx, 16.0 / fx, step)
        c, s_ = np.cos(th), np.sin(th)
        dirs = np.column_stack([c * d0[0] - s_ * d0[1], s_ * d0[0] + c * d0[1]])
        dist, j = _ray_hits(e, dirs, ring)
        hit = np.isfinite(dist)
        p = e + np.where(hit, dist, 0.0)[:, None] * dirs
        L = lgt - p
        dl = np.linalg.norm(L, axis=1)
        val = np.abs(np.einsum("ij,ij->i", nrm_edges[j], L)) / dl**3
        n_box = int(round(1.0 / 0.05))
        px = (th - th_sil) * inward * fx  # pixels from the silhouette, into the blade
        bg = np.where(hit, val, 0.0)
        box = np.convolve(bg, np.ones(n_box) / n_box, mode="same")
        x_c = 0.0
        for _ in range(3):  # the image step: dark before, the plateau 4..10 px after the crossing
            win = (px > x_c + 4.0) & (px < x_c + 10.0)
            ref = float(np.median(box[win])) if win.any() else float(box.max())
            prof = np.convolve(np.where(hit, val, dark_ratio * ref), np.ones(n_box) / n_box, mode="same")
            mid = 0.5 * (dark_ratio * ref + ref)
            k = np.nonzero((prof[:-1] < mid) & (prof[1:] >= mid) & (px[:-1] > -3.0))[0]
            if k.size == 0:
                return 0.0
            kk = k[0]
            f = (mid - prof[kk]) / (prof[kk + 1] - prof[kk])
            x_c = px[kk] + f * (px[kk + 1] - px[kk])
        th_x = th_sil + inward * x_c / fx
        rays_out.append((e, np.array([np.cos(th_x) * d0[0] - np.sin(th_x) * d0[1], np.sin(th_x) * d0[0] + np.cos(th_x) * d0[1]])))
    (e1, d1), (e2, d2) = rays_out
    A = np.column_stack([d1, -d2])
    if abs(np.linalg.det(A)) < 1e-12:
        return 0.0
    s1, _t = np.linalg.solve(A, e2 - e1)
    return float((e1 + s1 * d1)[0])


_REFERENCE: dict[tuple[int, tuple[Cameras, str, float]], tuple[World, Renderer, BladeMaterial, BladeMaterial]] = {}
_REFERENCE_LOCK = threading.RLock()


def _reference_renderer(
    world: World, blade: str, K: Intrinsics, baseline_mm: float, gamma: float
) -> tuple[Renderer, BladeMaterial, BladeMaterial] | None:
    """A noise-free renderer of the world for the camera model of these intrinsics, with two
    materials of ``blade``: the undamaged nominal edge and one for an expected profile; None
    for intrinsics that are not the robot file's pinhole model."""
    cams = Cameras(float(baseline_mm), 2.0 * math.atan(0.5 * K.width / K.fx), int(K.width), int(K.height))
    key = (id(world), (cams, blade, round(gamma, 6)))
    hit = _REFERENCE.get(key)
    if hit is not None and hit[0] is world:
        return hit[1], hit[2], hit[3]
    r = Renderer(world, cams, noise_dn=0.0, gamma=gamma)
    if abs(r.K.fx - K.fx) > 1e-6 * K.fx or abs(r.K.cx - K.cx) > 1e-6 or abs(r.K.cy - K.cy) > 1e-6:
        return None
    nominal = BladeMaterial(world, blade, as_built=False)
    expected = BladeMaterial(world, blade, as_built=False)
    _REFERENCE[key] = (world, r, nominal, expected)
    return r, nominal, expected


def render_reference_pair(
    world: World,
    blade: str,
    cam_left_engine: np.ndarray,
    K: Intrinsics,
    baseline_mm: float,
    gamma: float = 2.2,
    profile: tuple[np.ndarray, np.ndarray] | None = None,
    cam_right_engine: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The pair the cameras would see from these poses (camera model: pinhole, the tip's light,
    the renderer's shading, no noise) if ``blade``'s leading edge were undamaged, or cut to
    ``profile`` (span stations mm from the hub, depth mm); None for intrinsics that are not the robot file's camera model.

    The right camera is where its frame says (``cam_right_engine``: the two images of a pair
    are captured one after the other, and an arm still settling has moved a little between
    them), else ``baseline_mm`` along the left camera's x. Each image is lit from the TCP at
    its own pose (half the baseline beside its camera)."""
    ref = _reference_renderer(world, blade, K, baseline_mm, gamma)
    if ref is None:
        return None
    r, nominal, expected = ref
    C = np.asarray(cam_left_engine, dtype=float)
    if cam_right_engine is None:
        CR = C.copy()
        CR[:3, 3] = C[:3, 3] + baseline_mm * C[:3, 0]  # the right camera: +x of the left (rectified pair)
    else:
        CR = np.asarray(cam_right_engine, dtype=float)
    light_l = C[:3, 3] + 0.5 * baseline_mm * C[:3, 0]  # the light at the TCP, between the cameras
    light_r = CR[:3, 3] - 0.5 * baseline_mm * CR[:3, 0]
    with _REFERENCE_LOCK:
        if profile is None:
            r.set_blade_state({blade: nominal})
        else:
            expected.set_profile(*profile)
            r.set_blade_state({blade: expected})
        imgL, _ = r.render(C, light_l)
        imgR, _ = r.render(CR, light_r)
    return imgL, imgR


def reference_edge_u(
    world: World,
    blade: str,
    cam_left_engine: np.ndarray,
    K: Intrinsics,
    baseline_mm: float,
    x_pred: np.ndarray,
    side: int,
    disparity_pred: float,
    gamma: float = 2.2,
    cam_right_engine: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Where this stereo pair places the blade's undamaged leading edge, row by row.

    Renders the nominal (undamaged) blade from the same two camera poses
    (:func:`render_reference_pair`), runs the same edge location and triangulation on it, and
    returns (w mm from the hub, u mm chordwise) of the edge points found: on a rounded edge these
    lie on the nose, not at u = 0 (the silhouette of a round edge is not its apex, each camera
    sees a different tangent point, and a fraction of a pixel of difference between the two is
    hundredths of a mm of depth). Only nominal geometry and the images' own poses are used,
    nothing of the defect. None for intrinsics that are not the robot file's camera model, or too few edge rows.
    """
    pair = render_reference_pair(world, blade, cam_left_engine, K, baseline_mm, gamma, cam_right_engine=cam_right_engine)
    if pair is None:
        return None
    C = np.asarray(cam_left_engine, dtype=float)
    rel = None if cam_right_engine is None else np.linalg.inv(C) @ np.asarray(cam_right_engine, dtype=float)
    pts = edge_points(pair[0], pair[1], K, baseline_mm, x_pred, side, disparity_pred, gamma, right_in_left=rel)
    if len(pts) < 10:
        return None
    P_e = pts[:, 1:4] @ C[:3, :3].T + C[:3, 3]
    unw = world.point_to_blade_local(blade, P_e)
    return unw[:, 2], unw[:, 0]


def expected_measurement(
    world: World,
    blade: str,
    left_pose_base: np.ndarray,
    intrinsics: Intrinsics,
    baseline_mm: float,
    w_mm: np.ndarray,
    depth_mm: np.ndarray,
    gamma: float = 2.2,
    right_pose_base: np.ndarray | None = None,
    notch_threshold_mm: float | None = None,
    clean_margin_mm: float = 0.0,
) -> Defect | None:
    """What :func:`measure_defect` would report from this camera pose if the blade's edge were
    cut exactly to (w_mm, depth_mm): the pair rendered with the camera model and measured the
    same way. Comparing a measurement with it leaves out what the cameras cannot see (an edge
    cut back less than the depth of its silhouette's tangent point reads as undamaged) and the
    measurement's own small biases. ``notch_threshold_mm`` and ``clean_margin_mm`` go to
    :func:`measure_defect` (pass the real measurement's threshold, so that both class the rows
    alike). None for intrinsics that are not the robot file's camera model, or when the synthetic pair shows no measurable edge."""
    cam_e = world.engine_from_base @ np.asarray(left_pose_base, dtype=float)
    cam_r = None if right_pose_base is None else world.engine_from_base @ np.asarray(right_pose_base, dtype=float)
    pair = render_reference_pair(
        world, blade, cam_e, intrinsics, baseline_mm, gamma, profile=(np.asarray(w_mm), np.asarray(depth_mm)), cam_right_engine=cam_r
    )
    if pair is None:
        return None
    try:
        return measure_defect(
            pair[0],
            pair[1],
            world=world,
            blade=blade,
            left_pose=left_pose_base,
            right_pose=right_pose_base,
            intrinsics=intrinsics,
            baseline_mm=baseline_mm,
            gamma=gamma,
            notch_threshold_mm=notch_threshold_mm,
            clean_margin_mm=clean_margin_mm,
        )
    except MeasurementError:
        return None


def measure_defect(
    left: CameraFrame | np.ndarray,
    right: CameraFrame | np.ndarray,
    *,
    world: World,
    blade: str,
    left_pose: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
    baseline_mm: float | None = None,
    gamma: float = 2.2,
    reference: bool = True,
    right_pose: np.ndarray | None = None,
    notch_threshold_mm: float | None = None,
    clean_margin_mm: float = 0.0,
) -> Defect:
    """Find and measure the notch on a blade's leading edge from a stereo pair.

    Stages: the pair's images and poses (:func:`_stereo_input`), where the nominal edge lies
    in the image (:func:`_predicted_edge`), the edge's points in the blade's section
    coordinates (:func:`_edge_in_section`), the undamaged edge's line and the notch threshold
    (:func:`_edge_profile`), the notch's extent (:func:`_longest_notch_run`), where the pair
    places the undamaged edge's silhouette (:func:`_silhouette_u`), the notch model's fit
    (:func:`_fit_notch`) and its uncertainty (:func:`_fit_uncertainty_mm`).

    Args:
        left, right: ``skills.pack.protocol.CameraFrame`` (pose and intrinsics come with them) or
            images (H, W) uint8 with ``left_pose``, ``intrinsics`` and ``baseline_mm``.
        world: the world model (nominal blade geometry, engine_from_base).
        blade: the blade looked at, ``<row>/<kk>``.
        left_pose: left camera pose, base frame (4x4), for plain images.
        intrinsics: for plain images.
        baseline_mm: for plain images.
        gamma: the sensor's encoding gamma.
        right_pose: right camera pose, base frame (4x4), for plain images (default: the
            baseline along the left camera's x); with frames, the right frame's own pose.
        reference: locate the undamaged edge's silhouette by imaging the nominal blade with
            the camera model (:func:`reference_edge_u`); False: the faster section-plane
            replay (``_edge_bias_u``, biased by ~0.04 mm at 15 mm).
        notch_threshold_mm: the set-back (mm) beyond which a row is in the notch; default
            five times the edge's own scatter, at least 0.03 mm.
        clean_margin_mm: how far past the threshold (mm) a row must be set back to count in
            ``profile_clean``.

    Returns:
        :class:`Defect` (``found`` False when the edge shows no notch).

    Raises:
        MeasurementError: the edge is not in view or too few rows could be triangulated.
    """
    pair = _stereo_input(left, right, left_pose, intrinsics, baseline_mm, right_pose)
    row, _k = world.blade(blade)
    cam_e = world.engine_from_base @ pair.left_pose  # left camera in the engine frame
    pred = _predicted_edge(world, blade, cam_e, pair.K)
    edge = _edge_in_section(world, blade, pair, cam_e, pred, gamma)
    sil = _reference_silhouette(world, blade, pair, cam_e, pred, gamma) if reference else None
    # with the reference, every row's edge is taken relative to where the pair places the
    # undamaged edge in that row: the line fitted to what is left is the blade's registration
    rel = edge if sil is None else _SectionEdge(edge.points, edge.u_mm - sil(edge.w_mm), edge.w_mm)
    prof = _edge_profile(rel, notch_threshold_mm, clean_margin_mm)
    px_mm = pred.z_mid_mm / pair.K.fx
    if prof.in_notch.sum() < 3:
        return Defect(
            0.0,
            0.0,
            0.0,
            4.0 * prof.sigma_mm + px_mm,
            found=False,
            rows=len(edge.u_mm),
            profile_w_mm=prof.w_mm,
            profile_depth_mm=prof.setback_mm,
            profile_clean=prof.clean,
            notch_threshold_mm=prof.threshold_mm,
            edge_noise_mm=prof.sigma_mm,
            blade=blade,
            span_length_mm=row.span_mm,
        )
    wc0, L0, D0 = _longest_notch_run(prof, px_mm)
    if sil is None:  # the section-plane replay: one offset for the whole edge, at the notch
        u0 = _silhouette_u(world, blade, pair, cam_e, pred, gamma, wc0, float(np.median(edge.points[prof.on_line, 4])), False)
        sil = _constant(u0)
        line_has_sil = True
    else:
        line_has_sil = False
    u_rows = sil(prof.w_mm)
    fit = _fit_notch(prof, wc0, L0, D0, u_rows)
    D, wc, L = (float(v) for v in fit.result.x)
    u_sil = float(sil(np.array([wc]))[0])
    unc = _fit_uncertainty_mm(fit, px_mm, u_sil)
    eye = cam_e[:3, 3]
    u_line = prof.line[0] + prof.line[1] * wc + (0.0 if line_has_sil else u_sil)  # the silhouette line at the centre
    centre_e = world.blade_local_to_engine(blade, np.array([[u_line, 0.0, wc]]))[0]
    centre_b = world.to_base(centre_e.reshape(1, 3))[0]
    Efr = world.edge_frame(blade, wc / row.span_mm, base=True)
    prof_raw = np.where(prof.setback_mm > prof.threshold_mm, prof.setback_mm + u_rows, prof.setback_mm)
    return Defect(
        depth_mm=D,
        length_mm=abs(L),
        span_position=wc / row.span_mm,
        uncertainty_mm=unc,
        found=True,
        shape=fit.shape,
        kind=FIT_KINDS[fit.shape],
        centre_base_mm=(float(centre_b[0]), float(centre_b[1]), float(centre_b[2])),
        standoff_mm=float(np.linalg.norm(centre_e - eye)),
        rows=int(len(edge.u_mm)),
        profile_w_mm=prof.w_mm,
        profile_depth_mm=_smooth_profile(prof_raw),
        profile_depth_raw_mm=prof_raw,
        profile_clean=prof.clean,
        notch_threshold_mm=prof.threshold_mm,
        edge_noise_mm=prof.sigma_mm,
        edge_offset_mm=u_sil,
        profile_silhouette_mm=u_rows,
        blade=blade,
        span_length_mm=row.span_mm,
        edge_point_mm=(float(centre_b[0]), float(centre_b[1]), float(centre_b[2])),
        span_dir=(float(Efr[0, 0]), float(Efr[1, 0]), float(Efr[2, 0])),
        chord_dir=(float(Efr[0, 1]), float(Efr[1, 1]), float(Efr[2, 1])),
    )


@dataclass(frozen=True, eq=False)
class _StereoInput:
    """The pair's images (H, W), the left camera's pose (base frame), the right's (None: the
    baseline along the left's x), the intrinsics and the baseline in mm."""

    left: np.ndarray
    right: np.ndarray
    left_pose: np.ndarray
    right_pose: np.ndarray | None
    K: Intrinsics
    baseline_mm: float

    @property
    def right_in_left(self) -> np.ndarray | None:
        """The right camera's pose in the left's frame (None: rectified along the left's x)."""
        return None if self.right_pose is None else np.linalg.inv(self.left_pose) @ self.right_pose


def _stereo_input(
    left: CameraFrame | np.ndarray,
    right: CameraFrame | np.ndarray,
    left_pose: np.ndarray | None,
    intrinsics: Intrinsics | None,
    baseline_mm: float | None,
    right_pose: np.ndarray | None,
) -> _StereoInput:
    """The images, poses and intrinsics of two camera frames, or of plain images with their geometry."""
    if isinstance(left, CameraFrame) and isinstance(right, CameraFrame):
        Lp = np.array(left.pose, dtype=float).reshape(4, 4)
        Rp = np.array(right.pose, dtype=float).reshape(4, 4)
        return _StereoInput(
            np.frombuffer(left.pixels, dtype=np.uint8).reshape(left.height, left.width),
            np.frombuffer(right.pixels, dtype=np.uint8).reshape(right.height, right.width),
            Lp,
            Rp,
            Intrinsics(left.width, left.height, left.fx, left.fy, left.cx, left.cy),
            float(np.linalg.norm(Rp[:3, 3] - Lp[:3, 3])),
        )
    if isinstance(left, CameraFrame) or isinstance(right, CameraFrame):
        raise ValueError("give two camera frames or two images, not one of each")
    if left_pose is None or intrinsics is None or baseline_mm is None:
        raise ValueError("plain images need left_pose, intrinsics and baseline_mm")
    right_in_base = None if right_pose is None else np.asarray(right_pose, dtype=float)
    return _StereoInput(
        np.asarray(left), np.asarray(right), np.asarray(left_pose, dtype=float), right_in_base, intrinsics, float(baseline_mm)
    )


@dataclass(frozen=True, eq=False)
class _EdgePrediction:
    """Where the nominal leading edge lies in the left image.

    Attributes:
        x_px: (H,) predicted edge column per image row (-1e6 where the edge is not in the image).
        z_mid_mm: the edge's typical depth in front of the camera.
        side: +1 when the blade lies toward +x of the edge in the image, else -1.
    """

    x_px: np.ndarray
    z_mid_mm: float
    side: int


def _predicted_edge(world: World, blade: str, cam_e: np.ndarray, K: Intrinsics) -> _EdgePrediction:
    """The nominal blade's leading edge projected into the left image (``cam_e``: the left camera in the engine frame)."""
    row, _k = world.blade(blade)
    eye = cam_e[:3, 3]
    w_s = np.linspace(0.0, row.span_mm, 400)
    le = world.blade_local_to_engine(blade, np.column_stack([np.zeros_like(w_s), np.zeros_like(w_s), w_s]))
    le_c = (le - eye) @ cam_e[:3, :3]
    front = le_c[:, 2] > 1.0
    if front.sum() < 2:
        raise MeasurementError(f"the leading edge of {blade} is not in front of the camera")
    u_img = K.fx * le_c[front, 0] / le_c[front, 2] + K.cx
    v_img = K.fy * le_c[front, 1] / le_c[front, 2] + K.cy
    order = np.argsort(v_img)
    rows_v = np.arange(K.height, dtype=float)
    x_pred = np.interp(rows_v, v_img[order], u_img[order], left=np.nan, right=np.nan)
    if not np.isfinite(x_pred).any():
        raise MeasurementError(f"the leading edge of {blade} is not in the image")
    x_pred = np.where(np.isfinite(x_pred), x_pred, -1e6)
    in_image = (v_img >= 0) & (v_img < K.height)
    z_mid = float(np.median(le_c[front, 2][in_image])) if in_image.any() else float(le_c[front, 2].mean())
    # which side of the edge the blade lies on, in the image
    le_mid = world.blade_local_to_engine(blade, np.array([[0.0, 0.0, 0.5 * row.span_mm], [2.0, 0.0, 0.5 * row.span_mm]]))
    c2 = (le_mid - eye) @ cam_e[:3, :3]
    side = 1 if (c2[1, 0] / c2[1, 2] - c2[0, 0] / c2[0, 2]) > 0 else -1
    return _EdgePrediction(x_pred, z_mid, side)


@dataclass(frozen=True, eq=False)
class _SectionEdge:
    """The triangulated edge: :func:`edge_points`' rows (N, 5) and each point's chordwise
    ``u_mm`` and spanwise ``w_mm`` in the blade's section coordinates."""

    points: np.ndarray
    u_mm: np.ndarray
    w_mm: np.ndarray


def _edge_in_section(world: World, blade: str, pair: _StereoInput, cam_e: np.ndarray, pred: _EdgePrediction, gamma: float) -> _SectionEdge:
    """Edge extraction: the edge located and triangulated row by row, in section coordinates
    (the camera pose gives the orientation, the images the position)."""
    K, B = pair.K, pair.baseline_mm
    disparity = K.fx * B / max(pred.z_mid_mm, 1.0)
    pts = edge_points(pair.left, pair.right, K, B, pred.x_px, pred.side, disparity, gamma, right_in_left=pair.right_in_left)
    if len(pts) < 20:
        raise MeasurementError(f"only {len(pts)} image rows show the leading edge in both cameras (need 20)")
    P_e = pts[:, 1:4] @ cam_e[:3, :3].T + cam_e[:3, 3]
    unw = world.point_to_blade_local(blade, P_e)
    return _SectionEdge(pts, unw[:, 0], unw[:, 2])


@dataclass(frozen=True, eq=False)
class _EdgeProfile:
    """The edge's set-back from the undamaged edge's line, along the span.

    Attributes:
        line: (a, b) of the undamaged edge's line u = a + b w.
        on_line: per edge point, whether the robust fit kept it (the undamaged rows).
        sigma_mm: the undamaged rows' scatter about the line (1 sigma).
        threshold_mm: the set-back beyond which a row is in the notch.
        in_notch: per edge point, set back past the threshold.
        w_mm, setback_mm: the rows sorted along the span, and their set-back.
        clean: per sorted row, its whole averaging window set back past the threshold and the margin.
    """

    line: tuple[float, float]
    on_line: np.ndarray
    sigma_mm: float
    threshold_mm: float
    in_notch: np.ndarray
    w_mm: np.ndarray
    setback_mm: np.ndarray
    clean: np.ndarray

    @property
    def in_notch_sorted(self) -> np.ndarray:
        """:attr:`in_notch` in the order of :attr:`w_mm`."""
        return self.setback_mm > self.threshold_mm


def _edge_profile(edge: _SectionEdge, notch_threshold_mm: float | None, clean_margin_mm: float) -> _EdgeProfile:
    """The undamaged edge: a line u = a + b w fitted robustly (the set-back rows dropped); the
    threshold (five times its scatter, at least 0.03 mm, unless given) and the profile."""
    u, w = edge.u_mm, edge.w_mm
    keep = np.ones(len(u), dtype=bool)
    for _ in range(6):
        A = np.column_stack([np.ones(keep.sum()), w[keep]])
        coef, *_ = np.linalg.lstsq(A, u[keep], rcond=None)
        res = u - (coef[0] + coef[1] * w)
        sig = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep]))) + 1e-4
        new_keep = res < max(3.0 * sig, 0.01)
        if new_keep.sum() < 10 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    res = u - (coef[0] + coef[1] * w)
    sigma = float(np.std(res[keep])) + 1e-4
    thr = max(5.0 * sigma, 0.03) if notch_threshold_mm is None else float(notch_threshold_mm)
    w_sorted = np.argsort(w)
    prof_d = res[w_sorted]
    return _EdgeProfile(
        line=(float(coef[0]), float(coef[1])),
        on_line=keep,
        sigma_mm=sigma,
        threshold_mm=thr,
        in_notch=res > thr,
        w_mm=w[w_sorted],
        setback_mm=prof_d,
        clean=_clean_rows(prof_d > thr + clean_margin_mm),
    )


def _longest_notch_run(prof: _EdgeProfile, px_mm: float) -> tuple[float, float, float]:
    """The notch: the longest run of set-back rows along the span; (centre w mm, length mm (at
    least 4 pixels), deepest set-back mm), the fit's starting point."""
    best_run, cur, start, best = 0, 0, 0, (0, 0)
    for i, f in enumerate(prof.in_notch_sorted):
        if f:
            if cur == 0:
                start = i
            cur += 1
            if cur > best_run:
                best_run, best = cur, (start, i)
        else:
            cur = 0
    i0, i1 = best
    w = prof.w_mm
    return 0.5 * (w[i0] + w[i1]), max(w[i1] - w[i0], 4 * px_mm), float(prof.setback_mm[i0 : i1 + 1].max())


def _silhouette_u(
    world: World,
    blade: str,
    pair: _StereoInput,
    cam_e: np.ndarray,
    pred: _EdgePrediction,
    gamma: float,
    wc_mm: float,
    dark_ratio: float,
    reference: bool,
) -> float:
    """Where the pair places the undamaged edge's silhouette (u_sil, mm chordwise) at span
    ``wc_mm``: from the nominal blade imaged the same way (:func:`reference_edge_u`), else
    (``reference`` False, or no reference for these intrinsics) the section-plane replay."""
    K, B = pair.K, pair.baseline_mm
    eye = cam_e[:3, 3]
    ref = None
    if reference:
        cam_r_e = None if pair.right_pose is None else world.engine_from_base @ pair.right_pose
        disparity = K.fx * B / max(pred.z_mid_mm, 1.0)
        ref = reference_edge_u(world, blade, cam_e, K, B, pred.x_px, pred.side, disparity, gamma, cam_right_engine=cam_r_e)
    if ref is not None:
        w_r, u_r = ref
        A_r = np.column_stack([np.ones(len(w_r)), w_r])
        c_r, *_ = np.linalg.lstsq(A_r, u_r, rcond=None)
        return float(c_r[0] + c_r[1] * wc_mm)
    return _edge_bias_u(
        world,
        blade,
        (eye, eye + B * cam_e[:3, 0]),
        eye + 0.5 * B * cam_e[:3, 0],
        world.blade_local_to_engine(blade, np.array([[0.0, 0.0, wc_mm]]))[0],
        K.fx,
        dark_ratio,
    )


def _constant(value: float) -> Silhouette:
    """A silhouette offset that is the same in every row (the section-plane replay's)."""

    def f(w: np.ndarray) -> np.ndarray:
        return np.full(np.shape(w), float(value))

    return f


def _reference_silhouette(
    world: World, blade: str, pair: _StereoInput, cam_e: np.ndarray, pred: _EdgePrediction, gamma: float
) -> Silhouette | None:
    """Where the pair places the undamaged edge in each row: ``w mm -> u mm`` from the nominal
    blade imaged from the same two poses (:func:`reference_edge_u`), or None (no reference for
    these intrinsics, too few rows).

    Row by row, not a line: the silhouette's offset from the apex changes along the span with the
    viewing angle and with the meshed nose's facets (0.07 mm between two neighbouring stretches of
    the shipped blade at the demo's stand-off), and a line fitted to the real edge's undamaged rows
    (the notch left out) and one fitted to every row of the reference average that differently:
    the edge line came out 0.0055 mm off where its rows, each taken against its own reference, agree
    within 0.0005 mm."""
    K, B = pair.K, pair.baseline_mm
    cam_r_e = None if pair.right_pose is None else world.engine_from_base @ pair.right_pose
    disparity = K.fx * B / max(pred.z_mid_mm, 1.0)
    ref = reference_edge_u(world, blade, cam_e, K, B, pred.x_px, pred.side, disparity, gamma, cam_right_engine=cam_r_e)
    if ref is None:
        return None
    w_r, u_r = ref
    o = np.argsort(w_r)
    w_s, u_s = np.asarray(w_r)[o], np.asarray(u_r)[o]

    def f(w: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(w, dtype=float), w_s, u_s)

    return f


@dataclass(frozen=True, eq=False)
class _NotchFit:
    """The notch model that fitted best: its shape, the least-squares result (depth, centre w,
    length) and its cost over the ``n_rows`` fitted."""

    shape: str
    result: OptimizeResult
    cost: float
    n_rows: int


#: the models :func:`_fit_notch` fits, and the defect kind each stands for
FIT_KINDS = {"u": "notch", "v": "notch", "arc": "blend", "erosion": "erosion", "dent": "dent"}


def _fit_notch(prof: _EdgeProfile, wc0: float, L0: float, D0: float, u_sil_rows: np.ndarray) -> _NotchFit:
    """Fit each model (:data:`FIT_KINDS`) to the set-back within 1.5 lengths of the run's
    centre; the better of ``u`` and ``v``, or ``arc`` where it fits clearly better, or
    ``erosion`` or ``dent`` where one of them fits clearly better still.

    A cut (notch, blend, erosion) shows its corner where the edge is set back by more than the
    silhouette's offset and the undamaged nose elsewhere, so the set-back seen in a row is the
    model less that row's offset (``u_sil_rows``, per row of ``prof.w_mm``); a dent keeps its
    nose, so its set-back is the bend itself."""
    sel = (prof.w_mm > wc0 - 1.5 * L0) & (prof.w_mm < wc0 + 1.5 * L0)
    ws, ds, us = prof.w_mm[sel], prof.setback_mm[sel], np.asarray(u_sil_rows, dtype=float)[sel]
    u_c = float(np.interp(wc0, ws, us)) if len(ws) else 0.0
    fits = []
    for shape in FIT_KINDS:
        off = np.zeros_like(us) if shape == "dent" else us
        off_c = 0.0 if shape == "dent" else u_c

        def model(p: np.ndarray, ws: np.ndarray = ws, shape: str = shape, off: np.ndarray = off) -> np.ndarray:
            return np.maximum(p[0] * _shape_f(shape, (ws - p[1]) / (0.5 * p[2]), p[0] / max(abs(p[2]), 1e-6)) - off, 0.0)

        L_start = L0 * (1.05 if shape not in ("dent", "erosion") else 1.3)
        r = least_squares(
            lambda p, model=model: model(p) - ds,
            x0=[D0 + off_c, wc0, L_start],
            x_scale=[0.1, 0.1, 0.1],
            method="trf",
            loss="soft_l1",
            f_scale=max(3.0 * prof.sigma_mm, 0.01),
        )
        fits.append(_NotchFit(shape, r, float(np.sum(r.fun**2)), len(ds)))
    by = {f.shape: f for f in fits}
    best = min(by["u"], by["v"], key=lambda f: f.cost)
    if by["arc"].cost < 0.5 * best.cost:  # a blend's arc only when it is clearly the better fit
        best = by["arc"]
    other = min(by["erosion"], by["dent"], key=lambda f: f.cost)
    if other.cost < 0.5 * best.cost:  # erosion or a dent only when clearly the better fit
        best = other
    return best


def _fit_uncertainty_mm(fit: _NotchFit, px_mm: float, u_sil: float) -> float:
    """About 2 sigma for depth and length: twice the larger standard error of the fit's
    covariance, with a share of the silhouette correction and of the pixel footprint."""
    dof = max(1, fit.n_rows - 3)
    s2 = fit.cost / dof
    jac = fit.result.jac
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        se = np.full(3, px_mm)
    return math.hypot(2.0 * float(max(se[0], se[2])), 0.25 * u_sil) + 0.1 * px_mm
