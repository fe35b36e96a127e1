"""``onwing recover --journal FILE``: after a crash, attach to the pack and retract along the journal.

The run's journal holds every setpoint the executive sent. Recovery connects to the pack (it
held the arm when its watchdog lost the executive), shows the situation (the run and how it
ended, the pack's state and faults, the measured insertion, the estimated shape, the journal's
last steps, the plan), and, when the operator confirms (``--yes`` for scripts), sends the
recorded setpoints back in reverse order at the tick rate they were sent at, from the one at
the measured feed down to the first (see :func:`executive.recovery.retract_order`): the arm
leaves the engine along the path it came in by. The retraction is a run like any other: a
one-skill tree (``replay_setpoints``, :mod:`skills.behaviours.replay_setpoints`, fed the
retract order) ticked by the executive (:class:`executive.runner.Executive`) under the same
safety layer, with its journal (in memory); the measured body's drift from the way-in path is
the skill's guard (:class:`executive.recovery.DriftGuard`), held within the same bound as
tip-following's (``--drift-limit-mm``, default tip_follow's ``drift_limit_mm`` default). At the end, or
on any stop or Ctrl-C, the arm holds.

The journal is read before anything connects: a run that ended (its journal has the outcome)
with the arm commanded back home (its last setpoint at feed 0) has nothing to recover (exit 0);
a run that ended on the embedded simulated pack left no pack to attach to (the simulator stops
with ``onwing run``; exit 1) unless ``--connect`` names one. Exit 0 retracted or nothing to
recover; 1 refused, stopped or no pack; 2 bad arguments or a missing, unreadable or foreign
journal; 130 interrupted.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from executive.packlink import PackLink
    from executive.recovery import DriftGuard, JournalPlan, Setpoint
    from executive.runner import Executive, RunResult
    from skills.models.arm import Arm
    from skills.models.insertion import ShapeEstimate
    from skills.pack.protocol import Telemetry


def default_drift_limit_mm() -> float:
    """The drift bound when the option names none: tip_follow's ``drift_limit_mm`` default, mm
    (the same bound the way in was held to)."""
    from skills.behaviours.tip_follow import NAVIGATION_GUARDS

    return float(next(p.default for p in NAVIGATION_GUARDS if p.name == "drift_limit_mm"))


#: measured shape checked against the way-in path every this many steps
DRIFT_CHECK_EVERY = 5
#: the pack's watchdog is fed at least this often, s
HEARTBEAT_S = 0.1
#: a last commanded feed at most this deep counts as the arm back home, mm (retract_order's tolerance)
HOME_FEED_MM = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing recover``."""
    parser.add_argument("--journal", type=Path, required=True, help="the run's journal (runs/<mission>-<time>/journal.jsonl)")
    parser.add_argument("--connect", default=None, metavar="ENDPOINT", help="router endpoint (default: the one in the journal)")
    parser.add_argument("--id", default=None, dest="robot_id", help="robot id (default: the one in the journal)")
    parser.add_argument("--clock", default=None, help="lockstep, realtime or xN (default: the journal's)")
    parser.add_argument("--yes", action="store_true", help="retract without asking")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the pack")
    parser.add_argument(
        "--drift-limit-mm",
        type=float,
        default=None,
        help="stop if the body drifts more than this from the way-in path, mm (default: tip_follow's drift_limit_mm default)",
    )
    parser.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh JSON5 client config (credentials, TLS)")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def plan_from_journal(records: list[dict[str, Any]]) -> tuple[dict[str, Any], list[tuple[list[float], float]]]:
    """(run info, accepted setpoints (spools, feed) in the order sent) from journal records."""
    from executive.recovery import plan_from_records

    plan = plan_from_records(records)
    return plan.info, [(list(sp.spools_mm), sp.feed_mm) for sp in plan.setpoints]


def start_index(setpoints: list[tuple[list[float], float]], feed_mm: float) -> int:
    """The last recorded setpoint at or below the measured feed (the arm is at most there)."""
    best = 0
    for i, (_sp, f) in enumerate(setpoints):
        if f <= feed_mm + 0.5:
            best = i
    return best


def _arm(info: dict[str, Any]) -> Arm:
    from skills.models.arm import Arm

    if info.get("file"):
        try:
            from executive.mission import check_mission

            m, _errs = check_mission(info["file"])
            if m is not None:
                return m.arm
        except Exception:  # noqa: BLE001 - the mission file may have moved: the shipped robot then
            pass
    return Arm.default()


