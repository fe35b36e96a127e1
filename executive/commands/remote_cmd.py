"""``onwing remote``: the operator's client to a running executive over Zenoh.

``onwing remote [--run DIR | --connect ENDPOINT] [--id r1] status|pause|resume|abort|step|nudge``
(``nudge --yaw-deg D --pitch-deg D`` steers the tip in endoscope mode; each axis is clipped to
the running skill's ``max_nudge_deg`` and the answer says the angles applied).

Where to connect: ``--run`` names a run's folder (its ``reach.json``, written by ``onwing
run``, gives the endpoint and robot id) or a folder of runs (the newest); without ``--run`` or
``--connect`` the newest run in ``runs/`` is used, and without one of those the router's
default ``tcp/127.0.0.1:7447``. A run whose journal has its outcome has ended: that is said at
once, nothing connects. When nothing answers, the message says what to check; an id nobody
answers to gets the ids that do.

Kept light on purpose (zenoh, msgspec and the protocol only; no numpy): a command answers
within half a second, start-up included (``bench/bench_remote.py``). Exit codes: 0 done,
1 refused (the reason is printed), 2 no executive answered or bad arguments.

``onwing remote --connect ENDPOINT list`` shows every robot present, from any router of a mesh:
its id, whether its pack and its executive are up (liveliness), the arm its pack drives
(sections, spools, cables: the pack's describe token), and its executive's mission, state,
running skill, tick and mission time (``--id`` is not used). Exit 0, also when none is there.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

COMMANDS = ("status", "pause", "resume", "abort", "step", "nudge", "list")
#: where ``onwing router`` listens by default, used when no run and no --connect say otherwise
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_ROBOT_ID = "r1"
#: where ``onwing run`` writes its runs by default (its --out)
DEFAULT_RUNS = Path("runs")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing remote``."""
    parser.add_argument("command", choices=COMMANDS, help="what to ask the executive (list: every robot present)")
    parser.add_argument(
        "--run",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"the run to reach: its folder (runs/<mission>-<time>/) or a folder of runs (the newest); default: the newest in {DEFAULT_RUNS}/",
    )
    parser.add_argument(
        "--connect",
        default=None,
        metavar="ENDPOINT",
        help=f"Zenoh router endpoint (default: the run's, else {DEFAULT_ENDPOINT})",
    )
    parser.add_argument("--id", default=None, dest="robot_id", help=f"robot id (default: the run's, else {DEFAULT_ROBOT_ID})")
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


def _pick_run(args: argparse.Namespace) -> tuple[Any, str]:
    """The run folder to reach (or None) and, when it cannot be used, why ("" when it can)."""
    from executive.journal import RunFolder, list_runs

    if args.run is None:
        if args.connect:
            return None, ""
        runs = [f for f in list_runs(DEFAULT_RUNS) if f.reach.is_file()]
        return (runs[-1] if runs else None), ""
    folder = RunFolder.of(args.run) if args.run.is_dir() else None
    if folder is not None and folder.path == args.run:
        return folder, ""
    runs = [f for f in list_runs(args.run) if f.reach.is_file()]
    if runs:
        return runs[-1], ""
    return None, f"--run {args.run}: no run there (a run's folder holds reach.json, which `onwing run` writes when it starts)"


def _ended_text(folder: Any, ended: dict[str, Any]) -> str:
    why = f": {ended['reason']}" if ended.get("reason") else ""
    return (
        f"the run {folder.path} has ended ({ended.get('outcome')}{why}); no executive serves it any more"
        f" (`onwing replay {folder.path}` shows it; `onwing run` starts a new one)"
    )


def _alive(pid: Any) -> bool | None:
    """Whether process ``pid`` is alive on this machine (None: cannot tell)."""
    if not isinstance(pid, int) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return None
    return True


def _what_to_check(folder: Any, reach: dict[str, Any] | None, endpoint: str) -> str:
    """What an operator should check when nothing answered at ``endpoint`` (the run's state when known)."""
    from executive.journal import run_ended

    if folder is None:
        return (
            f"is a router listening at {endpoint}? `onwing run` puts its own on a free port: use --run runs/<mission>-<time>/ "
            f"(its reach.json) or the endpoint `onwing run` printed"
        )
    ended = run_ended(folder)
    if ended is not None:
        return _ended_text(folder, ended)
    local = endpoint.split("/", 1)[-1].startswith(("127.", "localhost", "[::1]"))
    if reach and local and _alive(reach.get("pid")) is False:
        return (
            f"the run {folder.path} has no outcome and its process (pid {reach.get('pid')}) is gone: it crashed or was killed; "
            f"`onwing recover --journal {folder.journal}` retracts the arm"
        )
    creds = (
        f"; the run connects with {reach['zenoh_config']}: give your own client config with --zenoh-config"
        if reach and reach.get("zenoh_config")
        else ", and --zenoh-config if its router asks for credentials"
    )
    return (
        f"the run {folder.path} has not ended (no outcome in its journal): check that its `onwing run` is still going, "
        f"that {endpoint} is reachable from here{creds}"
    )


