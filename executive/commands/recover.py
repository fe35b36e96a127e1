"""``onwing recover --journal FILE``: after a crash, attach to the pack and retract along the journal.

The run's journal holds every setpoint the executive sent. Recovery connects to the pack
(it held the arm when its watchdog lost the executive), shows where the arm is against the
journal, and, when the operator confirms, sends the recorded setpoints back in reverse order
at the tick rate they were sent at, from the one nearest the measured feed down to the first:
the arm leaves the engine along the path it came in by. The safety layer checks every step;
at the end (or on Ctrl-C, or any stop) the arm holds. Exit 0 retracted, 1 refused or stopped,
2 bad arguments or an unreadable journal.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing recover``."""
    parser.add_argument("--journal", type=Path, required=True, help="the run's journal (runs/<mission>-<time>.jsonl)")
    parser.add_argument("--connect", default=None, metavar="ENDPOINT", help="router endpoint (default: the one in the journal)")
    parser.add_argument("--id", default=None, dest="robot_id", help="robot id (default: the one in the journal)")
    parser.add_argument("--clock", default=None, help="lockstep, realtime or xN (default: the journal's)")
    parser.add_argument("--yes", action="store_true", help="retract without asking")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the pack")
    parser.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh JSON5 client config (credentials, TLS)")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def plan_from_journal(records: list[dict[str, Any]]) -> tuple[dict[str, Any], list[tuple[list[float], float]]]:
    """(run info, accepted setpoints in the order sent) from journal records."""
    info: dict[str, Any] = {"tick_hz": 50.0}
    setpoints: list[tuple[list[float], float]] = []
    for r in records:
        k = r.get("kind")
        if k == "mission":
            info["connect"] = r.get("connect")
            info["file"] = r.get("file")
        elif k == "start":
            info.update(robot_id=r.get("robot_id"), clock=r.get("clock"), tick_hz=float(r.get("tick_hz") or 50.0), mission=r.get("mission"))
        elif k == "outcome":
            info["outcome"] = r.get("outcome")
            info["reason"] = r.get("reason")
        elif k == "cmd" and r.get("command") == "setpoint" and r.get("ok"):
            sp, feed = r.get("spools_mm"), r.get("drum_feed_mm")
            if isinstance(sp, list) and len(sp) == 24 and isinstance(feed, int | float):
                setpoints.append(([float(x) for x in sp], float(feed)))
    return info, setpoints


def start_index(setpoints: list[tuple[list[float], float]], feed_mm: float) -> int:
    """The last recorded setpoint at or below the measured feed (the arm is at most there)."""
    best = 0
    for i, (_sp, f) in enumerate(setpoints):
        if f <= feed_mm + 0.5:
            best = i
    return best


def main(args: argparse.Namespace) -> int:  # noqa: C901 - the steps of a recovery, in order
    """Attach, show, confirm, retract."""
    from executive.clock import MissionClock, parse_clock_mode
    from executive.journal import read_journal
    from executive.packlink import PackLink
    from executive.safety import SafetyLimits, SafetyMonitor
    from skills.link import LinkError

    try:
        records = read_journal(args.journal)
    except OSError as exc:
        _say(f"onwing recover: cannot read {args.journal}: {exc}")
        return 2
    info, setpoints = plan_from_journal(records)
    connect = args.connect or info.get("connect")
    robot_id = args.robot_id or info.get("robot_id") or "r1"
    clock_mode = args.clock or info.get("clock") or "lockstep"
    try:
        parse_clock_mode(clock_mode)
    except ValueError as exc:
        _say(f"onwing recover: {exc}")
        return 2
    if not connect:
        _say("onwing recover: the journal names no router endpoint: give --connect ENDPOINT")
        return 2
    if not setpoints:
        _say(f"onwing recover: {args.journal} holds no accepted setpoint: nothing to retract along")
        return 1
    try:
        link = PackLink(connect, robot_id, zenoh_config_file=args.zenoh_config)
    except (LinkError, ValueError) as exc:
        _say(f"onwing recover: cannot connect to {connect}: {exc}")
        return 1
    try:
        if not link.wait_alive(args.timeout):
            _say(f"onwing recover: no pack {robot_id!r} answers at {connect}")
            return 1
        tel = link.state().telemetry
        if tel is None:
            _say("onwing recover: the pack sent no telemetry")
            return 1
        k = start_index(setpoints, tel.drum_feed_mm)
        print(
            f"run      {info.get('mission', '?')} ({args.journal.name}); outcome {info.get('outcome') or 'none (crashed)'}"
            + (f": {info['reason']}" if info.get("reason") else "")
        )
        print(f"pack     {robot_id} at {connect}: state {tel.state}" + (f", faults: {'; '.join(tel.faults)}" if tel.faults else ""))
        print(f"arm      feed {tel.drum_feed_mm:.1f} mm measured; journal: {len(setpoints)} setpoints, last feed {setpoints[-1][1]:.1f} mm")
        print(f"plan     retract along {k + 1} recorded setpoints from feed {setpoints[k][1]:.1f} mm to {setpoints[0][1]:.1f} mm")
        if tel.state in ("fault", "estop"):
            _say("onwing recover: the pack is latched in " + tel.state + ": clear the cause and reset it first")
            return 1
        if not args.yes:
            if not sys.stdin.isatty():
                _say("onwing recover: confirm with --yes (no terminal to ask on)")
                return 1
            ans = input("retract now? (yes/no) ").strip().lower()
            if ans not in ("y", "yes"):
                _say("onwing recover: not confirmed; the arm holds")
                link.hold()
                return 1
        arm_limit = None
        try:
            from skills.arm import Arm

            if info.get("file"):
                from executive.mission import check_mission

                m, _errs = check_mission(info["file"])
                arm_limit = m.arm.cable.tension_limit_n if m is not None else None
            if arm_limit is None:
                arm_limit = Arm.default().cable.tension_limit_n
        except Exception:  # noqa: BLE001 - fall back to no tension limit beyond the pack's own
            arm_limit = None
        clock = MissionClock(clock_mode, info["tick_hz"], source=link.pack_time_s)
        safety = SafetyMonitor(SafetyLimits(tension_limit_n=arm_limit), lockstep=clock.lockstep, factor=clock.factor or 1.0)
        try:
            for i in range(k, -1, -1):
                why = safety.check(link)
                if why:
                    _say(f"onwing recover: stopped: {why}")
                    if link.alive():
                        link.hold()
                    return 1
                sp, feed = setpoints[i]
                link.setpoint(sp, feed)
                link.maybe_heartbeat(0.1)
                if clock.lockstep:
                    link.advance(clock.tick_period_s)
                else:
                    clock.wait_next_tick()
            target = setpoints[0][1]
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline:
                t = link.latest()
                if t is not None and abs(t.drum_feed_mm - target) < 0.5:
                    break
                link.maybe_heartbeat(0.1)
                if clock.lockstep:
                    link.advance(clock.tick_period_s)
                else:
                    time.sleep(clock.tick_period_s)
            link.hold()
        except KeyboardInterrupt:
            if link.alive():
                link.hold()
            _say("onwing recover: interrupted; the arm holds")
            return 130
        except LinkError as exc:
            _say(f"onwing recover: stopped: {exc}")
            return 1
        t = link.latest()
        print(f"done     feed {t.drum_feed_mm:.1f} mm; the arm holds" if t is not None else "done")
        return 0
    finally:
        link.close()
