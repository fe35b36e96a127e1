"""The search for a way in: OMPL's sampling planners over the 3-D centreline.

The state space is the position of a centreline point (``RealVectorStateSpace(3)``, base frame,
mm). A state is valid where the nearest surface is farther than the radius of the widest part
of the arm that will pass there, plus the required margin and a search allowance (kept for the
smoothing step, which rounds the polyline's corners inside that room). Which part of the arm
passes a point depends on where the point lies along the final path; during the search that is
estimated from the straight-line distance to the goal (the path's remaining length is at least
that), and the finished path is checked exactly afterwards (:mod:`skills.planning.check`).

The search runs between a short straight lead-out from the guide exit (the arm leaves the guide
along +x) and a short straight approach to the tip's goal pose, so that the smoothed path starts
and ends with the right heading. Curvature is not part of the search: the smoothing step
(:mod:`skills.planning.smooth`) imposes it, and says when it cannot.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SearchProblem", "SearchResult", "search", "PLANNERS"]

PLANNERS = ("rrtconnect", "rrtstar", "bitstar", "informedrrtstar", "prmstar", "kpiece")

_SEEDED = False


def _ompl() -> tuple[Any, Any]:
    global _SEEDED
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    if not _SEEDED:
        ou.RNG.setSeed(20261213)
        _SEEDED = True
    return ob, og


@dataclass
class SearchProblem:
    """One search: from ``start_mm`` to any of ``goals_mm`` with a validity test.

    Attributes:
        start_mm: (3,) first searched point (end of the lead-out).
        goals_mm: (G, 3) acceptable end points (starts of the approaches).
        valid: ``valid(x, y, z) -> bool`` for one centreline point.
        low_mm, high_mm: (3,) corners of the search box.
        resolution_mm: spacing of the validity checks along each motion.
        planner: one of :data:`PLANNERS`.
        time_s: time budget of the search.
        range_mm: longest single motion the planner adds.
    """

    start_mm: np.ndarray
    goals_mm: np.ndarray
    valid: Callable[[float, float, float], bool]
    low_mm: np.ndarray
    high_mm: np.ndarray
    resolution_mm: float = 1.5
    planner: str = "rrtconnect"
    time_s: float = 3.0
    range_mm: float = 60.0
    simplify_s: float = 0.3


@dataclass
class SearchResult:
    """The outcome of a search.

    Attributes:
        found: an exact solution was found.
        points_mm: (K, 3) polyline from the start to the reached goal (empty if not found).
        goal_index: which of the goals was reached (-1 if none).
        time_s: time spent.
        states_checked: number of validity checks made.
        rejected_mm: (R, 3) sampled points found invalid (a sample of them, for display).
        planner: the planner's name.
    """

    found: bool
    points_mm: np.ndarray
    goal_index: int
    time_s: float
    states_checked: int
    rejected_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    planner: str = ""


def _make_planner(og: Any, si: Any, name: str, range_mm: float) -> Any:
    name = name.lower()
    if name == "rrtconnect":
        p = og.RRTConnect(si)
        p.setRange(range_mm)
    elif name == "rrtstar":
        p = og.RRTstar(si)
        p.setRange(range_mm)
    elif name == "informedrrtstar":
        p = og.InformedRRTstar(si)
        p.setRange(range_mm)
    elif name == "bitstar":
        p = og.BITstar(si)
    elif name == "prmstar":
        p = og.PRMstar(si)
    elif name == "kpiece":
        p = og.KPIECE1(si)
        p.setRange(range_mm)
    else:
        raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")
    return p


def search(problem: SearchProblem) -> SearchResult:
    """Run the OMPL search described by ``problem``.

    Returns:
        :class:`SearchResult`; ``found`` False when no exact solution was found in time.
    """
    ob, og = _ompl()
    t0 = time.perf_counter()
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(problem.low_mm[i]))
        bounds.setHigh(i, float(problem.high_mm[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    checked = [0]
    rejected: list[tuple[float, float, float]] = []
    valid = problem.valid

    def svc(state: object) -> bool:
        checked[0] += 1
        x, y, z = state[0], state[1], state[2]  # type: ignore[index]
        ok = bool(valid(x, y, z))
        if not ok and len(rejected) < 4000 and checked[0] % 3 == 0:
            rejected.append((x, y, z))
        return ok

    si.setStateValidityChecker(svc)
    extent = float(np.linalg.norm(np.asarray(problem.high_mm) - np.asarray(problem.low_mm)))
    si.setStateValidityCheckingResolution(max(problem.resolution_mm / extent, 1e-5))
    si.setup()
    pdef = ob.ProblemDefinition(si)
    start = si.allocState()
    for i in range(3):
        start[i] = float(problem.start_mm[i])
    pdef.addStartState(start)
    goals = ob.GoalStates(si)
    goal_states = []
    for g in np.atleast_2d(problem.goals_mm):
        gs = si.allocState()
        for i in range(3):
            gs[i] = float(g[i])
        goals.addState(gs)
        goal_states.append(gs)
    pdef.setGoal(goals)
    if problem.planner.lower() in ("rrtstar", "informedrrtstar", "bitstar", "prmstar"):
        pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = _make_planner(og, si, problem.planner, problem.range_mm)
    planner.setProblemDefinition(pdef)
    planner.setup()
    status = planner.solve(float(problem.time_s))
    found = bool(pdef.hasExactSolution()) and "Exact" in str(status)
    pts = np.zeros((0, 3))
    gi = -1
    if found:
        path = pdef.getSolutionPath()
        simp = og.PathSimplifier(si)
        simp.simplify(path, float(problem.simplify_s))
        pts = np.array([[s[0], s[1], s[2]] for s in path.getStates()], dtype=float)
        gi = int(np.argmin(np.linalg.norm(np.atleast_2d(problem.goals_mm) - pts[-1], axis=1)))
    out = SearchResult(
        found=found,
        points_mm=pts,
        goal_index=gi,
        time_s=time.perf_counter() - t0,
        states_checked=checked[0],
        rejected_mm=np.array(rejected, dtype=float).reshape(-1, 3),
        planner=problem.planner,
    )
    # break the callback's reference cycle before the OMPL objects go
    si.setStateValidityChecker(lambda s: True)
    return out
