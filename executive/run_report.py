"""The record of a repair: ``report.md`` (and ``report.html``) in the run's folder, from its journal and recording.

It is the document that goes into the engine's maintenance file: the mission, robot, world and
pack (a simulator or not, and which arm as built); what was done and when (each skill's start
and end on the mission clock, the operators' commands, faults); the results in words
(:mod:`executive.run_results`); the defect and the blend with the camera images of the
inspection and of the verification, the measured and planned profiles drawn on them; drift
and clearance against insertion; every declared limit checked; a line to sign.

Everything comes from the run's folder (:class:`executive.journal.RunFolder`), so
``onwing report runs/<dir>`` writes the same document again at any time:

- the journal: the mission's files, the pack, the tree's transitions, the events, the
  captures, the outcome and the ``results`` record ``onwing run`` writes at the end;
- the recording: the images and camera poses of each capture, the drift, clearance and
  insertion series (a run recorded with ``--no-record`` has neither figures nor plots);
- the world file named in the journal: the measured profiles are measured again from the
  recorded images with the same measurement as ``inspect`` and ``verify_blend``
  (:func:`skills.world.measure.measure_defect`), and drawn through the camera's pinhole model.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from executive.journal import RunFolder, read_journal, run_index
from executive.run_results import RunResults

__all__ = ["write_report", "ReportError", "RunRecord", "load_run"]

#: overlay colours (BGR for OpenCV): the measured edge, the planned blend
MEASURED_BGR = (60, 60, 235)
PLANNED_BGR = (40, 210, 250)
#: the zoomed crop around the edge: its half-size in pixels, its magnification
CROP_HALF_PX = 48
CROP_SCALE = 4


class ReportError(RuntimeError):
    """The folder is not a run's, or its journal cannot be read; the message says what to give."""


@dataclass
class Capture:
    """One stereo capture read back from the recording: per camera, the image (H, W) uint8, the pose (4x4) and K (3x3)."""

    tick: int
    sim_time_s: float
    images: dict[str, np.ndarray] = field(default_factory=dict)
    poses: dict[str, np.ndarray] = field(default_factory=dict)
    intrinsics: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class RunRecord:
    """What the report is made from (:func:`load_run`)."""

    folder: RunFolder
    records: list[dict[str, Any]]
    index: dict[str, Any]
    results: RunResults | None
    mission: dict[str, Any]
    start: dict[str, Any]
    reach: dict[str, Any]
    captures: list[Capture] = field(default_factory=list)
    series: dict[str, dict[int, float]] = field(default_factory=dict)


def load_run(path: str | Path) -> RunRecord:
    """The journal (and, when there is one, the recording's captures and series) of the run at ``path``.

    Raises:
        ReportError: ``path`` is not a run's folder, or its journal is missing or unreadable.
    """
    folder = RunFolder.of(path)
    if folder is None or not folder.journal.is_file():
        raise ReportError(
            f"{path} is not a run's folder with a journal (give runs/<mission>-<time>/; runs of the old flat layout, "
            "runs/<mission>-<time>.rrd, have no results to report)"
        )
    try:
        records = read_journal(folder.journal)
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"cannot read {folder.journal}: {exc}") from None

    def last(kind: str) -> dict[str, Any]:
        return next((r for r in reversed(records) if r.get("kind") == kind), {})

    res = last("results")
    rec = RunRecord(
        folder, records, run_index(records), RunResults.from_json(res) if res else None, last("mission"), last("start"), last("reach")
    )
    if folder.recording.is_file():
        ticks = {int(r["tick"]) for r in records if r.get("kind") == "image"}
        rec.captures, rec.series = _read_recording(folder.recording, ticks)
    return rec


_SERIES = ("/metrics/drift_mm", "/metrics/clearance_mm", "/metrics/insertion_mm", "/metrics/tip_error_mm")


