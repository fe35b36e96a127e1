"""Path planning through the engine model: world + arm + target -> a followable path and a report.

``plan_path(world, arm, target, options)`` (:mod:`skills.planning.planner`) searches with OMPL,
rounds and smooths with CasADi, and checks the whole tapered body's clearance over the
insertion and, with :class:`skills.solvers.tip_follower.TipFollower`, the tip-following drift.
Targets are given the way an operator thinks of them (:mod:`skills.planning.targets`).
``docs/planning.md`` describes the method and its figures.
"""

from skills.planning.planner import FAILURES, PlanOptions, PlanReport, PlanResult, insertion_clearance, path_file_text, plan_path
from skills.planning.targets import BladeTarget, PoseTarget, Target, TargetError, goal_candidates, parse_target

__all__ = [
    "FAILURES",
    "BladeTarget",
    "PlanOptions",
    "PlanReport",
    "PlanResult",
    "PoseTarget",
    "Target",
    "TargetError",
    "goal_candidates",
    "insertion_clearance",
    "parse_target",
    "path_file_text",
    "plan_path",
]
