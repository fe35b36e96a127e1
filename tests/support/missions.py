"""Helpers of the executive's tests: small test skills, mission files, an in-process fake pack link.

The skills here (``t_*`` names) are registered only while a test uses the ``test_registry``
fixture (``tests/conftest.py``: :func:`register_test_skills` for one test, removed afterwards),
which also makes the validator see the registry without importing the real catalogue; other
tests never see them.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import py_trees
from py_trees.common import Status

from skills.behaviours import registry
from skills.behaviours.base import Skill
from skills.behaviours.registry import Param
from skills.pack import protocol as P
from skills.pack.link import LinkError
from tests.support import REPO

ROBOT = REPO / "missions" / "robots" / "slender_25dof.yaml"

_TEST_SKILLS: list[tuple[str, dict[str, Any], type]] = []


def _test_skill(name: str, **kwargs: Any):  # noqa: ANN202 - a class decorator
    """Declare a test skill; it is registered only while a test uses the ``test_registry`` fixture."""

    def deco(cls: type) -> type:
        _TEST_SKILLS.append((name, kwargs, cls))
        return cls

    return deco


def register_test_skills() -> list[str]:
    """Register the test skills (returns the names added to the registry)."""
    added = []
    for name, kwargs, cls in _TEST_SKILLS:
        if name not in registry._REGISTRY:
            added.append(name)
        registry.register(name, **kwargs)(cls)
    return added


@_test_skill("t_ok", params=(Param("ticks", int, "ticks until success", default=1, minimum=1),), example={"t_ok": {"ticks": 2}})
class TOk(Skill):
    """Succeeds after ``ticks`` ticks."""

    def initialise(self) -> None:
        self.n = 0
        self.runs = getattr(self, "runs", 0) + 1

    def update(self) -> Status:
        self.n += 1
        return Status.SUCCESS if self.n >= self.params["ticks"] else Status.RUNNING


@_test_skill("t_fail", params=(Param("ticks", int, "ticks until failure", default=1, minimum=1),))
class TFail(Skill):
    """Fails after ``ticks`` ticks."""

    def initialise(self) -> None:
        self.n = 0
        self.runs = getattr(self, "runs", 0) + 1

    def update(self) -> Status:
        self.n += 1
        return self.fail("told to fail") if self.n >= self.params["ticks"] else Status.RUNNING


@_test_skill("t_flaky", params=(Param("fail_times", int, "runs that fail before one succeeds", default=1, minimum=0),))
class TFlaky(Skill):
    """Fails its first ``fail_times`` runs, then succeeds."""

    def initialise(self) -> None:
        self.runs = getattr(self, "runs", 0) + 1

    def update(self) -> Status:
        return self.fail(f"run {self.runs} fails") if self.runs <= self.params["fail_times"] else Status.SUCCESS


@_test_skill("t_forever")
class TForever(Skill):
    """Runs for ever (counts its ticks); records pause hooks."""

    def initialise(self) -> None:
        self.ticks = 0
        self.hooks: list[str] = []

    def update(self) -> Status:
        self.ticks += 1
        return Status.RUNNING

    def on_pause(self) -> None:
        self.hooks.append("pause")

    def on_resume(self) -> None:
        self.hooks.append("resume")

    def terminate(self, new_status: Status) -> None:
        self.terminated = new_status


@_test_skill(
    "t_write",
    params=(Param("key", str, "entry to write", default="x"), Param("value", float, "value", default=1.0)),
    writes=("{key}",),
)
class TWrite(Skill):
    """Writes ``value`` to ``key``."""

    def update(self) -> Status:
        self.bb.set(self.params["key"], self.params["value"], overwrite=True)
        return Status.SUCCESS


@_test_skill("t_read", params=(Param("key", str, "entry to read", default="x"),), reads=("{key}",))
class TRead(Skill):
    """Reads ``key`` (fails if absent)."""

    def update(self) -> Status:
        try:
            self.got = self.bb.get(self.params["key"])
        except KeyError:
            return self.fail("missing")
        return Status.SUCCESS


@_test_skill(
    "t_params",
    params=(
        Param("length_mm", float, "a length", unit="mm", minimum=0.0, maximum=100.0),
        Param("count", int, "a count", default=1, minimum=1, maximum=5),
        Param("mode", str, "a mode", default="fast", choices=("fast", "slow")),
        Param("flag", bool, "a flag", default=False),
        Param("xyz_mm", list, "a point", unit="mm", default=None, length=3),
        Param("path_file", str, "a file", default=None, file=True),
    ),
)
class TParams(Skill):
    """Takes typed parameters."""

    def update(self) -> Status:
        return Status.SUCCESS


#: how fast t_move feeds: the shipped drum's speed, so the spools (the coil's bend at the feed) and
#: the drum move together
FEED_SPEED_MM_S = 2.0


@_test_skill("t_move", params=(Param("duration_s", float, "mission time to move", unit="s", minimum=0.0),), writes=("moved_s",))
class TMove(Skill):
    """Feeds the arm out straight (a setpoint each tick) for ``duration_s`` of mission time; holds on pause."""

    def initialise(self) -> None:
        self.t0 = self.now()
        self.hooks: list[str] = []
        self.setpoints = 0

    def update(self) -> Status:
        feed = FEED_SPEED_MM_S * (self.now() - self.t0)
        try:
            self.link.setpoint(rest_spools(self.arm, feed), feed)
        except LinkError as exc:
            return self.fail(str(exc))
        self.setpoints += 1
        if self.now() - self.t0 >= self.params["duration_s"] - 1e-9:
            self.bb.set("moved_s", self.now() - self.t0, overwrite=True)
            return Status.SUCCESS
        return Status.RUNNING

    def on_pause(self) -> None:
        self.hooks.append("pause")
        self.link.hold()

    def on_resume(self) -> None:
        self.hooks.append("resume")


@_test_skill("t_endoscope", reads=("endoscope_nudge",), writes=("nudges",))
class TEndoscope(Skill):
    """Runs for ever, consuming nudges into ``nudges``."""

    def initialise(self) -> None:
        self.got: list[dict[str, Any]] = []
        self.wbb = self.attach_blackboard_client(name=self.name + "_w")
        self.wbb.register_key("endoscope_nudge", access=py_trees.common.Access.WRITE)
        self.wbb.register_key("nudges", access=py_trees.common.Access.WRITE)

    def update(self) -> Status:
        n = self.bb.get("endoscope_nudge")
        if n is not None:
            self.got.append(n)
            self.wbb.set("endoscope_nudge", None, overwrite=True)
            self.wbb.set("nudges", len(self.got), overwrite=True)
        return Status.RUNNING


@_test_skill(
    "t_endoscope_max",
    params=(Param("max_nudge_deg", float, "largest heading change one nudge makes, per axis, deg", unit="deg", default=5.0),),
    reads=("endoscope_nudge",),
    writes=("nudges",),
)
class TEndoscopeMax(TEndoscope):
    """As ``t_endoscope``, declaring a per-axis nudge limit (as the endoscope skill does)."""


TEST_SKILLS = ("t_ok", "t_fail", "t_flaky", "t_forever", "t_write", "t_read", "t_params", "t_move", "t_endoscope", "t_endoscope_max")


def write_mission(tmp: Path, tree_yaml: str, *, extra: str = "", name: str = "m.yaml") -> Path:
    """A mission file with the shipped robot and the given tree (indented YAML under tree:)."""
    body = f"robot: {ROBOT}\n{extra}tree:\n" + "\n".join("  " + line for line in tree_yaml.strip("\n").splitlines()) + "\n"
    p = tmp / name
    p.write_text(body)
    return p


class FakeLink:
    """An in-process pack: lockstep time, telemetry per advance, commands recorded, faults."""

    def __init__(self, robot_id: str = "r1") -> None:
        self.robot_id = robot_id
        self.t = 0.0
        self.seq = 0
        self.is_alive = True
        self.state_ = "ok"
        self.faults: list[str] = []
        self.tension = 10.0
        self.freeze = False
        self.commands: list[tuple[str, Any]] = []
        self.feed = 0.0
        self._tel: P.Telemetry | None = None
        self._pub_t = 0.0
        self._new = False
        self._lock = threading.Lock()
        self._publish()

    def _publish(self) -> None:
        self.seq += 1
        self._tel = P.Telemetry(
            schema=1,
            seq=self.seq,
            sim_time_s=self.t,
            state=self.state_,
            faults=list(self.faults),
            spool_pos_mm=[0.0] * 24,
            spool_vel_mm_s=[0.0] * 24,
            spool_err_mm=[0.0] * 24,
            tension_n=[self.tension] * 48,
            drum_feed_mm=self.feed,
            drum_vel_mm_s=0.0,
            spindle_rpm=0.0,
            spindle_on=False,
            watchdog_ok=True,
            last_cmd_seq=0,
        )
        self._pub_t = self.t
        self._new = True

    def _ack(self) -> P.Ack:
        return P.Ack(schema=1, seq=0, ok=True, error="", sim_time_s=self.t, state=self.state_)

    def _cmd(self, name: str, arg: Any = None) -> P.Ack:
        if not self.is_alive:
            raise LinkError(f"{name} not sent: no pack is listening")
        with self._lock:
            self.commands.append((name, arg))
        return self._ack()

    def alive(self) -> bool:
        return self.is_alive

    def latest(self) -> P.Telemetry | None:
        return self._tel

    def take_new_telemetry(self) -> P.Telemetry | None:
        if self._new:
            self._new = False
            return self._tel
        return None

    def take_new_truth(self) -> None:
        return None

    def pack_time_s(self) -> float:
        return self.t

    def telemetry_lag(self, lockstep: bool) -> float:
        return self.t - self._pub_t

    def telemetry_sim_lag(self) -> float:
        return self.t - self._pub_t

    def setpoint(self, spools_mm: Any, drum_feed_mm: float) -> P.Ack:
        self.feed = drum_feed_mm
        return self._cmd("setpoint", drum_feed_mm)

    def spindle(self, on: bool, rpm: float = 0.0) -> P.Ack:
        return self._cmd("spindle", (on, rpm))

    def hold(self) -> P.Ack:
        return self._cmd("hold")

    def heartbeat(self) -> P.Ack:
        return self._cmd("heartbeat")

    def maybe_heartbeat(self, period_s: float = 0.1) -> P.Ack | None:
        return None

    def capture(self, camera: str, timeout_s: float = 5.0) -> P.CameraFrame:
        raise LinkError("no cameras")

    def advance(self, dt_s: float) -> P.Ack:
        if not self.is_alive:
            raise LinkError("advance not sent: no pack is listening")
        self.t += dt_s
        if not self.freeze:
            self._publish()
        return self._ack()

    def names(self) -> list[str]:
        return [c for c, _ in self.commands]


def rest_spools(arm: Any, feed_mm: float) -> list[float]:
    """The spool positions (24,) mm of the arm (the shipped one when a mission loads none) at rest at this feed."""
    from skills.models.arm import Arm
    from skills.models.insertion import spools_for

    a = arm if arm is not None else Arm.default()
    return [float(x) for x in spools_for(a, a.zero_q(), feed_mm)]
