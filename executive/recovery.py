"""Recovery after a crash: the retract plan from a run's journal, and the drift check on the way out.

The journal (:mod:`executive.journal`) holds every setpoint the executive sent (spools and drum
feed, accepted or not). The way out is the way in, backwards: from the last accepted setpoint,
walking back, every setpoint whose feed is at or below the lowest feed seen so far (so a part
of the run that went deeper and came back is skipped, and spool-only motion at one feed, such
as machining, is undone in reverse). The path the tip took in is rebuilt from the same
setpoints (inverse cable map and forward kinematics, :mod:`skills.models.cables`,
:mod:`skills.models.kinematics`); during the retraction the measured shape's drift from that path is
bounded exactly as tip-following bounds it on the way in (:func:`skills.solvers.tip_follower.drift_mm`):
:class:`DriftGuard` is that bound, the guard ``onwing recover`` gives the ``replay_setpoints``
skill (:mod:`skills.behaviours.replay_setpoints`) that sends the retract order.

Pure functions (no I/O, no Zenoh) but :func:`load_journal`, which reads the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skills.models.insertion import ShapeEstimate, SpoolShapeEstimator
from skills.pack.protocol import Telemetry

if TYPE_CHECKING:
    from skills.models.arm import Arm

__all__ = [
    "JournalError",
    "Setpoint",
    "JournalPlan",
    "load_journal",
    "plan_from_records",
    "retract_order",
    "exposed_body_mm",
    "tip_path_mm",
    "drift_from_path_mm",
    "DriftGuard",
    "describe_record",
    "compact_records",
]


class JournalError(ValueError):
    """The journal is missing, unreadable or not an onwing journal (the message says which and what to do)."""


@dataclass(frozen=True)
class Setpoint:
    """One accepted setpoint of the run: its tick, the 24 spool positions (mm) and the drum feed (mm)."""

    tick: int
    spools_mm: tuple[float, ...]
    feed_mm: float


@dataclass
class JournalPlan:
    """What recovery needs from a journal."""

    info: dict[str, Any] = field(default_factory=dict)
    setpoints: list[Setpoint] = field(default_factory=list)
    last_records: list[dict[str, Any]] = field(default_factory=list)
    n_records: int = 0
    torn_lines: int = 0


def load_journal(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """(records, number of unreadable lines) of a journal file.

    Raises:
        JournalError: the file cannot be read, is not text, or holds no onwing journal record.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise JournalError(
            f"cannot read the journal {p}: {exc.strerror or exc} (runs keep it as runs/<mission>-<time>/journal.jsonl)"
        ) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JournalError(f"{p} is not a journal: byte {exc.start} is not UTF-8 text (give the run's .jsonl file)") from None
    records: list[dict[str, Any]] = []
    bad = 0
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(r, dict) and isinstance(r.get("kind"), str):
            records.append(r)
        else:
            bad += 1
    if not any(r["kind"] in ("mission", "start") for r in records):
        raise JournalError(
            f"{p} is not an onwing run journal: no 'mission' or 'start' record among {len(records)} readable lines "
            f"({bad} unreadable) (give the .jsonl file that onwing run wrote beside its recording)"
        )
    return records, bad


