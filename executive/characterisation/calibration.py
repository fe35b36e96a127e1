"""``onwing calibrate``'s identification moves: poses across the workspace, at several feeds and payloads.

The plan (:func:`calibration_plan`) is a list of runs, one per payload (mounted as ``onwing
characterise`` mounts its loads, by a :class:`~executive.characterisation.procedures.LoadFixture`:
the embedded simulator restarts fully fed with the load, an operator mounts it on a real pack).
Each run visits feeds from the full feed inward, and at each a list of poses:

- **sweeps** (full feed, unloaded): every section alone, each axis, at ± its stage's limit and
  half of it: each section's gain and its coupling into the others;
- **random** poses (full feed): the whole arm bent a little, or the distal stage a lot;
- **feeds** at the ends of sections (the arm fed so that a section's base is just out of the
  guide, never a section across the exit): the straight arm and random poses of the sections
  out; the coil's and the guide's bend reach the free sections through their cables, the exit's
  offset and angle show without the base sections' bends;
- **payloads**: the paper's Table IV pose and random poses with 100 g and 50 g at the TCP.

Every pose is approached twice, from below and from above on every spool (``approach_mm`` on the
tip's spools, less on a shorter cable's in proportion to its length: its friction band is as
much shorter, and a short cable is stiff), and the two tracked TCPs are averaged: cable friction leaves the arm on either side of its
frictionless shape depending on the way its spools came (a hysteresis of about a millimetre at
the TCP), and the average is the middle of that band, the shape ISO 9283's mean pose measures.
The difference of the two is kept (the hysteresis, reported). Between feeds the drum moves in a
ramp with the arm straight (its coil compensated all along), always inward after the start, so
the gear's backlash lags the same way at every partial feed.

Units: mm, rad, g.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from executive.characterisation.identification import Measurement
from executive.characterisation.procedures import CharacterisationError, LoadFixture, Mover, Tracker, measure_tip
from skills.models import cables, insertion
from skills.models.arm import Arm
from skills.models.kinematics import q_from_bend
from skills.pack.link import LinkError

__all__ = [
    "Stage",
    "Run",
    "plan_size",
    "calibration_plan",
    "CalibrationData",
    "run_calibration",
    "approach_offsets_mm",
    "save_measurements",
    "load_measurements",
    "STAGE_LIMIT_DEG",
]

#: each stage's largest bend in the plan, per section axis, deg (well inside the joints' and the cables' limits)
STAGE_LIMIT_DEG = {"base": 6.0, "middle": 14.0, "tip": 22.0}
#: how far beyond a section's base the arm is fed at a partial feed, mm (clear of the guide's exit)
FEED_MARGIN_MM = 1.0
#: the share of the drum's top speed the feed moves use (the spools follow the coil's compensation as it moves)
FEED_SPEED_SHARE = 0.8


@dataclass(frozen=True)
class Stage:
    """Poses at one feed: the arm's feed (mm out of the guide), the configurations, their labels."""

    feed_mm: float
    poses: tuple[np.ndarray, ...]
    label: str


@dataclass(frozen=True)
class Run:
    """One mounted payload (g) and its stages, in order (feeds from full inward)."""

    payload_g: float
    stages: tuple[Stage, ...]


def _limits_rad(arm: Arm) -> np.ndarray:
    lim = []
    for s in arm.sections:
        deg = STAGE_LIMIT_DEG.get(s.stage, 6.0)
        if s.stage == "middle" and s.outer_diameter_mm > 21.0:
            deg = 10.0  # the thicker middle sections, nearer the base
        lim.append(math.radians(min(deg, 0.5 * math.degrees(s.joint_limit_rad))))
    return np.array(lim)