def main(args: argparse.Namespace) -> int:
    """Attach, show, confirm, retract."""
    from executive import recovery as R
    from executive.packlink import PackLink
    from skills.pack.link import LinkError

    try:
        records, torn = R.load_journal(args.journal)
    except R.JournalError as exc:
        _say(f"onwing recover: {exc}")
        return 2
    plan = R.plan_from_records(records, torn)
    checked = _check_arguments(args, plan)
    if isinstance(checked, int):
        return checked
    ended = _ended_run(args, plan, records)
    if ended is not None:
        return ended
    connect, robot_id, clock_mode, drift_limit = checked
    try:
        link = PackLink(connect, robot_id, zenoh_config_file=args.zenoh_config)
    except (LinkError, ValueError) as exc:
        _say(f"onwing recover: cannot connect to {connect}: {exc}")
        return 1
    try:
        tel = _attach(link, robot_id, connect, args.timeout)
        if tel is None:
            return 1
        arm = _arm(plan.info)
        order = R.retract_order(plan.setpoints, tel.drum_feed_mm)
        guard = R.DriftGuard(arm, plan.setpoints, drift_limit)
        drift0, _why = guard.check(tel)
        _show(args.journal, plan, robot_id, connect, tel, guard.estimate(tel), drift0, order, drift_limit)
        if tel.state in ("fault", "estop"):
            _say("onwing recover: the pack is latched in " + tel.state + ": clear the cause and reset it first; the arm holds")
            return 1
        if drift0 > drift_limit:
            _say(
                f"onwing recover: the body is {drift0:.1f} mm off the way-in path (limit {drift_limit:g} mm): retract by hand; the arm holds"
            )
            return 1
        if not _confirmed(args.yes, link):
            return 1
        return _retract(link, arm, order, guard, clock_mode, plan.info, robot_id)
    finally:
        link.close()


def _check_arguments(args: argparse.Namespace, plan: JournalPlan) -> tuple[str, str, str, float] | int:
    """(endpoint, robot id, clock mode, drift limit mm) from the options and the journal, or the exit code of a refusal."""
    import numpy as np

    from executive.clock import parse_clock_mode
    from skills.pack import netconfig

    info = plan.info
    connect = args.connect or info.get("connect")
    robot_id = args.robot_id or info.get("robot_id") or "r1"
    clock_mode = args.clock or info.get("clock") or "lockstep"
    try:
        parse_clock_mode(clock_mode)
        if connect:
            netconfig.check_endpoint(connect)
    except ValueError as exc:
        _say(f"onwing recover: {exc}")
        return 2
    if args.drift_limit_mm is not None and not (np.isfinite(args.drift_limit_mm) and args.drift_limit_mm > 0):
        _say(f"onwing recover: --drift-limit-mm must be a positive number of mm, not {args.drift_limit_mm}")
        return 2
    if not connect:
        _say("onwing recover: the journal names no router endpoint: give --connect ENDPOINT")
        return 2
    if not plan.setpoints:
        _say(f"onwing recover: {args.journal} holds no accepted setpoint: nothing to retract along")
        return 1
    return connect, robot_id, clock_mode, args.drift_limit_mm or default_drift_limit_mm()


def _ended_run(args: argparse.Namespace, plan: JournalPlan, records: list[dict[str, Any]]) -> int | None:
    """The exit code when the journal alone says there is nothing to do (said why), else None.

    A run with an outcome ended under the executive's control: if its last setpoint put the arm
    back at feed ~0 there is nothing to retract; if its pack was the embedded simulator, that
    pack stopped with ``onwing run`` and nothing can be attached (unless ``--connect`` names one).
    """
    outcome = plan.info.get("outcome")
    if not outcome:
        return None  # the executive crashed: the pack may hold the arm anywhere
    last = plan.setpoints[-1]
    run = f"the run {plan.info.get('mission') or args.journal.stem!r} ended ({outcome}"
    run += f": {plan.info['reason']})" if plan.info.get("reason") else ")"
    if last.feed_mm <= HOME_FEED_MM:
        print(
            f"onwing recover: nothing to recover: {run} with the arm commanded back to feed {last.feed_mm:.1f} mm "
            f"(the journal's last setpoint, tick {last.tick})"
        )
        return 0
    embedded = any(r.get("kind") == "mission" and r.get("embedded") for r in records)
    if embedded and not args.connect:
        _say(
            f"onwing recover: {run} with the arm last commanded to feed {last.feed_mm:.1f} mm, on the embedded simulated pack, "
            "which stopped with `onwing run`: there is no pack to attach to (for a pack that still runs, give --connect ENDPOINT)"
        )
        return 1
    return None


def _attach(link: PackLink, robot_id: str, connect: str, timeout_s: float) -> Telemetry | None:
    """The pack's telemetry once it answers (None, said why, when it does not)."""
    from skills.pack.link import LinkError

    if not link.wait_alive(timeout_s):
        _say(f"onwing recover: no pack {robot_id!r} answers at {connect} within {timeout_s:g} s")
        return None
    try:
        tel = link.state().telemetry
    except LinkError as exc:
        _say(f"onwing recover: the pack does not answer: {exc}")
        return None
    if tel is None:
        _say("onwing recover: the pack sent no telemetry")
    return tel


