"""The ``survey`` skill: turn every blade of a rotor stage to the parked arm's cameras and measure its leading edge.

The arm stays parked at the stage's stand-off; the turning tool brings the blades one by one
(``turn_rotor``'s :class:`~skills.behaviours.turn_rotor.RotorMove`, with its interlock), and at
each the stereo pair is captured and measured as ``inspect`` does (its ``capture_pair`` and
``measure``) in the world model turned to the tool's telemetry. Blade identity is the tool's
angle counted from the datum blade, checked against what the cameras see: the named blade's
leading edge must be where the angle puts it (a rotor that slipped on the tool by more than
about 0.2 deg shows no edge there), and at the end the datum blade is turned back and measured
again and must look as it did at the start (a slip of a whole pitch). Either is a failure,
never a silent shift of the count.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Any

import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import FEED_KEY, Q_KEY, Report
from skills.behaviours.registry import Param, Result, register
from skills.behaviours.stereo import capture_pair, measure
from skills.behaviours.turn_rotor import _DATUM, _MARGIN, _SPEED, _STAGE, RotorMove, interlock_reason
from skills.pack.link import LinkError, TurningLinkLike
from skills.pack.protocol import CameraFrame
from skills.world.measure import Defect, MeasurementError
from skills.world.rotor import angle_for_blade, blade_at_station, turned

__all__ = ["Survey", "SURVEY_ENTRY_FIELDS", "survey_entry", "same_blade"]

#: the fields of each blade's entry in ``{survey_key}.blades``
SURVEY_ENTRY_FIELDS = (
    "blade",
    "kind",
    "depth_mm",
    "length_mm",
    "span_position",
    "uncertainty_mm",
    "decision",
    "repair",
    "shape",
    "angle_deg",
)


def survey_entry(blade: str, angle_rad: float, d: Defect | None, min_depth_mm: float) -> dict[str, Any]:
    """One blade's survey entry: kind None (clean) when nothing at least ``min_depth_mm`` deep was seen."""
    e: dict[str, Any] = {k: None for k in SURVEY_ENTRY_FIELDS}
    e.update(blade=blade, angle_deg=math.degrees(angle_rad))
    if d is not None and float(d.depth_mm) >= min_depth_mm:
        e.update(
            kind=str(getattr(d, "kind", "") or "notch"),
            depth_mm=float(d.depth_mm),
            length_mm=float(d.length_mm),
            span_position=float(d.span_position),
            uncertainty_mm=float(d.uncertainty_mm),
            shape=d.shape,
        )
    elif d is not None:
        e["uncertainty_mm"] = float(d.uncertainty_mm)
    return e