def _read_recording(rrd: Path, ticks: set[int]) -> tuple[list[Capture], dict[str, dict[int, float]]]:
    """The captures at ``ticks`` and the metric series by tick, in one pass over the file."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a file without its footer (a killed run) reads all the same
        reader = RrdReader(rrd)
    caps: dict[int, Capture] = {}
    series: dict[str, dict[int, float]] = {e.rsplit("/", 1)[-1]: {} for e in _SERIES}
    for chunk in reader.stream():
        ent = chunk.entity_path
        if ent in _SERIES:
            rb = chunk.to_record_batch()
            if "tick" in rb.schema.names and "Scalars:scalars" in rb.schema.names:
                s = series[ent.rsplit("/", 1)[-1]]
                for t, v in zip(rb.column("tick").to_pylist(), rb.column("Scalars:scalars").to_pylist()):
                    if t is not None and v:
                        s[int(t)] = float(v[0])
        elif ent.startswith("/world/cameras/") and not chunk.is_static:
            _take_camera(chunk.to_record_batch(), ent, ticks, caps)
    return [caps[t] for t in sorted(caps)], series


def _take_camera(rb: Any, ent: str, ticks: set[int], caps: dict[int, Capture]) -> None:
    """Images, pinhole models and poses of the captures at ``ticks`` from one chunk of a camera's entities."""
    names = rb.schema.names
    if "tick" not in names:
        return
    cam = ent.split("/")[3]
    for i, t in enumerate(rb.column("tick").to_pylist()):
        if t not in ticks:
            continue
        sim = rb.column("sim_time")[i].cast("int64").as_py() if "sim_time" in names else 0  # type: ignore[union-attr]
        cap = caps.setdefault(int(t), Capture(int(t), (sim or 0) / 1e9))
        if "Image:buffer" in names and "Image:format" in names:
            fmt = rb.column("Image:format")[i].as_py()[0]
            buf = rb.column("Image:buffer")[i].as_py()[0]
            cap.images[cam] = np.frombuffer(bytes(buf), dtype=np.uint8).reshape(int(fmt["height"]), int(fmt["width"]))
        if "Pinhole:image_from_camera" in names:
            cap.intrinsics[cam] = np.asarray(rb.column("Pinhole:image_from_camera")[i].as_py()[0], dtype=float).reshape(3, 3).T
        if "Transform3D:translation" in names and "Transform3D:mat3x3" in names:
            pose = np.eye(4)
            pose[:3, :3] = np.asarray(rb.column("Transform3D:mat3x3")[i].as_py()[0], dtype=float).reshape(3, 3).T
            pose[:3, 3] = rb.column("Transform3D:translation")[i].as_py()[0]
            cap.poses[cam] = pose


# ----------------------------------------------------------------------------- the figures
def _frame(cap: Capture, cam: str) -> Any:
    """A capture's camera as the pack sent it (``skills.pack.protocol.CameraFrame``), for the measurement."""
    from skills.pack.protocol import SCHEMA, CameraFrame

    img, K = cap.images[cam], cap.intrinsics[cam]
    return CameraFrame(
        schema=SCHEMA,
        camera=cam,
        sim_time_s=cap.sim_time_s,
        width=int(img.shape[1]),
        height=int(img.shape[0]),
        pixels=img.tobytes(),
        pose=cap.poses[cam].ravel().tolist(),
        fx=float(K[0, 0]),
        fy=float(K[1, 1]),
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
    )