def _random_poses(arm: Arm, free: np.ndarray, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` poses of the free sections: alternately the whole free arm a little, its distal three a lot."""
    lim = _limits_rad(arm)
    idx = np.flatnonzero(free)
    out = []
    for i in range(count):
        q = arm.zero_q()
        if i % 2 == 0:
            q[idx] = rng.uniform(-1.0, 1.0, (len(idx), 2)) * 0.6 * lim[idx][:, None]
        else:
            sel = idx[-3:]
            q[sel] = rng.uniform(-1.0, 1.0, (len(sel), 2)) * lim[sel][:, None]
        out.append(q)
    return out


def _sweeps(arm: Arm, amplitudes: tuple[float, ...]) -> list[np.ndarray]:
    lim = _limits_rad(arm)
    out = []
    for k in range(arm.n_sections):
        for axis in (0, 1):
            for a in amplitudes:
                q = arm.zero_q()
                q[k, axis] = a * lim[k]
                out.append(q)
    return out


def _table_iv(arm: Arm) -> np.ndarray:
    q = arm.zero_q()
    for sec, beta, gamma in ((2, 30.0, 90.0), (5, 45.0, 210.0), (9, 70.0, 90.0)):
        if sec <= arm.n_sections:
            q[sec - 1] = q_from_bend(math.radians(beta), math.radians(gamma))
    return q


def partial_feeds(arm: Arm) -> list[float]:
    """The plan's partial feeds: the arm fed just past the bases of sections 4, 6, 8 and 10 (1-based)."""
    starts = np.asarray(arm.section_starts_mm)
    picks = [k for k in (3, 5, 7, 9) if k < arm.n_sections]
    return [float(arm.total_length_mm - starts[k] + FEED_MARGIN_MM) for k in picks]


def calibration_plan(arm: Arm, *, quick: bool = False, seed: int = 0) -> list[Run]:
    """The identification moves (module docstring); ``quick``: full feed and unloaded only, fewer poses.

    The random poses are drawn from ``seed`` (the same plan for the same seed).
    """
    rng = np.random.default_rng([int(seed), 0xCA1])
    full = float(arm.total_length_mm)
    all_free = np.ones(arm.n_sections, dtype=bool)
    if quick:
        return [
            Run(
                0.0,
                (
                    Stage(full, tuple(_sweeps(arm, (1.0, -1.0))), "sweep"),
                    Stage(full, tuple(_random_poses(arm, all_free, 8, rng)), "random"),
                ),
            )
        ]
    stages = [
        Stage(full, tuple(_sweeps(arm, (1.0, -1.0, 0.5, -0.5))), "sweep"),
        Stage(full, tuple(_random_poses(arm, all_free, 60, rng)), "random"),
    ]
    for f in partial_feeds(arm):
        free = ~insertion.unfed_sections(arm, f)
        stages.append(Stage(f, (arm.zero_q(), *_random_poses(arm, free, 16, rng)), f"feed {f:.0f}"))
    runs = [Run(0.0, tuple(stages))]
    for load, count in ((100.0, 12), (50.0, 6)):
        runs.append(Run(load, (Stage(full, (_table_iv(arm), *_random_poses(arm, all_free, count, rng)), f"payload {load:g} g"),)))
    return runs


def plan_size(runs: list[Run]) -> int:
    """The number of poses in a plan."""
    return sum(len(s.poses) for r in runs for s in r.stages)


@dataclass
class CalibrationData:
    """What the moves measured (kept when they stop early).

    Attributes:
        measurements: the tracked poses, in order.
        hysteresis_mm: per measurement, the TCP approached from above minus from below (3,).
        error: why the moves stopped early ("" when they finished).
        sim_time_s: the pack's time at the end (lockstep: the moves' own duration).
    """

    measurements: list[Measurement] = field(default_factory=list)
    hysteresis_mm: list[list[float]] = field(default_factory=list)
    error: str = ""
    sim_time_s: float = 0.0


def _move_feed(mover: Mover, arm: Arm, start_mm: float, end_mm: float) -> None:
    """The drum from one feed to another, the arm straight: a ramp at a share of the drum's speed,
    the spools commanded the coil's compensation at the ramp's feed every step (the coiled base
    cables are stiff: spools that ran ahead of the drum would overload them), then a settled move."""
    if abs(end_mm - start_mm) < 1e-9:
        return
    step = FEED_SPEED_SHARE * arm.drum.feed_speed_mm_s * mover.dt_s
    n = max(1, math.ceil(abs(end_mm - start_mm) / step))
    zero = arm.zero_q()
    for f in np.linspace(start_mm, end_mm, n + 1)[1:]:
        mover.step_towards(insertion.spools_for(arm, zero, float(f)), float(f))
    mover.move(zero, float(end_mm))


def approach_offsets_mm(arm: Arm, approach_mm: float) -> np.ndarray:
    """Each spool's approach offset (2n,) mm: ``approach_mm`` times its cables' length over the arm's."""
    lengths = np.asarray(cables.straight_lengths_mm(arm)).reshape(-1, 2)[:, 0]
    return float(approach_mm) * lengths / float(arm.total_length_mm)


def run_calibration(
    arm: Arm,
    runs: list[Run],
    mover_of: Callable[[], Mover],
    tracker_of: Callable[[], Tracker],
    fixture: LoadFixture,
    *,
    approach_mm: float = 0.5,
    samples: int = 5,
    data: CalibrationData | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> CalibrationData:
    """Carry out the plan: for each run mount its payload (a fresh, fully fed pack on the
    simulator), then visit its stages; each pose approached from below and from above on every
    spool, the TCP tracked (``samples`` samples) after each, the two averaged. Data gathered
    before a failure are kept (``data.error`` says why it stopped).

    Args:
        arm: the robot file the pack is driven with (the poses' spools come from its model).
        runs: the plan (:func:`calibration_plan`).
        mover_of: the mover of the pack as (re)mounted.
        tracker_of: the tip tracker as (re)mounted.
        fixture: mounts each run's payload.
        approach_mm: each pose is approached from this much below and above on the tip's spools,
            less on the others (:func:`approach_offsets_mm`), mm.
        samples: tracker samples averaged per approach.
        data: filled as it goes (a fresh one if None).
        progress: called with (poses done, poses in the plan, the stage's label).
    """
    out = data or CalibrationData()
    total = plan_size(runs)
    offsets = approach_offsets_mm(arm, approach_mm)
    done = 0
    full = float(arm.total_length_mm)
    try:
        for run in runs:
            fixture.mount(run.payload_g)
            mover = mover_of()
            feed = full
            inward = False
            for stage in run.stages:
                if stage.feed_mm < feed - 1e-9:
                    _move_feed(mover, arm, feed, stage.feed_mm)
                    inward = True
                elif stage.feed_mm > feed + 1e-9:
                    _move_feed(mover, arm, feed, stage.feed_mm)
                    inward = False
                feed = stage.feed_mm
                for q in stage.poses:
                    spools = insertion.spools_for(arm, q, feed)
                    tips = []
                    for side in (-1.0, 1.0):
                        mover.move_spools(spools + side * offsets, feed)
                        mover.move_spools(spools, feed)
                        tips.append(measure_tip(tracker_of(), mover, samples=samples))
                    tel = mover.last_telemetry
                    if tel is None:
                        raise CharacterisationError("no telemetry from the pack")
                    out.measurements.append(
                        Measurement(
                            encoder_mm=np.asarray(tel.spool_pos_mm, dtype=float),
                            drum_mm=float(tel.drum_feed_mm),
                            payload_g=float(run.payload_g),
                            fed_inward=inward,
                            tcp_mm=0.5 * (tips[0] + tips[1]),
                            q_rad=np.asarray(q, dtype=float),
                            feed_mm=float(feed),
                            label=stage.label,
                        )
                    )
                    out.hysteresis_mm.append([float(v) for v in tips[1] - tips[0]])
                    out.sim_time_s = mover.sim_time_s
                    done += 1
                    if progress is not None:
                        progress(done, total, stage.label)
    except (CharacterisationError, LinkError) as exc:
        out.error = str(exc)
    return out


def save_measurements(path: Path, data: CalibrationData, setup: dict[str, object]) -> None:
    """Write the measurements (and how they were taken) as JSON, to fit again without moving the arm."""
    rows = [
        {
            "encoder_mm": [float(v) for v in m.encoder_mm],
            "drum_mm": m.drum_mm,
            "payload_g": m.payload_g,
            "fed_inward": m.fed_inward,
            "tcp_mm": [float(v) for v in m.tcp_mm],
            "q_rad": [[float(a), float(b)] for a, b in np.asarray(m.q_rad).reshape(-1, 2)],
            "feed_mm": m.feed_mm,
            "label": m.label,
            "hysteresis_mm": h,
        }
        for m, h in zip(data.measurements, data.hysteresis_mm, strict=True)
    ]
    Path(path).write_text(json.dumps({"format": 1, "setup": setup, "error": data.error, "measurements": rows}, indent=0), encoding="utf-8")


def load_measurements(path: Path, arm: Arm) -> CalibrationData:
    """Read measurements written by :func:`save_measurements`.

    Raises:
        ValueError: not such a file, or made for a robot of another size (what is wrong, where).
    """
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        rows = doc["measurements"]
        out = CalibrationData(error=str(doc.get("error", "")))
        for i, r in enumerate(rows):
            m = Measurement(
                encoder_mm=np.asarray(r["encoder_mm"], dtype=float),
                drum_mm=float(r["drum_mm"]),
                payload_g=float(r["payload_g"]),
                fed_inward=bool(r["fed_inward"]),
                tcp_mm=np.asarray(r["tcp_mm"], dtype=float),
                q_rad=np.asarray(r["q_rad"], dtype=float),
                feed_mm=float(r["feed_mm"]),
                label=str(r["label"]),
            )
            if m.encoder_mm.shape != (arm.n_dof,) or m.q_rad.shape != (arm.n_sections, 2) or m.tcp_mm.shape != (3,):
                raise ValueError(f"measurement {i} does not fit robot {arm.name!r} ({arm.n_dof} spools)")
            out.measurements.append(m)
            out.hysteresis_mm.append([float(v) for v in r.get("hysteresis_mm", [0.0, 0.0, 0.0])])
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a measurements file written by onwing calibrate ({exc})") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return out
