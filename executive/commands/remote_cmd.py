"""``onwing remote``: the operator's client to a running executive over Zenoh.

``onwing remote [--connect ENDPOINT] [--id r1] status|pause|resume|abort|step|nudge``
(``nudge --yaw-deg D --pitch-deg D`` steers the tip in endoscope mode; each axis is clipped to
the running skill's ``max_nudge_deg`` and the answer says the angles applied). Exit codes: 0
done, 1 refused (the reason is printed), 2 no executive answered or bad arguments.

``onwing remote --connect ENDPOINT list`` shows every robot present, from any router of a mesh:
its id, whether its pack and its executive are up (liveliness), the arm its pack drives
(sections, spools, cables: the pack's describe token), and its executive's mission, state,
running skill, tick and mission time (``--id`` is not used). Exit 0, also when none is there.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

COMMANDS = ("status", "pause", "resume", "abort", "step", "nudge", "list")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing remote``."""
    parser.add_argument("command", choices=COMMANDS, help="what to ask the executive (list: every robot present)")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh router endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--id", default="r1", dest="robot_id", help="robot id (default r1)")
    parser.add_argument(
        "--yaw-deg", type=float, default=0.0, help="nudge: change of tip heading about +z, deg (clipped to the skill's max_nudge_deg)"
    )
    parser.add_argument(
        "--pitch-deg", type=float, default=0.0, help="nudge: change of tip heading about +y, deg (clipped to the skill's max_nudge_deg)"
    )
    parser.add_argument("--operator", default="", help="name recorded in the journal")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the reply")
    parser.add_argument("--json", action="store_true", help="print the reply as JSON")
    parser.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help="zenoh JSON5 client config (credentials, TLS), e.g. deploy/secure/clients/operator.json5",
    )


def main(args: argparse.Namespace) -> int:
    """Send one command and print the reply."""
    import getpass

    from executive.packlink import LinkError, open_session
    from executive.remote import send_command
    from skills.pack import netconfig
    from skills.pack.protocol import Keys

    try:
        Keys(args.robot_id)
        netconfig.check_endpoint(args.connect)
    except ValueError as exc:
        print(f"onwing remote: {exc}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.yaw_deg) and math.isfinite(args.pitch_deg)):
        print("onwing remote: --yaw-deg and --pitch-deg must be finite", file=sys.stderr)
        return 2
    operator = args.operator or getpass.getuser()
    try:
        session = open_session(netconfig.client_config([args.connect]), args.zenoh_config)
    except (LinkError, ValueError) as exc:
        print(f"onwing remote: {exc}", file=sys.stderr)
        return 2
    if args.command == "list":
        try:
            return _list(session, args)
        finally:
            session.close()
    try:
        reply = send_command(
            session,
            args.robot_id,
            args.command,
            yaw_rad=math.radians(args.yaw_deg),
            pitch_rad=math.radians(args.pitch_deg),
            operator=operator,
            timeout_s=args.timeout,
        )
    finally:
        session.close()
    if reply is None:
        print(f"onwing remote: no executive answered for robot {args.robot_id!r} at {args.connect}", file=sys.stderr)
        return 2
    if args.json:
        import msgspec

        print(json.dumps(msgspec.to_builtins(reply), indent=2))
    elif reply.status is not None:
        st = reply.status
        print(f"mission {st.mission!r} on {st.robot_id}: {st.state}, tick {st.tick}, t = {st.sim_time_s:.2f} s")
        if st.active_path:
            print(f"  active: {'/'.join(st.active_path)}")
        if st.reason:
            print(f"  reason: {st.reason}")
        for k, v in sorted(st.blackboard.items()):
            print(f"  {k} = {v}")
    elif reply.ok and args.command == "nudge":
        what = reply.note or f"asked yaw {args.yaw_deg:+.1f} deg, pitch {args.pitch_deg:+.1f} deg"
        print(f"nudge: ok, {what} (executive {reply.state})")
    elif reply.ok:
        print(f"{args.command}: ok (executive {reply.state})")
    else:
        print(f"{args.command} refused: {reply.error} (executive {reply.state})", file=sys.stderr)
    return 0 if reply.ok else 1


def _list(session: object, args: argparse.Namespace) -> int:
    """Print the fleet: one line a robot."""
    import msgspec

    from executive.remote import list_robots

    robots = list_robots(session, timeout_s=args.timeout)  # type: ignore[arg-type]
    if args.json:
        print(json.dumps(msgspec.to_builtins(robots), indent=2))
        return 0
    if not robots:
        print(f"no robot at {args.connect} (no pack or executive liveliness token)")
        return 0
    rows = [("robot", "pack", "arm", "executive", "mission", "state", "skill", "tick", "time s")]
    for r in robots:
        arm = f"{r.sections} sections, {r.spools} spools, {r.cables} cables" if r.sections is not None else ("?" if r.pack else "-")
        st = r.status
        rows.append(
            (
                r.robot_id,
                "up" if r.pack else "-",
                arm,
                "up" if r.executive else "-",
                st.mission if st else "-",
                (st.state + (f" ({st.reason})" if st.reason else "")) if st else "-",
                st.active_path[-1] if st and st.active_path else "-",
                str(st.tick) if st else "-",
                f"{st.sim_time_s:.2f}" if st else "-",
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
    return 0
