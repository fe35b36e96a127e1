"""``onwing characterise``: the paper's performance tests (VI) against any pack, ISO 9283-style.

Three tests, each a procedure over a :class:`~executive.packlink.PackLink` and a tip
:class:`Tracker` (an external measurement source publishing ``protocol.TrackerSample`` on
``onwing/@v1/<id>/tracker/tip``; the simulator publishes its ground truth there):

* **payload** — the paper's Table IV pose, fully uncoiled, end loads 50..200 g: tip deflection
  against the unloaded pose, a linear fit (slope mm/g, R^2) and the paper's figures beside it.
  Loads are mounted by a :class:`LoadFixture`: the embedded simulator restarts with the load;
  on a real pack the operator mounts it and confirms.
* **navigation** — tip-following along a path file (default: the shipped Trent path); the
  body's deviation from the path along the insertion (max, RMS). The body is measured by the
  tracker's markers where it has them, else estimated by the model from the tracked tip.
* **pose** — ISO 9283 pose accuracy AP and repeatability RP of the tip position: a set of
  poses across the workspace, each approached ``repetitions`` times from different directions,
  for the tip stage (last 3 sections) and for the whole arm.

Data gathered before a failure (a pack that stops answering, a tracker that stops
publishing) are kept: the report is written with what there is and the reason.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from executive.characterisation.iso9283 import (
    PAPER_TABLE_IV,
    LinearFit,
    NavigationStats,
    PoseStats,
    linear_fit,
    navigation_stats,
    pose_stats,
)
from skills.models import drum, insertion
from skills.models.arm import Arm
from skills.models.kinematics import q_from_bend
from skills.pack import protocol as P
from skills.pack.link import LinkError

if TYPE_CHECKING:
    from executive.packlink import PackLink

__all__ = [
    "CharacterisationError",
    "Tracker",
    "LoadFixture",
    "Mover",
    "PayloadResult",
    "NavigationResult",
    "PoseResult",
    "paper_payload_pose",
    "run_payload",
    "run_navigation",
    "run_pose",
    "iso_poses",
]


class CharacterisationError(RuntimeError):
    """A test could not go on; the message says why (data so far are kept)."""


# --------------------------------------------------------------------------- tracker
class Tracker:
    """Latest tip measurements from ``tracker/tip`` (subscribes on the link's session)."""

    def __init__(self, session: Any, keys: P.Keys, timeout_s: float = 2.0) -> None:
        self.key = keys.tracker_tip
        self.timeout_s = timeout_s
        self._lock = threading.Condition()
        self._latest: P.TrackerSample | None = None
        self._count = 0
        self._bad = 0
        self._dec = msgspec.msgpack.Decoder(P.TrackerSample)
        self._sub = session.declare_subscriber(self.key, self._on)

    def _on(self, sample: Any) -> None:
        try:
            s = self._dec.decode(sample.payload.to_bytes())
            if s.schema != P.SCHEMA or len(s.tip_mm) != 3 or not all(math.isfinite(v) for v in s.tip_mm):
                raise ValueError("bad sample")
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            with self._lock:
                self._bad += 1
            return
        with self._lock:
            self._latest = s
            self._count += 1
            self._lock.notify_all()

    def count(self) -> int:
        """Number of good samples received so far."""
        with self._lock:
            return self._count

    def latest(self) -> P.TrackerSample | None:
        """The newest sample."""
        with self._lock:
            return self._latest

    def wait_new(self, after_count: int, timeout_s: float) -> P.TrackerSample:
        """Wait for a sample newer than ``after_count``.

        Raises:
            CharacterisationError: none within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._count <= after_count:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CharacterisationError(
                        f"the tip tracker stopped publishing on {self.key} (no sample for {timeout_s:.1f} s): "
                        "check the tracker, then run the test again"
                    )
                self._lock.wait(left)
            assert self._latest is not None
            return self._latest

    def close(self) -> None:
        """Undeclare the subscriber."""
        with contextlib.suppress(Exception):
            self._sub.undeclare()


# --------------------------------------------------------------------------- motion
@dataclass
class Mover:
    """Moves the pack to a configuration and waits until it has settled.

    In lockstep the mover advances the pack's clock itself (``link.advance``); in realtime it
    waits on the wall clock. Every wait is bounded.
    """

    link: PackLink  # advance in lockstep, heartbeat in realtime: the executive's link to a pack
    arm: Arm
    lockstep: bool = True
    dt_s: float = 0.05
    settle_tol_mm: float = 0.01
    max_move_s: float = 60.0
    on_step: Callable[[], None] | None = None
    sim_time_s: float = 0.0
    last_telemetry: P.Telemetry | None = None

    def _tick(self) -> P.Telemetry:
        if self.lockstep:
            ack = self.link.advance(self.dt_s)
            if not ack.ok:
                raise CharacterisationError(f"the pack refused to advance: {ack.error}")
            tel = ack.telemetry or self.link.latest()
        else:
            time.sleep(self.dt_s)
            tel = self.link.latest()
        if tel is None:
            raise CharacterisationError("no telemetry from the pack")
        if tel.state in ("fault", "estop"):
            raise CharacterisationError(f"the pack is in {tel.state}: {'; '.join(tel.faults) or 'no reason given'}")
        self.sim_time_s = tel.sim_time_s
        self.last_telemetry = tel
        if self.on_step is not None:
            self.on_step()
        return tel

    def _drum_mm(self, feed_mm: float) -> float:
        """The drum's reading for the arm's feed (``insertion.drum_feed_mm``), within the drum's travel (the design's length)."""
        travel = float(self.arm.as_designed().total_length_mm)
        return float(min(max(insertion.drum_feed_mm(self.arm, feed_mm), 0.0), travel))

    def move(self, q: np.ndarray, feed_mm: float) -> P.Telemetry:
        """Command ``q`` (12, 2) at ``feed_mm`` and wait until every motor has settled.

        Raises:
            CharacterisationError: refused, faulted, or not settled within ``max_move_s``.
            LinkError: the pack does not answer.
        """
        spools = insertion.spools_for(self.arm, q, feed_mm)  # the coil's bend behind the exit and the weight compensated
        return self.move_spools(spools, feed_mm)

    def move_spools(self, spools: np.ndarray, feed_mm: float) -> P.Telemetry:
        """Command spool positions (24,) mm (the encoders' readings) at the arm's feed ``feed_mm``
        and wait until every motor has settled (the drum is commanded its encoder's reading for
        the feed: ``insertion.drum_feed_mm``).

        Raises:
            CharacterisationError: refused, faulted, or not settled within ``max_move_s``.
            LinkError: the pack does not answer.
        """
        spools = np.asarray(spools, dtype=float)
        drum_mm = self._drum_mm(feed_mm)
        t0 = None
        deadline_wall = time.monotonic() + max(30.0, 4 * self.max_move_s)
        while True:
            ack = self.link.setpoint([float(v) for v in spools], float(drum_mm))
            if not ack.ok:
                raise CharacterisationError(f"the pack refused the setpoint: {ack.error}")
            tel = self._tick()
            t0 = tel.sim_time_s if t0 is None else t0
            pos_err = np.abs(np.asarray(tel.spool_pos_mm) - spools).max()
            vel = np.abs(np.asarray(tel.spool_vel_mm_s)).max()
            feed_err = abs(tel.drum_feed_mm - drum_mm)
            if pos_err < self.settle_tol_mm and vel < 0.05 and feed_err < 0.01 and abs(tel.drum_vel_mm_s) < 0.01:
                return tel
            if tel.sim_time_s - t0 > self.max_move_s or time.monotonic() > deadline_wall:
                raise CharacterisationError(
                    f"the arm did not settle within {self.max_move_s:.0f} s (spool error {pos_err:.3f} mm, feed error {feed_err:.3f} mm)"
                )

    def step_towards(self, spools: np.ndarray, feed_mm: float) -> P.Telemetry:
        """Command spool positions (24,) mm and the arm's feed for one step, without waiting to settle
        (a ramp of setpoints: the caller moves the target on each step).

        Raises:
            CharacterisationError: refused or faulted.
            LinkError: the pack does not answer.
        """
        ack = self.link.setpoint([float(v) for v in np.asarray(spools, dtype=float)], self._drum_mm(feed_mm))
        if not ack.ok:
            raise CharacterisationError(f"the pack refused the setpoint: {ack.error}")
        return self._tick()

    def keep_alive(self) -> None:
        """Feed the pack's watchdog (a heartbeat).

        On a lockstep pack a heartbeat whose reply comes late (a loaded machine) is not an error:
        the pack's clock, and so its watchdog, waits for the next ``advance``, which has the full
        command timeout and fails if the pack is gone.

        Raises:
            LinkError: the heartbeat failed on a pack on its own clock.
        """
        try:
            self.link.heartbeat()
        except LinkError:
            if not self.lockstep:
                raise

    def dwell(self, seconds: float) -> None:
        """Keep the pack alive (heartbeats) for ``seconds`` of mission time."""
        t_end = self.sim_time_s + seconds
        while self.sim_time_s < t_end:
            self.keep_alive()
            self._tick()


def measure_tip(tracker: Tracker, mover: Mover, samples: int = 5, timeout_s: float | None = None) -> np.ndarray:
    """Mean of ``samples`` fresh tracker samples, keeping the pack alive meanwhile.

    Raises:
        CharacterisationError: no sample for ``timeout_s`` (default: the tracker's).
    """
    timeout_s = tracker.timeout_s if timeout_s is None else timeout_s
    pts = []
    n = tracker.count()
    for _ in range(samples):
        deadline = time.monotonic() + timeout_s
        while tracker.count() <= n:
            if time.monotonic() > deadline:
                tracker.wait_new(n, 0.0)  # raises the tracker error
            mover.keep_alive()
            mover._tick()
        s = tracker.latest()
        assert s is not None
        n = tracker.count()
        pts.append(s.tip_mm)
    return np.mean(np.asarray(pts, dtype=float), axis=0)


# --------------------------------------------------------------------------- fixtures
class LoadFixture:
    """Mounts an end load. ``mount(g)`` returns a fresh (link, tracker) if it reconnected."""

    def mount(self, load_g: float) -> None:  # pragma: no cover - interface
        """Mount ``load_g`` grams at the tip."""
        raise NotImplementedError


# --------------------------------------------------------------------------- results
@dataclass
class PayloadResult:
    """Tip deflection per end load."""

    loads_g: list[float] = field(default_factory=list)
    tips_mm: list[list[float]] = field(default_factory=list)
    deflections_mm: list[float] = field(default_factory=list)
    fit: LinearFit | None = None
    error: str = ""
    unloaded_tip_mm: list[float] = field(default_factory=list)  # the tracked TCP at the pose without a load
    unloaded_model_mm: list[float] = field(default_factory=list)  # where the robot file's model puts it (its sag compensated)

    def paper_errors_pct(self) -> dict[float, float]:
        """Relative error against Table IV per load, %."""
        out = {}
        for g, d in zip(self.loads_g, self.deflections_mm, strict=False):
            if g in PAPER_TABLE_IV:
                out[g] = 100.0 * (d - PAPER_TABLE_IV[g]) / PAPER_TABLE_IV[g]
        return out


@dataclass
class NavigationResult:
    """Body deviation along the insertion."""

    path_file: str
    insertion_mm: list[float] = field(default_factory=list)
    deviation_mm: list[float] = field(default_factory=list)
    stats: NavigationStats | None = None
    body_source: str = ""
    error: str = ""


@dataclass
class PoseResult:
    """ISO 9283 figures per pose, for the tip stage and the whole arm."""

    repetitions: int
    poses: dict[str, list[PoseStats]] = field(default_factory=dict)  # "tip_stage" / "whole_arm"
    commanded_mm: dict[str, list[list[float]]] = field(default_factory=dict)
    attained_mm: dict[str, list[list[list[float]]]] = field(default_factory=dict)
    error: str = ""


# --------------------------------------------------------------------------- procedures
def paper_payload_pose(arm: Arm) -> np.ndarray:
    """The pose of the paper's Table IV (sections 2, 5, 9 bent, 1-based as in the paper)."""
    q = arm.zero_q()
    for sec, beta, gamma in ((2, 30.0, 90.0), (5, 45.0, 210.0), (9, 70.0, 90.0)):
        q[sec - 1] = q_from_bend(math.radians(beta), math.radians(gamma))
    return q


def run_payload(
    arm: Arm,
    mover: Mover,
    tracker_of: Callable[[], Tracker],
    fixture: LoadFixture,
    loads_g: Sequence[float] = (50.0, 100.0, 150.0, 200.0),
    result: PayloadResult | None = None,
    remount: Callable[[], Mover] | None = None,
) -> PayloadResult:
    """The payload test; fills ``result`` as it goes (kept on failure)."""
    res = result or PayloadResult()
    q = paper_payload_pose(arm)
    feed = arm.total_length_mm
    try:
        base_tip = None
        for g in [0.0, *loads_g]:
            fixture.mount(g)
            if remount is not None:
                mover = remount()
            mover.move(q, feed)
            mover.dwell(0.2)
            tip = measure_tip(tracker_of(), mover)
            if base_tip is None:
                base_tip = tip
                res.unloaded_tip_mm = [float(v) for v in tip]
                res.unloaded_model_mm = [float(v) for v in insertion.tcp_pose_base(arm, q, feed)[:3, 3]]
                continue
            res.loads_g.append(float(g))
            res.tips_mm.append([float(v) for v in tip])
            res.deflections_mm.append(float(np.linalg.norm(tip - base_tip)))
        if len(res.loads_g) >= 2:
            res.fit = linear_fit(np.asarray(res.loads_g), np.asarray(res.deflections_mm))
    except (CharacterisationError, LinkError) as exc:
        res.error = str(exc)
    return res


def run_navigation(
    arm: Arm,
    mover: Mover,
    tracker: Tracker,
    path_file: Path,
    step_mm: float = 2.0,
    measure_every_mm: float = 20.0,
    result: NavigationResult | None = None,
    truth_body: Callable[[], np.ndarray | None] | None = None,
) -> NavigationResult:
    """Tip-following along ``path_file``: deviation of the body from the path (kept on failure).

    ``truth_body`` returns the measured body (N, 3) when a body-measuring source exists;
    otherwise the body is the model's shape placed at the tracked tip.
    """
    from skills.models.paths import load_path
    from skills.solvers.tip_follower import TipFollower

    res = result or NavigationResult(path_file=str(path_file))
    try:
        spec = load_path(path_file)
        pts = spec.points_mm(step_mm)
        follower = TipFollower(arm, step_mm=step_mm, exit_transform=lambda f: drum.exit_transform(arm, f))
        steps = follower.plan(pts, arm.zero_q(), 0.0)
        bad = next((s for s in steps if not s.ok), None)
        if bad is not None:
            raise CharacterisationError(f"the path cannot be followed at insertion {bad.insertion_mm:.1f} mm: {bad.reason}")
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        bodies = []
        ins = []
        next_measure = 0.0
        for i, st in enumerate(steps):
            mover.move(st.q, st.insertion_mm)
            if st.insertion_mm + 1e-9 < next_measure and i < len(steps) - 1:
                continue  # measure every measure_every_mm, and always the last step
            next_measure = st.insertion_mm + measure_every_mm
            tip = measure_tip(tracker, mover, samples=1)
            body = truth_body() if truth_body is not None else None
            if body is None:
                body = insertion.backbone_base(arm, st.q, st.insertion_mm)
                body = body + (tip - insertion.tcp_pose_base(arm, st.q, st.insertion_mm)[:3, 3])
                res.body_source = "model shape at the tracked tip"
            else:
                res.body_source = "measured body (simulator ground truth)"
            outside = body[body[:, 0] >= 0.0]
            bodies.append(outside)
            ins.append(st.insertion_mm)
            stats = navigation_stats([outside], pts, np.array([st.insertion_mm]), arc)
            res.insertion_mm.append(float(st.insertion_mm))
            res.deviation_mm.append(float(stats.max_mm))
        if bodies:
            res.stats = navigation_stats(bodies, pts, np.asarray(ins), arc)
    except (CharacterisationError, LinkError) as exc:
        res.error = str(exc)
        if res.insertion_mm:
            res.stats = NavigationStats(
                max_mm=max(res.deviation_mm),
                rms_mm=float(np.sqrt(np.mean(np.square(res.deviation_mm)))),
                per_step_max_mm=np.array(res.deviation_mm),
            )
    return res


def iso_poses(arm: Arm, stage: str) -> list[np.ndarray]:
    """Five configurations across the workspace (ISO 9283's P1..P5 idea: centre and four corners).

    ``stage`` is ``tip_stage`` (only the last 3 sections bend, from a straight arm fed out
    fully) or ``whole_arm`` (every section bends).
    """
    out = []
    corners = [(0.0, 0.0), (1, 1), (1, -1), (-1, -1), (-1, 1)]
    for i, (a, b) in enumerate(corners):
        q = arm.zero_q()
        if stage == "tip_stage":
            for k in range(arm.n_sections - 3, arm.n_sections):
                q[k] = np.radians([20.0 * a + (5.0 if i == 0 else 0.0), 20.0 * b])
        else:
            for k in range(arm.n_sections):
                q[k] = np.radians([4.0 * a + (1.0 if i == 0 else 0.0), 4.0 * b])
        out.append(q)
    return out


def run_pose(
    arm: Arm,
    mover: Mover,
    tracker: Tracker,
    repetitions: int = 30,
    approach_deg: float = 3.0,
    result: PoseResult | None = None,
) -> PoseResult:
    """ISO 9283 pose accuracy and repeatability (kept on failure)."""
    res = result or PoseResult(repetitions=repetitions)
    feed = arm.total_length_mm
    try:
        for stage in ("tip_stage", "whole_arm"):
            res.poses[stage] = []
            res.commanded_mm[stage] = []
            res.attained_mm[stage] = []
            movable = range(arm.n_sections - 3, arm.n_sections) if stage == "tip_stage" else range(arm.n_sections)
            for q in iso_poses(arm, stage):
                c = insertion.tcp_pose_base(arm, q, feed)[:3, 3]  # the tracker measures the TCP in the base frame
                attained = []
                for rep in range(repetitions):
                    # approach from a different direction each time: +-approach on each axis in turn
                    d = np.zeros_like(q)
                    k = list(movable)[rep % len(movable)]
                    d[k, (rep // len(movable)) % 2] = math.radians(approach_deg) * (1 if rep % 2 == 0 else -1)
                    mover.move(q + d, feed)
                    mover.move(q, feed)
                    attained.append(measure_tip(tracker, mover, samples=1))
                x = np.asarray(attained)
                res.commanded_mm[stage].append([float(v) for v in c])
                res.attained_mm[stage].append(x.tolist())
                res.poses[stage].append(pose_stats(c, x))
    except (CharacterisationError, LinkError) as exc:
        res.error = str(exc)
    return res