def plan_from_records(records: list[dict[str, Any]], torn_lines: int = 0, last_n: int = 8) -> JournalPlan:
    """The run's info (endpoint, robot id, clock, tick rate, outcome) and its accepted setpoints, in the order sent."""
    plan = JournalPlan(info={"tick_hz": 50.0}, n_records=len(records), torn_lines=torn_lines)
    nodes: dict[str, str] = {}
    for r in records:
        k = r.get("kind")
        if k == "tree" and isinstance(r.get("changes"), dict):
            nodes.update({str(p): str(v) for p, v in r["changes"].items()})
        elif k == "mission":
            plan.info["connect"] = r.get("connect")
            plan.info["file"] = r.get("file")
        elif k == "start":
            hz = r.get("tick_hz")
            plan.info.update(robot_id=r.get("robot_id"), clock=r.get("clock"), mission=r.get("mission"))
            if isinstance(hz, int | float) and np.isfinite(hz) and hz > 0:
                plan.info["tick_hz"] = float(hz)
        elif k == "outcome":
            plan.info["outcome"] = r.get("outcome")
            plan.info["reason"] = r.get("reason")
        elif k == "cmd" and r.get("command") == "setpoint" and r.get("ok"):
            sp, feed = r.get("spools_mm"), r.get("drum_feed_mm")
            if (
                isinstance(sp, list)
                and len(sp) == 24
                and all(isinstance(x, int | float) and np.isfinite(x) for x in sp)
                and isinstance(feed, int | float)
                and np.isfinite(feed)
            ):
                plan.setpoints.append(Setpoint(int(r.get("tick") or 0), tuple(float(x) for x in sp), float(feed)))
    running = [p for p, v in nodes.items() if v == "RUNNING"]
    plan.info["active"] = max(running, key=lambda p: p.count("/")) if running else ""
    plan.last_records = compact_records(records[-400:])[-last_n:]
    return plan


