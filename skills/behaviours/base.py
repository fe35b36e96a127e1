"""The base class of mission skills: a py_trees behaviour with parameters, links and a pause hook.

Lifecycle (py_trees' own, plus two hooks of ours):

* ``__init__(name, **params)``: parameters already validated by the executive against the
  skill's registered :class:`~skills.behaviours.registry.Param` list. They keep their mission-file
  names and units (``yaw_deg`` is degrees); the skill converts to mm and rad.
* ``setup(**kwargs)``: receives ``link``, ``clock``, ``events``, ``arm``, ``world`` and
  ``executor`` from the executive. No motion here.
* ``initialise()``: first tick of a run of this skill.
* ``update()``: one tick; must return quickly (start long work with :meth:`Skill.submit`
  and report RUNNING until its future is done).
* ``terminate(new_status)``: on success, failure or halt (INVALID): leave the pack safe.
* ``on_pause()`` / ``on_resume()``: the executive stops ticking while paused; a running
  skill holds its motion here and re-plans its timing on resume.

Skills fail with :meth:`Skill.fail`, which records an operator-readable reason in
``failure_reason`` and ``feedback_message``; they never raise out of ``update``.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any, ClassVar

import py_trees

from skills.behaviours.registry import SkillSpec, resolve_keys
from skills.models.arm import Arm
from skills.pack.link import ClockLike, EventSinkLike, PackLinkLike
from skills.world.model import World

__all__ = ["Skill"]


class Skill(py_trees.behaviour.Behaviour):
    """Base of every registered skill (see the module docstring for the lifecycle)."""

    spec: ClassVar[SkillSpec]

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name=name)
        spec = type(self).spec
        self.params: dict[str, Any] = {p.name: p.default for p in spec.params if not p.required}
        self.params.update(params)
        self.failure_reason = ""
        #: what the skill measured on its last tick (``drift_mm``...): the executive records it while the skill runs
        self.last_metrics: dict[str, float] = {}
        self.link: PackLinkLike | None = None
        self.clock: ClockLike | None = None
        self.events: EventSinkLike | None = None
        self.arm: Arm | None = None
        self.world: World | None = None  # None: no engine model (nothing to hit, nothing to measure)
        self.executor: Executor | None = None
        self.bb = self.attach_blackboard_client(name=f"{name}")
        for key in resolve_keys(spec.reads, self.params, spec):
            self.bb.register_key(key=key, access=py_trees.common.Access.READ)
        for key in resolve_keys(spec.writes, self.params, spec):
            self.bb.register_key(key=key, access=py_trees.common.Access.WRITE)

    # ---------------------------------------------------------------- lifecycle
    def setup(self, **kwargs: Any) -> None:
        """Take the pack link, clock, event sink, arm, world and executor from the executive."""
        self.link = kwargs.get("link")
        self.clock = kwargs.get("clock")
        self.events = kwargs.get("events")
        self.arm = kwargs.get("arm")
        self.world = kwargs.get("world")
        self.executor = kwargs.get("executor")

    def on_pause(self) -> None:
        """Called when the mission pauses while this skill is RUNNING (default: nothing)."""

    def on_resume(self) -> None:
        """Called when the mission resumes (default: nothing)."""

    # ---------------------------------------------------------------- helpers
    def fail(self, reason: str) -> py_trees.common.Status:
        """Record ``reason`` and return FAILURE."""
        self.failure_reason = reason
        self.feedback_message = reason
        self.log("error", f"{self.name}: {reason}")
        return py_trees.common.Status.FAILURE

    def log(self, level: str, text: str) -> None:
        """A log line to the run's event sink (if any)."""
        if self.events is not None:
            self.events.event(level, text)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Future[Any]:
        """Run ``fn`` off the tick (in the executive's worker pool) and return its future."""
        if self.executor is None:
            fut: Future[Any] = Future()
            try:
                fut.set_result(fn(*args, **kwargs))
            except BaseException as exc:  # noqa: BLE001 - the caller reads it from the future
                fut.set_exception(exc)
            return fut
        return self.executor.submit(fn, *args, **kwargs)

    def now(self) -> float:
        """Mission time, s (0 without a clock)."""
        return float(self.clock.now()) if self.clock is not None else 0.0