def _open(endpoint: str, config_file: str | None, timeout_s: float) -> Any:
    """A client session to ``endpoint`` (the pack link's module is not imported: it brings numpy)."""
    import zenoh

    from skills.pack import netconfig

    cfg = netconfig.client_config([endpoint], connect_timeout_ms=max(100, int(timeout_s * 1000)))
    conf = netconfig.zenoh_config(cfg, base_file=config_file)  # ValueError: a bad file
    try:
        return zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh raises a plain ZError
        raise ConnectionError(netconfig.zenoh_error_text(exc)) from None


def main(args: argparse.Namespace) -> int:  # noqa: C901 - where to connect, then what came back
    """Send one command and print the reply."""
    import getpass

    from executive.journal import read_reach, run_ended
    from executive.remote import executives_present, send_command
    from skills.pack import netconfig
    from skills.pack.protocol import Keys

    folder, why = _pick_run(args)
    if why:
        print(f"onwing remote: {why}", file=sys.stderr)
        return 2
    reach = read_reach(folder) if folder is not None else None
    endpoint = args.connect or (reach or {}).get("endpoint") or DEFAULT_ENDPOINT
    robot_id = args.robot_id or (reach or {}).get("robot_id") or DEFAULT_ROBOT_ID
    # never the run's own config: it holds the executive's credentials, an operator has their own
    zenoh_config = args.zenoh_config
    try:
        Keys(robot_id)
        netconfig.check_endpoint(endpoint)
    except ValueError as exc:
        print(f"onwing remote: {exc}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.yaw_deg) and math.isfinite(args.pitch_deg)):
        print("onwing remote: --yaw-deg and --pitch-deg must be finite", file=sys.stderr)
        return 2
    if folder is not None and args.command != "list":
        ended = run_ended(folder)
        if ended is not None:
            print(f"onwing remote: {_ended_text(folder, ended)}", file=sys.stderr)
            return 2
        if args.run is None:
            print(f"onwing remote: the newest run, {folder.path} ({endpoint}, robot {robot_id})", file=sys.stderr)
    operator = args.operator or getpass.getuser()
    t0 = time.monotonic()
    try:
        session = _open(endpoint, zenoh_config, args.timeout)
    except ValueError as exc:
        print(f"onwing remote: {exc}", file=sys.stderr)
        return 2
    except ConnectionError as exc:
        waited = time.monotonic() - t0
        print(
            f"onwing remote: nothing answered at {endpoint} within {waited:.1f} s ({exc}): {_what_to_check(folder, reach, endpoint)}",
            file=sys.stderr,
        )
        return 2
    if args.command == "list":
        try:
            return _list(session, args, endpoint)
        finally:
            session.close()
    present: list[str] = []
    try:
        reply = send_command(
            session,
            robot_id,
            args.command,
            yaw_rad=math.radians(args.yaw_deg),
            pitch_rad=math.radians(args.pitch_deg),
            operator=operator,
            timeout_s=args.timeout,
        )
        if reply is None:
            present = executives_present(session, timeout_s=min(1.0, args.timeout))
    finally:
        session.close()
    if reply is None:
        if present:
            there = f"the executives there are for: {', '.join(present)} (use --id {present[0]})"
        else:
            there = f"no executive is there at all: {_what_to_check(folder, reach, endpoint)}"
        print(f"onwing remote: no executive answered for robot {robot_id!r} at {endpoint}; {there}", file=sys.stderr)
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


def _list(session: object, args: argparse.Namespace, endpoint: str) -> int:
    """Print the fleet: one line a robot."""
    import msgspec

    from executive.remote import list_robots

    robots = list_robots(session, timeout_s=args.timeout)  # type: ignore[arg-type]
    if args.json:
        print(json.dumps(msgspec.to_builtins(robots), indent=2))
        return 0
    if not robots:
        print(f"no robot at {endpoint} (no pack or executive liveliness token)")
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