def same_blade(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two measurements of a blade agree (both clean, or the same defect within their uncertainty)."""
    if (a["kind"] is None) != (b["kind"] is None):
        return False
    if a["kind"] is None:
        return True
    tol = 3.0 * max(float(a["uncertainty_mm"]), float(b["uncertainty_mm"])) + 0.05
    return abs(a["depth_mm"] - b["depth_mm"]) <= tol and abs(a["span_position"] - b["span_position"]) <= 0.03


@register(
    "survey",
    params=(
        _STAGE,
        _DATUM,
        Param("count", int, "how many blades to visit from first_index (0: every blade of the stage)", default=0, minimum=0, maximum=400),
        Param("first_index", int, "the first blade visited", default=0, minimum=0, maximum=400),
        _SPEED,
        Param(
            "tolerance_deg",
            float,
            "a turn is done when the tool is within this of its target, deg",
            unit="deg",
            default=0.01,
            minimum=0.0001,
            maximum=1.0,
        ),
        Param(
            "turn_timeout_s",
            float,
            "fail if a turn is not done within this, s (mission time)",
            unit="s",
            default=30.0,
            minimum=0.1,
            maximum=600.0,
        ),
        _MARGIN,
        Param("left_camera", str, "name of the left camera of the stereo pair", default="left"),
        Param("right_camera", str, "name of the right camera of the stereo pair", default="right"),
        Param("min_depth_mm", float, "damage shallower than this counts as none, mm", unit="mm", default=0.05, minimum=0.0, maximum=10.0),
        Param(
            "capture_timeout_s", float, "time allowed for each capture, s (wall clock)", unit="s", default=5.0, minimum=0.1, maximum=60.0
        ),
        Param("datum_check", bool, "turn back to the datum blade at the end and check that it looks as it did", default=True),
        Param("survey_key", str, "blackboard entry to write the survey to", default="survey"),
    ),
    writes=("{survey_key}",),
    fields={"{survey_key}": ("stage", "n_blades", "defects", "serviceable", "blend", "reject", "blades", "datum", "time_s")},
    example={"survey": {"stage": "ipc_r1"}},
    results=(
        Result(
            "{survey_key}",
            "survey",
            "{n_blades} blades of {stage} in {time_s:.0f} s, {defects} defects",
            ("n_blades", "defects", "serviceable", "blend", "reject", "stage", "time_s", "blades"),
        ),
    ),
)
class Survey(Skill):
    """Visit every blade of a rotor stage with the turning tool and measure each leading edge from the parked arm.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (the interlock: the arm must be clear of the stage's
    envelope before every turn); the turning tool's telemetry. Writes: ``{survey_key}``
    (default ``survey``): {stage, n_blades, defects, blades: one entry per blade {blade, kind
    (None: clean), depth_mm, length_mm, span_position, uncertainty_mm, decision (None until
    ``classify``), repair (None), shape, angle_deg}, datum, time_s}. Fails: no turning tool,
    the interlock, the tool lost or stalled (naming the blade), a camera that does not answer,
    or a blade missed or counted twice (the cameras do not see the edge the tool's angle
    names; the datum blade changed).
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        for k in (FEED_KEY, Q_KEY):
            self.bb.register_key(key=k, access=py_trees.common.Access.READ)
        self.turning: TurningLinkLike | None = None
        self._reset()

    def _reset(self) -> None:
        self._err = ""
        self._order: list[int] = []
        self._i = 0
        self._move: RotorMove | None = None
        self._future: Future[tuple[CameraFrame, CameraFrame, Defect | None]] | None = None
        self._angle = 0.0
        self._entries: list[dict[str, Any]] = []
        self._t0 = 0.0
        self._datum_entry: dict[str, Any] | None = None

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.turning = kwargs.get("turning")

    def initialise(self) -> None:
        self.failure_reason = ""
        self._reset()
        p = self.params
        if self.turning is None:
            self._err = "no turning tool: a survey needs one (turning_tool: in the mission file)"
            return
        if self.world is None or self.arm is None:
            self._err = "no world or arm model: the survey needs the stage's geometry and the arm's"
            return
        try:
            row = self.world.row(str(p["stage"]))
            angle_for_blade(self.world, row.name, 0)
        except KeyError as exc:
            self._err = str(exc.args[0])
            return
        n = int(p["count"]) or row.count
        if n > row.count or int(p["first_index"]) >= row.count or int(p["datum_index"]) >= row.count:
            self._err = f"stage {row.name} has {row.count} blades: count, first_index and datum_index must fit (0..{row.count - 1})"
            return
        self._order = [(int(p["first_index"]) + i) % row.count for i in range(n)]
        if bool(p["datum_check"]):
            self._order.append(int(p["datum_index"]))  # the closing check: the datum blade again
        self._t0 = self.now()

    # ------------------------------------------------------------------ steps
    def _blade(self, k: int) -> str:
        return self.world.row(str(self.params["stage"])).blade_name(k)

    def _start_turn(self) -> str:
        p = self.params
        stage = str(p["stage"])
        why = interlock_reason(self.bb, self.link, self.arm, self.world, stage, float(p["envelope_margin_mm"]))
        if why:
            return why
        tel = self.turning.latest()
        here = float(tel.angle_rad) if tel is not None else 0.0
        a = angle_for_blade(self.world, stage, self._order[self._i], int(p["datum_index"]))
        target = here + math.remainder(a - here, 2.0 * math.pi)
        self._move = RotorMove(
            self.turning,
            target,
            math.radians(float(p["speed_deg_s"])),
            math.radians(float(p["tolerance_deg"])),
            float(p["turn_timeout_s"]),
            self.now(),
        )
        return ""

    def _work(self, blade: str, angle_rad: float) -> tuple[CameraFrame, CameraFrame, Defect | None]:
        p = self.params
        if self.link is None:
            raise LinkError("no pack link: the executive passes it to skills in setup()")
        left, right = capture_pair(self.link, str(p["left_camera"]), str(p["right_camera"]), float(p["capture_timeout_s"]))
        world = turned(self.world, str(p["stage"]), angle_rad)  # the world model where the tool says the rotor is
        return left, right, measure(left, right, world, blade)

    def update(self) -> py_trees.common.Status:
        if self._err:
            return self.fail(self._err)
        if self._i >= len(self._order):
            return self._finish()
        k = self._order[self._i]
        blade = self._blade(k)
        if self._future is None:
            if self._move is None:
                why = self._start_turn()
                if why:
                    return self.fail(f"survey stopped before blade {blade}: {why}")
            assert self._move is not None
            why = self._move.poll(self.now())
            if why is None:
                self.feedback_message = f"turning blade {blade} to the arm ({self._i + 1} of {len(self._order)})"
                return py_trees.common.Status.RUNNING
            if why:
                return self.fail(f"survey stopped at blade {blade} ({len(self._entries)} of {len(self._order)} measured): {why}")
            self._angle = self._move.target_rad
            self._move = None
            seen, off = blade_at_station(self.world, str(self.params["stage"]), self._angle, int(self.params["datum_index"]))
            if seen != k:
                return self.fail(
                    f"blade identity: the tool's angle {math.degrees(self._angle):.2f} deg puts blade {self._blade(seen)} at the arm, not {blade}"
                )
            self._future = self.submit(self._work, blade, self._angle)
        if not self._future.done():
            self.feedback_message = f"measuring blade {blade} ({self._i + 1} of {len(self._order)})"
            return py_trees.common.Status.RUNNING
        fut, self._future = self._future, None
        try:
            left, right, d = fut.result()
        except LinkError as exc:
            return self.fail(f"survey stopped at blade {blade}: camera: {exc}")
        except MeasurementError as exc:
            return self.fail(
                f"blade identity: at {math.degrees(self._angle):.2f} deg the cameras do not see the leading edge of {blade} "
                f"where the tool's angle puts it ({exc}): a blade missed or counted twice (the rotor slipped on the turning tool?)"
            )
        except Exception as exc:  # noqa: BLE001 - a measurement that cannot be made is a failure with its reason
            return self.fail(f"survey stopped at blade {blade}: measurement failed: {type(exc).__name__}: {exc}")
        entry = survey_entry(blade, self._angle, d, float(self.params["min_depth_mm"]))
        closing = bool(self.params["datum_check"]) and self._i == len(self._order) - 1
        if closing:
            first = next((e for e in self._entries if e["blade"] == blade), None)
            if first is not None and not same_blade(first, entry):
                return self.fail(
                    f"blade identity: the datum blade {blade} does not look as it did at the start of the survey "
                    f"({_seen(first)} then, {_seen(entry)} now): the count slipped by whole blades"
                )
            self._datum_entry = entry
        else:
            self._entries.append(entry)
            if entry["kind"] is not None and self.events is not None:
                self.events.image(str(self.params["left_camera"]), left)
                self.events.image(str(self.params["right_camera"]), right)
            self.log("info", f"{self.name}: {blade}: {_seen(entry)}")
        self._i += 1
        return py_trees.common.Status.RUNNING

    def _finish(self) -> py_trees.common.Status:
        p = self.params
        blades = sorted(self._entries, key=lambda e: e["blade"])
        n_def = sum(1 for e in blades if e["kind"] is not None)
        rep = Report(
            stage=str(p["stage"]),
            n_blades=len(blades),
            defects=n_def,
            serviceable=0,
            blend=0,
            reject=0,
            blades=blades,
            datum="checked" if self._datum_entry is not None else "not checked",
            time_s=self.now() - self._t0,
        )
        self.bb.set(str(p["survey_key"]), rep)
        self.feedback_message = f"{len(blades)} blades surveyed, {n_def} with defects"
        self.log("info", f"{self.name}: {self.feedback_message} in {rep['time_s']:.1f} s")
        return py_trees.common.Status.SUCCESS

    def terminate(self, new_status: py_trees.common.Status) -> None:
        if self._move is not None and new_status == py_trees.common.Status.INVALID:
            self._move.abort()
        if self._future is not None:
            self._future.cancel()
        self._move = None
        self._future = None


def _seen(e: dict[str, Any]) -> str:
    if e["kind"] is None:
        return "clean"
    return f"{e['kind']} {e['depth_mm']:.2f} +- {e['uncertainty_mm']:.2f} mm deep, {e['length_mm']:.2f} mm long at {e['span_position']:.0%} span"