@dataclass
class EdgeFrame3D:
    """Where the blade's leading edge is at the defect (base frame): the edge itself, along the span, into the chord."""

    origin_mm: np.ndarray
    span_dir: np.ndarray
    chord_dir: np.ndarray
    centre_w_mm: float  # the defect's centre, mm along the span from the hub

    def points(self, u_mm: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
        """Points ``u_mm`` along the edge from the centre, ``depth_mm`` into the chord (N, 3)."""
        return self.origin_mm + np.outer(u_mm, self.span_dir) + np.outer(depth_mm, self.chord_dir)


def _measure(cap: Capture, world: Any, blade: str, left: str, right: str) -> Any:
    """The measurement of a capture (``skills.world.measure.measure_defect``), or None when it cannot be made."""
    from skills.world.measure import measure_defect

    if not all(c in cap.images and c in cap.poses and c in cap.intrinsics for c in (left, right)):
        return None
    try:
        d = measure_defect(_frame(cap, left), _frame(cap, right), world=world, blade=blade)
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return None
    return d if d.found else None


def _edge_of(d: Any) -> EdgeFrame3D:
    chord = np.asarray(d.chord_dir, dtype=float)
    chord /= np.linalg.norm(chord)
    span = np.asarray(d.span_dir, dtype=float)
    span /= np.linalg.norm(span)
    # the measured edge line is the silhouette, edge_offset_mm into the chord from the edge itself
    origin = np.asarray(d.edge_point_mm, dtype=float) - float(d.edge_offset_mm) * chord
    return EdgeFrame3D(origin, span, chord, float(d.span_position) * float(d.span_length_mm))


def _project(pts: np.ndarray, pose: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel positions (N, 2) of base-frame points through a camera (pose: base from camera, looking along +z)."""
    cam = (np.linalg.inv(pose) @ np.c_[pts, np.ones(len(pts))].T)[:3].T
    uv = (K @ cam.T).T
    return uv[:, :2] / uv[:, 2:3]


def _overlay(img: np.ndarray, lines: Sequence[tuple[np.ndarray, tuple[int, int, int]]], out: Path) -> None:
    """The image with each polyline (pixels) drawn, beside a magnified crop around them; written as a PNG."""
    import cv2

    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    shown = [pts for pts, _c in lines if len(pts)]
    centre = np.mean(np.vstack(shown), axis=0) if shown else np.array([img.shape[1] / 2, img.shape[0] / 2])
    h, w = img.shape
    cx = int(np.clip(centre[0], CROP_HALF_PX, w - CROP_HALF_PX))
    cy = int(np.clip(centre[1], CROP_HALF_PX, h - CROP_HALF_PX))
    x0, y0 = cx - CROP_HALF_PX, cy - CROP_HALF_PX
    crop = cv2.resize(
        bgr[y0 : y0 + 2 * CROP_HALF_PX, x0 : x0 + 2 * CROP_HALF_PX], None, fx=CROP_SCALE, fy=CROP_SCALE, interpolation=cv2.INTER_NEAREST
    )
    for pts, color in lines:
        if len(pts) < 2:
            continue
        full = np.round(pts * 8).astype(np.int32).reshape(-1, 1, 2)  # 3 bits of sub-pixel
        cv2.polylines(bgr, [full], False, color, 1, cv2.LINE_AA, shift=3)
        zoom = np.round((pts - [x0 - 0.5, y0 - 0.5]) * CROP_SCALE * 8 - 0.5 * 8).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(crop, [zoom], False, color, 2, cv2.LINE_AA, shift=3)
    cv2.rectangle(bgr, (x0, y0), (x0 + 2 * CROP_HALF_PX, y0 + 2 * CROP_HALF_PX), (200, 200, 200), 1)
    if crop.shape[0] != h:
        crop = cv2.resize(crop, (int(crop.shape[1] * h / crop.shape[0]), h), interpolation=cv2.INTER_NEAREST)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), np.hstack([bgr, np.full((h, 6, 3), 255, np.uint8), crop]))


def _plan_of(fields: Mapping[str, Any]) -> Any:
    """The blend plan of a ``blend``/``blend planned`` result's fields (``skills.models.blendplan.BlendPlan``)."""
    from skills.models import blendplan as bp

    return bp.BlendPlan(
        depth_mm=float(fields["depth_mm"]),
        length_mm=float(fields["length_mm"]),
        radius_mm=float(fields["radius_mm"]),
        ratio=float(fields.get("ratio") or 0.0),
        span_position=float(fields["span_position"]),
        cutter_diameter_mm=float(fields.get("cutter_diameter_mm") or 0.0),
        passes_mm=(),
    )


@dataclass
class Figure:
    """A figure of the report: its file (relative to the folder), its caption and a short name for it."""

    path: str
    caption: str
    alt: str = "figure"


def _capture_in(rec: RunRecord, node: str) -> Capture | None:
    """The capture taken while ``node`` ran (the last one, the one it measured)."""
    span = next((n for n in rec.index["nodes"] if n["path"] == node), None)
    if span is None or span.get("start_s") is None:
        return None
    t0, t1 = float(span["start_s"]), float(span["end_s"] if span.get("end_s") is not None else math.inf)
    inside = [c for c in rec.captures if t0 - 1e-6 <= c.sim_time_s <= t1 + 1e-6 and len(c.images) >= 2]
    return inside[-1] if inside else None


def _repair_figures(rec: RunRecord, results: RunResults) -> list[Figure]:
    """The inspection's and the verification's left image with the measured and the planned profile drawn."""
    by_label = {r.label: r for r in results.results}
    defect = by_label.get("defect")
    world_file = rec.mission.get("world")
    if defect is None or not world_file or not rec.captures:
        return []
    from skills.models import blendplan as bp
    from skills.world import load_world

    try:
        world = load_world(world_file)
    except Exception:  # noqa: BLE001 - the world file moved or changed since the run: no figures, the text says why
        return []
    blade = str(defect.fields.get("blade") or "")
    blend = by_label.get("blend") or by_label.get("blend planned")
    plan = _plan_of(blend.fields) if blend is not None else None
    figs: list[Figure] = []
    before_edge: EdgeFrame3D | None = None
    for label, node in (("before", defect.node), ("after", by_label["verified"].node if "verified" in by_label else "")):
        cap = _capture_in(rec, node) if node else None
        if cap is None:
            continue
        cams = sorted(cap.images)
        left, right = ("left", "right") if {"left", "right"} <= set(cams) else (cams[0], cams[1])
        m = _measure(cap, world, blade, left, right)
        edge = _edge_of(m) if m is not None else before_edge
        if label == "before":
            before_edge = edge
        lines: list[tuple[np.ndarray, tuple[int, int, int]]] = []
        pose, K = cap.poses[left], cap.intrinsics[left]
        if m is not None and edge is not None and len(m.profile_w_mm):
            u = np.asarray(m.profile_w_mm, dtype=float) - edge.centre_w_mm
            near = np.abs(u) <= 2.0 * max(float(m.length_mm), 1.0)
            lines.append((_project(edge.points(u[near], np.asarray(m.profile_depth_mm, dtype=float)[near]), pose, K), MEASURED_BGR))
        frame = before_edge or edge
        if plan is not None and frame is not None:
            u = np.linspace(-0.5 * plan.length_mm, 0.5 * plan.length_mm, 121)
            lines.append((_project(frame.points(u, bp.arc_depth_mm(plan, u)), pose, K), PLANNED_BGR))
        name = f"figures/{label}_{left}.png"
        _overlay(cap.images[left], lines, rec.folder.path / name)
        what = "the inspection" if label == "before" else "the verification"
        measured = f"measured {m.depth_mm:.3f} mm deep, {m.length_mm:.3f} mm long" if m is not None else "not measured again"
        figs.append(
            Figure(
                name,
                f"{what} at {cap.sim_time_s:.1f} s, {left} camera ({measured}); red: the measured edge, "
                f"yellow: the planned blend, both drawn through the camera model on the blade's edge line (the "
                f"silhouette the camera sees lies a pixel or two beside it); right: the edge magnified {CROP_SCALE}x",
                f"{label}: {what}",
            )
        )
    return figs


def _navigation_figure(rec: RunRecord, results: RunResults) -> Figure | None:
    """Drift and clearance against insertion (the plot ``figures/navigation.png``), the limits dashed."""
    ins = rec.series.get("insertion_mm", {})
    drift = rec.series.get("drift_mm", {})
    clear = rec.series.get("clearance_mm", {})
    if not ins or not (drift or clear):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limits = {(c.field, c.label): c.limit for c in results.limits if c.label == "navigation"}
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 5.2), sharex=True, dpi=110)
    for ax, data, name, unit_label, lim in (
        (axes[0], drift, "drift", "drift from the path (mm)", limits.get(("max_drift_mm", "navigation"))),
        (axes[1], clear, "clearance", "clearance to the engine (mm)", limits.get(("min_clearance_mm", "navigation"))),
    ):
        # a navigating skill reports once a step: each value where it first came (not repeated along the feed)
        ticks = [t for t in sorted(data) if t in ins]
        ticks = [t for i, t in enumerate(ticks) if i == 0 or data[t] != data[ticks[i - 1]]]
        if ticks:
            ax.plot([ins[t] for t in ticks], [data[t] for t in ticks], lw=1.0, marker=".", ms=2, label=name)
        if lim is not None:
            ax.axhline(lim, color="tab:red", ls="--", lw=1.0, label=f"limit {lim:g} mm")
        ax.set_ylabel(unit_label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[1].set_xlabel("insertion (drum feed, mm)")
    fig.tight_layout()
    out = rec.folder.path / "figures" / "navigation.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return Figure(
        "figures/navigation.png",
        "drift from the planned path and clearance to the engine against insertion, while navigating",
        "navigation",
    )


