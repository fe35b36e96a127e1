"""Retract: follow-the-leader backwards along the recorded insertion, so the arm leaves the way it came.

The path is the one the tip took on the way in (the recorded steps' tip targets, from the guide
exit). The drum feeds back one step at a time; at each feed f the same tip-following problem as
insertion puts the tip on the path at arc length f and the body on the path behind it, starting
from the current configuration (which may differ from the last recorded one, e.g. after
machining). So the drift bound of insertion holds on the way out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skills.models.arm import Arm
from skills.solvers.tip_follower import ExitTransform, FollowStep, TipFollower

__all__ = ["retract_steps", "iter_retract"]


def _record_path(insertion_record: Sequence[FollowStep]) -> np.ndarray:
    pts = [np.zeros(3)]
    for st in insertion_record:
        p = st.target_mm if st.target_mm is not None else st.tip_mm
        p = np.asarray(p, dtype=float)
        if np.linalg.norm(p - pts[-1]) > 1e-9:
            pts.append(p)
    return np.array(pts)


def iter_retract(
    arm: Arm,
    insertion_record: Sequence[FollowStep],
    q_now: Any = None,
    *,
    step_mm: float | None = None,
    exit_transform: ExitTransform = None,
    follower: TipFollower | None = None,
) -> Any:
    """Like :func:`retract_steps`, yielding each step as it is solved (a FIFO for on-the-fly actuation)."""
    good = [st for st in insertion_record if st.ok]
    if not good:
        return
    path = _record_path(good)
    f_end = float(good[-1].insertion_mm)
    if step_mm is None:
        ins = np.array([st.insertion_mm for st in good])
        step_mm = float(np.median(np.diff(ins))) if len(ins) > 1 else max(f_end, 1.0)
    tf = follower if follower is not None else TipFollower(arm, step_mm, exit_transform=exit_transform)
    n = int(np.ceil(f_end / step_mm - 1e-9))
    feeds = np.maximum(f_end - step_mm * np.arange(n + 1), 0.0)
    q0 = good[-1].q if q_now is None else np.asarray(q_now, dtype=float)
    yield from tf.follow_feeds(feeds, q0, path)


def retract_steps(
    arm: Arm,
    insertion_record: Sequence[FollowStep],
    q_now: Any = None,
    *,
    step_mm: float | None = None,
    exit_transform: ExitTransform = None,
    follower: TipFollower | None = None,
) -> list[FollowStep]:
    """Steps that retract the arm from its last recorded insertion back to feed 0.

    Args:
        arm: the robot.
        insertion_record: the insertion's steps (FollowStep), in order; failed steps are ignored.
        q_now: the current configuration (default the last recorded one).
        step_mm: feed per step (default the record's median step).
        exit_transform: the coil's exit error, as for :class:`TipFollower`.
        follower: a follower to reuse (its weights and tolerances).

    Returns:
        The steps in retract order (decreasing insertion, ending at 0). If a step cannot be
        solved the list ends with it (``ok`` False and the reason naming the step).
    """
    return list(iter_retract(arm, insertion_record, q_now, step_mm=step_mm, exit_transform=exit_transform, follower=follower))
