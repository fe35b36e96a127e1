"""``onwing recover --journal FILE``: after a crash, attach to the pack and retract along the journal.

The run's journal holds every setpoint the executive sent. Recovery connects to the pack (it
held the arm when its watchdog lost the executive), shows the situation (the run and how it
ended, the pack's state and faults, the measured insertion, the estimated shape, the journal's
last steps, the plan), and, when the operator confirms (``--yes`` for scripts), sends the
recorded setpoints back in reverse order at the tick rate they were sent at, from the one at
the measured feed down to the first (see :func:`executive.recovery.retract_order`): the arm
leaves the engine along the path it came in by. The safety layer checks every step and the
measured body's drift from the way-in path is held within the same bound as tip-following's
(``--drift-limit-mm``, default the tip_follow default, 10 mm); at the end, or on any stop or
Ctrl-C, the arm holds. Exit 0 retracted; 1 refused, stopped or no pack; 2 bad arguments or a
missing, unreadable or foreign journal.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import Any

#: the drift bound when neither the option nor the mission names one (tip_follow's default), mm
DEFAULT_DRIFT_LIMIT_MM = 10.0
#: measured shape checked against the way-in path every this many steps
DRIFT_CHECK_EVERY = 5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing recover``."""
    parser.add_argument("--journal", type=Path, required=True, help="the run's journal (runs/<mission>-<time>.jsonl)")
    parser.add_argument("--connect", default=None, metavar="ENDPOINT", help="router endpoint (default: the one in the journal)")
    parser.add_argument("--id", default=None, dest="robot_id", help="robot id (default: the one in the journal)")
    parser.add_argument("--clock", default=None, help="lockstep, realtime or xN (default: the journal's)")
    parser.add_argument("--yes", action="store_true", help="retract without asking")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the pack")
    parser.add_argument(
        "--drift-limit-mm", type=float, default=None, help="stop if the body drifts more than this from the way-in path (default 10)"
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


def _arm(info: dict[str, Any]) -> Any:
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


def main(args: argparse.Namespace) -> int:  # noqa: C901 - the steps of a recovery, in order
    """Attach, show, confirm, retract."""
    import numpy as np

    from executive import recovery as R
    from executive.clock import MissionClock, parse_clock_mode
    from executive.packlink import PackLink
    from executive.safety import SafetyLimits, SafetyMonitor
    from skills.models.insertion import SpoolShapeEstimator
    from skills.pack import netconfig
    from skills.pack.link import LinkError

    try:
        records, torn = R.load_journal(args.journal)
    except R.JournalError as exc:
        _say(f"onwing recover: {exc}")
        return 2
    plan = R.plan_from_records(records, torn)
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
    drift_limit = args.drift_limit_mm or DEFAULT_DRIFT_LIMIT_MM
    try:
        link = PackLink(connect, robot_id, zenoh_config_file=args.zenoh_config)
    except (LinkError, ValueError) as exc:
        _say(f"onwing recover: cannot connect to {connect}: {exc}")
        return 1
    try:
        if not link.wait_alive(args.timeout):
            _say(f"onwing recover: no pack {robot_id!r} answers at {connect} within {args.timeout:g} s")
            return 1
        try:
            tel = link.state().telemetry
        except LinkError as exc:
            _say(f"onwing recover: the pack does not answer: {exc}")
            return 1
        if tel is None:
            _say("onwing recover: the pack sent no telemetry")
            return 1
        arm = _arm(info)
        order = R.retract_order(plan.setpoints, tel.drum_feed_mm)
        path_feeds, path_pts = R.tip_path_mm(arm, plan.setpoints)
        estimator = SpoolShapeEstimator(arm)
        est = estimator.estimate(np.asarray(tel.spool_pos_mm, dtype=float), tel.drum_feed_mm)
        drift0 = R.drift_from_path_mm(path_feeds, path_pts, R.exposed_body_mm(est), tel.drum_feed_mm)
        bends = np.degrees(np.hypot(est.q[:, 0], est.q[:, 1]))
        print(
            f"run      {info.get('mission', '?')} ({args.journal.name}): outcome {info.get('outcome') or 'none (the executive crashed)'}"
            + (f": {info['reason']}" if info.get("reason") else "")
        )
        if info.get("active"):
            print(f"active   {info['active']} (running at the last tree transition journaled)")
        print(
            f"pack     {robot_id} at {connect}: state {tel.state}" + (f", faults: {'; '.join(tel.faults)}" if tel.faults else ", no faults")
        )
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
        if tel.state in ("fault", "estop"):
            _say("onwing recover: the pack is latched in " + tel.state + ": clear the cause and reset it first; the arm holds")
            return 1
        if drift0 > drift_limit:
            _say(
                f"onwing recover: the body is {drift0:.1f} mm off the way-in path (limit {drift_limit:g} mm): retract by hand; the arm holds"
            )
            return 1
        if not args.yes:
            if not sys.stdin.isatty():
                _say("onwing recover: confirm with --yes (no terminal to ask on); the arm holds")
                return 1
            ans = input("retract now? (yes/no) ").strip().lower()
            if ans not in ("y", "yes"):
                _say("onwing recover: not confirmed; the arm holds")
                link.hold()
                return 1
        clock = MissionClock(clock_mode, info["tick_hz"], source=link.pack_time_s)
        safety = SafetyMonitor(SafetyLimits(tension_limit_n=arm.cable.tension_limit_n), lockstep=clock.lockstep, factor=clock.factor or 1.0)
        max_drift = drift0

        def check_drift() -> str:
            nonlocal max_drift
            t = link.latest()
            if t is None:
                return ""
            body = R.exposed_body_mm(estimator.estimate(np.asarray(t.spool_pos_mm, dtype=float), t.drum_feed_mm))
            d = R.drift_from_path_mm(path_feeds, path_pts, body, t.drum_feed_mm)
            max_drift = max(max_drift, d)
            return (
                f"the body drifted {d:.1f} mm from the way-in path at feed {t.drum_feed_mm:.1f} mm (limit {drift_limit:g} mm)"
                if d > drift_limit
                else ""
            )

        def beat() -> None:
            # a late reply only warns: a pack that stopped answering is caught by the safety check
            with contextlib.suppress(LinkError):
                link.maybe_heartbeat(0.1)

        def stop(why: str) -> int:
            _say(f"onwing recover: stopped: {why}; the arm holds")
            if link.alive():
                try:
                    link.hold()
                except LinkError as exc:
                    _say(f"onwing recover: hold failed: {exc}")
            return 1

        try:
            for i, sp in enumerate(order):
                why = safety.check(link) or (check_drift() if i % DRIFT_CHECK_EVERY == 0 else "")
                if why:
                    return stop(why)
                link.setpoint(sp.spools_mm, sp.feed_mm)
                beat()
                if clock.lockstep:
                    link.advance(clock.tick_period_s)
                else:
                    clock.wait_next_tick()
            target = order[-1].feed_mm
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline:
                t = link.latest()
                if (
                    t is not None
                    and abs(t.drum_feed_mm - target) < 0.5
                    and max(abs(a - b) for a, b in zip(t.spool_pos_mm, order[-1].spools_mm)) < 0.5
                ):
                    break
                why = safety.check(link) or check_drift()
                if why:
                    return stop(why)
                beat()
                if clock.lockstep:
                    link.advance(clock.tick_period_s)
                else:
                    time.sleep(clock.tick_period_s)
            else:
                return stop(f"the arm did not reach feed {target:.1f} mm within 120 s")
            why = check_drift()
            if why:
                return stop(why)
            link.hold()
        except KeyboardInterrupt:
            if link.alive():
                link.hold()
            _say("onwing recover: interrupted; the arm holds")
            return 130
        except LinkError as exc:
            return stop(str(exc))
        t = link.latest()
        print(
            f"done     feed {t.drum_feed_mm:.1f} mm; largest drift from the way-in path {max_drift:.2f} mm; the arm holds"
            if t is not None
            else "done     the arm holds"
        )
        return 0
    finally:
        link.close()