# ----------------------------------------------------------------------------- the document
Block = tuple[str, Any]


def _utc(wall: float | None) -> str:
    if not isinstance(wall, int | float):
        return "?"
    return dt.datetime.fromtimestamp(float(wall), tz=dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _rel(p: str | None) -> str:
    if not p:
        return "none"
    try:
        return str(Path(p).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def _pack_text(rec: RunRecord) -> str:
    m = rec.mission
    if m.get("embedded"):
        built = None if m.get("as_built") is None else str(m["as_built"])
        if built in (None, "nominal"):
            arm = "nominal (the robot file's arm)"
        elif built == "physics":
            arm = "the robot file's with the simulator's physics (`--as-built physics`)"
        elif built.isdigit():
            arm = f"as built, drawn with seed {built} (`--as-built {built}`)"
        else:
            arm = f"as built, read from `{_rel(built)}`"
        return f"simulated (hw_sim, started by onwing run), arm {arm}"
    return f"connected through the router at {m.get('connect', '?')} (not started by this run: a real or separate pack)"


def _when_rows(rec: RunRecord) -> list[list[str]]:
    """What was done, and when: each leaf that ran, then the operators' commands and the faults."""
    paths = [n["path"] for n in rec.index["nodes"]]
    leaves = [n for n in rec.index["nodes"] if not any(p.startswith(n["path"] + "/") for p in paths)]
    rows = []
    for n in sorted(leaves, key=lambda n: (n["start_s"] is None, n["start_s"] or 0.0)):
        t0, t1 = n.get("start_s"), n.get("end_s")
        took = f"{t1 - t0:.1f} s" if t0 is not None and t1 is not None else ""
        rows.append(
            [
                n["path"].rsplit("/", 1)[-1],
                f"`{n['path']}`",
                "" if t0 is None else f"{t0:.1f} s",
                "" if t1 is None else f"{t1:.1f} s",
                took,
                str(n["status"]),
            ]
        )
    return rows


def _events(records: Iterable[Mapping[str, Any]]) -> list[str]:
    out = []
    for r in records:
        kind, t = r.get("kind"), float(r.get("sim_time_s") or 0.0)
        if kind == "event" and str(r.get("level", "")).lower() != "debug":
            out.append(f"{t:8.1f} s  {str(r.get('level', '')).upper():5}  {r.get('text')}")
        elif kind == "operator":
            extra = "".join(f", {k} {v}" for k, v in r.items() if k in ("yaw_deg", "pitch_deg"))
            out.append(f"{t:8.1f} s  OPER   {r.get('command')} by {r.get('operator') or '?'}{extra}")
        elif kind in ("safety", "failure"):
            out.append(f"{t:8.1f} s  {kind.upper():5}  {r.get('node', '')} {r.get('reason')}".replace("  None", ""))
    return out


def _document(rec: RunRecord, figures: Mapping[str, list[Figure]]) -> list[Block]:
    """The report as blocks (heading, paragraph, table, list, code, figure), rendered to Markdown and HTML."""
    idx, m, start = rec.index, rec.mission, rec.start
    name = idx.get("mission") or start.get("mission") or rec.folder.path.name
    outcome = str(idx.get("outcome") or "no outcome (the run was cut short)").upper()
    reason = f": {idx['reason']}" if idx.get("reason") else ""
    t0, t1 = idx.get("sim_time_s") or [None, None]
    walls = [r.get("wall_time") for r in rec.records if isinstance(r.get("wall_time"), int | float)]
    files = [p.name for p in (rec.folder.recording, rec.folder.journal, rec.folder.pack_log, rec.folder.reach) if p.is_file()]
    if rec.folder.recording.is_file():
        files[0] = f"{files[0]} ({rec.folder.recording.stat().st_size / 1e6:.1f} MB, {m.get('record') or 'full'})"
    blocks: list[Block] = [
        ("h1", f"Repair record: {name}"),
        (
            "table",
            (
                ["", ""],
                [
                    ["mission", f"{name} (`{_rel(m.get('file'))}`)"],
                    ["robot", f"{start.get('robot_id') or '?'} (`{_rel(m.get('robot'))}`)"],
                    ["world", f"`{_rel(m.get('world'))}`"],
                    ["pack", _pack_text(rec)],
                    ["clock", f"{start.get('clock', '?')}, {start.get('tick_hz', '?')} Hz"],
                    ["when", f"{_utc(walls[0] if walls else None)} to {_utc(walls[-1] if walls else None)}"],
                    ["mission time", "?" if t1 is None else f"{(t1 or 0.0) - (t0 or 0.0):.1f} s, {idx.get('ticks', 0)} ticks"],
                    ["outcome", f"**{outcome}**{reason}"],
                    ["reached at", f"{rec.reach.get('endpoint', '?')}, robot {rec.reach.get('robot_id', '?')}"],
                    ["record", ", ".join(files)],
                ],
            ),
        ),
    ]
    res = rec.results
    blocks.append(("h2", "Results"))
    if res is None:
        blocks.append(("p", "The journal holds no results record (the run ended before writing it)."))
    else:
        items = [f"**{r.label}**: {r.text}" for r in res.results]
        if res.values:
            items.append("**values set by the mission**: " + ", ".join(f"`{k}` = {v}" for k, v in res.values.items()))
        blocks.append(("list", items or ["no skill of this mission declares results"]))
        blocks.append(("h2", "Limits"))
        if res.limits:
            rows = [
                [
                    c.what,
                    f"`{c.node.rsplit('/', 1)[-1]}.{c.field}`",
                    "n/a" if c.value is None else f"{c.value:.4g}",
                    f"{c.op} {c.limit:.4g} (`{c.param}`)",
                    {True: "pass", False: "**FAIL**", None: "not measured"}[c.ok],
                ]
                for c in res.limits
            ]
            blocks.append(("table", (["check", "result", "value", "limit", ""], rows)))
            verdict = "All limits met." if res.limits_met else "**Limits not met**: see the rows marked FAIL."
            blocks.append(("p", verdict))
        else:
            blocks.append(("p", "No limit was declared by the skills that ran."))
    blocks.append(("h2", "What was done, and when"))
    blocks.append(("table", (["skill", "node", "from", "to", "took", "status"], _when_rows(rec))))
    ev = _events(rec.records)
    if ev:
        blocks.append(("p", "The log (mission time, level, text):"))
        blocks.append(("code", "\n".join(ev)))
    if figures.get("repair"):
        blocks.append(("h2", "The defect and the blend"))
        blocks += [("figure", f) for f in figures["repair"]]
    elif rec.captures:
        blocks.append(("p", "The camera images could not be measured again (the world file is not where the journal says)."))
    if figures.get("navigation"):
        blocks.append(("h2", "Navigation"))
        blocks += [("figure", f) for f in figures["navigation"]]
    if not rec.folder.recording.is_file():
        blocks.append(("p", "No recording (the run was made with `--no-record`): no images or plots."))
    blocks.append(("h2", "Sign-off"))
    blocks.append(
        (
            "p",
            "Repair inspected and accepted for return to service: "
            "name ______________________  licence ____________  signature ______________  date ____________",
        )
    )
    blocks.append(("p", f"_Written by `onwing report {rec.folder.path}` from the run's journal and recording._"))
    return blocks


def _markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for kind, body in blocks:
        if kind == "h1":
            out += [f"# {body}", ""]
        elif kind == "h2":
            out += [f"## {body}", ""]
        elif kind == "p":
            out += [str(body), ""]
        elif kind == "list":
            out += [f"- {x}" for x in body] + [""]
        elif kind == "code":
            out += ["```", str(body), "```", ""]
        elif kind == "table":
            head, rows = body
            out.append("| " + " | ".join(head) + " |")
            out.append("|" + "---|" * len(head))
            out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
            out.append("")
        elif kind == "figure":
            out += [f"![{body.alt}]({body.path})", "", f"_{body.caption}_", ""]
    return "\n".join(out)


def _inline(text: str) -> str:
    """Markdown's ``**bold**``, ``_italic_`` and ```code``` as HTML (the only inline marks the report uses)."""
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return re.sub(r"(?<![\w/])_(.+?)_(?![\w/])", r"<i>\1</i>", t)


def _html(blocks: Sequence[Block], folder: Path) -> str:
    out = [
        "<!doctype html><html><head><meta charset='utf-8'><title>repair record</title><style>"
        "body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:left}"
        "pre{background:#f4f4f4;padding:.5em;overflow-x:auto}img{max-width:100%}</style></head><body>"
    ]
    for kind, body in blocks:
        if kind in ("h1", "h2"):
            out.append(f"<{kind}>{_inline(str(body))}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{_inline(str(body))}</p>")
        elif kind == "list":
            out.append("<ul>" + "".join(f"<li>{_inline(x)}</li>" for x in body) + "</ul>")
        elif kind == "code":
            out.append(f"<pre>{html.escape(str(body))}</pre>")
        elif kind == "table":
            head, rows = body
            out.append("<table><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in head) + "</tr>")
            out += ["<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>" for row in rows]
            out.append("</table>")
        elif kind == "figure":
            data = base64.b64encode((folder / body.path).read_bytes()).decode()
            out.append(f"<figure><img src='data:image/png;base64,{data}'><figcaption>{_inline(body.caption)}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out)


def write_report(path: str | Path) -> Path:
    """Write ``report.md``, ``report.html`` and ``figures/`` in the run's folder at ``path``; returns the Markdown's path.

    Raises:
        ReportError: ``path`` is not a run's folder with a readable journal.
    """
    rec = load_run(path)
    figures: dict[str, list[Figure]] = {}
    if rec.results is not None:
        figures["repair"] = _repair_figures(rec, rec.results)
        nav = _navigation_figure(rec, rec.results)
        figures["navigation"] = [nav] if nav is not None else []
    blocks = _document(rec, figures)
    rec.folder.report.write_text(_markdown(blocks), encoding="utf-8")
    rec.folder.report_html.write_text(_html(blocks, rec.folder.path), encoding="utf-8")
    return rec.folder.report