def _show(
    journal: Path,
    plan: JournalPlan,
    robot_id: str,
    connect: str,
    tel: Telemetry,
    est: ShapeEstimate,
    drift0: float,
    order: list[Setpoint],
    drift_limit: float,
) -> None:
    """The situation screen: the run, the pack, the arm and its shape, the journal's last steps, the plan."""
    import numpy as np

    from executive import recovery as R

    info = plan.info
    bends = np.degrees(np.hypot(est.q[:, 0], est.q[:, 1]))
    print(
        f"run      {info.get('mission', '?')} ({journal.name}): outcome {info.get('outcome') or 'none (the executive crashed)'}"
        + (f": {info['reason']}" if info.get("reason") else "")
    )
    if info.get("active"):
        print(f"active   {info['active']} (running at the last tree transition journaled)")
    print(f"pack     {robot_id} at {connect}: state {tel.state}" + (f", faults: {'; '.join(tel.faults)}" if tel.faults else ", no faults"))
    print(f"arm      insertion {tel.drum_feed_mm:.1f} mm measured (last commanded {plan.setpoints[-1].feed_mm:.1f} mm)")
    print(
        f"shape    tip at ({est.backbone_mm[-1][0]:.1f}, {est.backbone_mm[-1][1]:.1f}, {est.backbone_mm[-1][2]:.1f}) mm; largest section bend {bends.max():.1f} deg "
        f"(section {int(bends.argmax()) + 1}); drift from the way-in path {drift0:.2f} mm"
    )
    print(
        f"journal  {plan.n_records} records"
        + (f" ({plan.torn_lines} unreadable line(s) skipped)" if plan.torn_lines else "")
        + "; last steps:"
    )
    for r in plan.last_records:
        print("  " + R.describe_record(r))
    print(
        f"plan     retract along {len(order)} recorded setpoints from feed {order[0].feed_mm:.1f} mm to {order[-1].feed_mm:.1f} mm "
        f"at {info['tick_hz']:g} Hz; drift limit {drift_limit:g} mm"
    )


def _confirmed(yes: bool, link: PackLink) -> bool:
    """``--yes``, or the operator's "yes" on the terminal; otherwise said why (the arm holds)."""
    if yes:
        return True
    if not sys.stdin.isatty():
        _say("onwing recover: confirm with --yes (no terminal to ask on); the arm holds")
        return False
    ans = input("retract now? (yes/no) ").strip().lower()
    if ans not in ("y", "yes"):
        _say("onwing recover: not confirmed; the arm holds")
        link.hold()
        return False
    return True


def _retract(
    link: PackLink, arm: Arm, order: list[Setpoint], guard: DriftGuard, clock_mode: str, info: dict[str, Any], robot_id: str
) -> int:
    """Run the retract order through the executive (the replay skill, the safety layer); the exit code."""
    from executive.clock import MissionClock
    from executive.runner import Executive
    from executive.safety import SafetyLimits, SafetyMonitor
    from skills.behaviours.replay_setpoints import GUARD_KEY, SETPOINTS_KEY, RecordedSetpoints, ReplaySetpoints

    clock = MissionClock(clock_mode, info["tick_hz"], source=link.pack_time_s)
    safety = SafetyMonitor(SafetyLimits(tension_limit_n=arm.cable.tension_limit_n), lockstep=clock.lockstep, factor=clock.factor or 1.0)
    skill = ReplaySetpoints("retract_along_journal", guard_key=GUARD_KEY, guard_every=DRIFT_CHECK_EVERY)
    ex = Executive(
        skill,
        link,
        clock,
        mission_name=f"recover {info.get('mission') or ''}".rstrip(),
        robot_id=robot_id,
        safety=safety,
        arm=arm,
        blackboard={SETPOINTS_KEY: RecordedSetpoints((sp.spools_mm, sp.feed_mm) for sp in order), GUARD_KEY: guard},
        heartbeat_s=HEARTBEAT_S,
    )
    result = _run_abortable(ex)
    for rec in ex.journal.records:
        if rec["kind"] == "warning" and str(rec.get("text", "")).startswith("hold failed"):
            _say(f"onwing recover: {rec['text']}")
    if result.outcome == "aborted":
        _say("onwing recover: interrupted; the arm holds")
        return 130
    if result.outcome != "succeeded":
        why = skill.failure_reason if result.outcome == "failed" and skill.failure_reason else result.reason
        _say(f"onwing recover: stopped: {why}; the arm holds")
        return 1
    t = link.latest()
    print(
        f"done     feed {t.drum_feed_mm:.1f} mm; largest drift from the way-in path {guard.max_mm:.2f} mm; the arm holds"
        if t is not None
        else "done     the arm holds"
    )
    return 0


def _run_abortable(ex: Executive) -> RunResult:
    """``ex.run()`` with Ctrl-C aborting the run (the executive halts the skill and holds the arm)."""
    if threading.current_thread() is not threading.main_thread():
        return ex.run()  # signal handlers belong to the main thread: the caller's own handling applies
    old = signal.signal(signal.SIGINT, lambda *_: ex.post("abort", operator="Ctrl-C"))
    try:
        return ex.run()
    finally:
        signal.signal(signal.SIGINT, old)