def compact_records(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Records with each run of consecutive setpoints (and of scalars) folded into one record
    (``kind`` ``setpoints``: ``first_tick``, ``n``, ``feed_from_mm``, ``feed_to_mm``)."""
    out: list[dict[str, Any]] = []
    for r in records:
        k = r.get("kind")
        if k == "scalar":
            continue
        if k == "cmd" and r.get("command") == "setpoint" and r.get("ok"):
            prev = out[-1] if out else None
            if prev is not None and prev.get("kind") == "setpoints":
                prev.update(n=prev["n"] + 1, tick=r.get("tick"), sim_time_s=r.get("sim_time_s"), feed_to_mm=r.get("drum_feed_mm"))
                continue
            out.append(
                {
                    "kind": "setpoints",
                    "tick": r.get("tick"),
                    "sim_time_s": r.get("sim_time_s"),
                    "first_tick": r.get("tick"),
                    "n": 1,
                    "feed_from_mm": r.get("drum_feed_mm"),
                    "feed_to_mm": r.get("drum_feed_mm"),
                }
            )
            continue
        out.append(r)
    return out


def retract_order(setpoints: list[Setpoint], measured_feed_mm: float | None = None, tol_mm: float = 0.01) -> list[Setpoint]:
    """The setpoints to send, in order, to leave along the way in.

    From the last setpoint backwards, each one whose feed is at or below the lowest seen so far
    (within ``tol_mm``); with ``measured_feed_mm`` the ones deeper than the arm is (by 0.5 mm)
    are skipped at the start. The last one is the first of the run (normally feed 0).
    """
    out: list[Setpoint] = []
    low = np.inf
    for sp in reversed(setpoints):
        if sp.feed_mm <= low + tol_mm:
            out.append(sp)
            low = min(low, sp.feed_mm)
    if measured_feed_mm is not None:
        k = next((i for i, sp in enumerate(out) if sp.feed_mm <= measured_feed_mm + 0.5), len(out) - 1)
        out = out[k:]
    return out


def exposed_body_mm(estimate: ShapeEstimate) -> np.ndarray:
    """The part of an estimated backbone out of the guide (N, 3) mm, base frame (at least its last two points)."""
    out = estimate.backbone_mm[estimate.exposed]
    return out if len(out) >= 2 else estimate.backbone_mm[-2:]


def tip_path_mm(arm: Arm, setpoints: list[Setpoint], step_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(feeds (M,), tip points (M, 3)) of the way in, from the setpoints in the order sent, one point per ``step_mm`` of feed."""
    feeds: list[float] = []
    pts: list[np.ndarray] = []
    estimator = SpoolShapeEstimator(arm)
    last = -np.inf
    for sp in sorted(setpoints, key=lambda s: s.feed_mm):
        if sp.feed_mm < last + step_mm and feeds:
            continue
        est = estimator.estimate(np.asarray(sp.spools_mm, dtype=float), sp.feed_mm)
        feeds.append(sp.feed_mm)
        pts.append(est.backbone_mm[-1])
        last = sp.feed_mm
    return np.asarray(feeds), np.asarray(pts).reshape(-1, 3)


def drift_from_path_mm(path_feeds: np.ndarray, path_pts: np.ndarray, backbone_mm: np.ndarray, feed_mm: float) -> float:
    """Drift of the measured body (the part out of the guide) from the way-in tip path up to the present feed, mm."""
    from skills.solvers.tip_follower import drift_mm

    sel = path_pts[path_feeds <= feed_mm + 1e-6]
    if len(sel) == 0:
        return 0.0
    return float(drift_mm(np.vstack([np.zeros((1, 3)), sel]), backbone_mm)[0])


class DriftGuard:
    """The measured body's drift from the way-in path, held within ``limit_mm`` (a
    :class:`skills.behaviours.replay_setpoints.ReplayGuard`: ``onwing recover``'s guard).

    Args:
        arm: the robot.
        setpoints: the run's accepted setpoints in the order sent (the way in).
        limit_mm: the largest drift allowed, mm.
    """

    metric = "drift_mm"

    def __init__(self, arm: Arm, setpoints: list[Setpoint], limit_mm: float) -> None:
        self.limit_mm = float(limit_mm)
        self.path_feeds_mm, self.path_tip_mm = tip_path_mm(arm, setpoints)
        self._estimator = SpoolShapeEstimator(arm)
        #: the largest drift checked so far, mm (-inf before the first check)
        self.max_mm = -np.inf

    def estimate(self, telemetry: Telemetry) -> ShapeEstimate:
        """The arm's shape from the measured spools and feed."""
        return self._estimator.estimate(np.asarray(telemetry.spool_pos_mm, dtype=float), telemetry.drum_feed_mm)

    def check(self, telemetry: Telemetry) -> tuple[float, str]:
        """(drift of the measured body from the way-in path, mm; the reason to stop when over the limit, or "")."""
        d = drift_from_path_mm(self.path_feeds_mm, self.path_tip_mm, exposed_body_mm(self.estimate(telemetry)), telemetry.drum_feed_mm)
        self.max_mm = max(self.max_mm, d)
        if d > self.limit_mm:
            return (
                d,
                f"the body drifted {d:.1f} mm from the way-in path at feed {telemetry.drum_feed_mm:.1f} mm (limit {self.limit_mm:g} mm)",
            )
        return d, ""

    def __repr__(self) -> str:
        return f"DriftGuard(limit {self.limit_mm:g} mm, way in {len(self.path_feeds_mm)} points)"


def describe_record(r: dict[str, Any]) -> str:
    """One short line for a journal record (the situation screen's last steps)."""
    k = r.get("kind", "?")
    head = f"tick {r.get('tick', '?'):>6} t {float(r.get('sim_time_s') or 0.0):8.3f} s  {k:<10}"
    if k == "cmd":
        extra = f"{r.get('command')} {'ok' if r.get('ok') else 'refused: ' + str(r.get('error', ''))[:60]}"
        if r.get("command") == "setpoint" and isinstance(r.get("drum_feed_mm"), int | float):
            extra += f" feed {r['drum_feed_mm']:.1f} mm"
    elif k == "setpoints":
        try:
            extra = (
                f"{r['n']} setpoints from tick {r['first_tick']}, feed {float(r['feed_from_mm']):.1f} -> {float(r['feed_to_mm']):.1f} mm"
            )
        except (KeyError, TypeError, ValueError):
            extra = f"{r.get('n')} setpoints"
    elif k == "tree":
        ch = r.get("changes") or {}
        extra = ", ".join(f"{p.rsplit('/', 1)[-1]}={s}" for p, s in list(ch.items())[:4])
    elif k in ("safety", "outcome", "failure", "event", "warning", "error"):
        extra = str(r.get("reason") or r.get("text") or r.get("outcome") or "")[:100]
    elif k == "telemetry":
        extra = f"{r.get('state')} feed {float(r.get('drum_feed_mm') or 0.0):.1f} mm"
    else:
        extra = ""
    return f"{head} {extra}".rstrip()
