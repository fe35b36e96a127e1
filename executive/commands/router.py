"""``onwing router``: a Zenoh router (from the Python binding) where pack, executive and operators meet.

Zenoh peers do not relay for each other (zenoh >= 1.9), and with multicast scouting off
nobody finds anybody by chance: every onwing node is a client of one router. The router's
config file is zenoh's own JSON5 format, so the same file runs the standard ``zenohd
--config FILE`` (see ``deploy/router.json5``).

Examples::

    onwing router                                   # tcp/127.0.0.1:7447
    onwing router --listen tcp/127.0.0.1:7500
    onwing router --config deploy/router.json5      # endpoints, TLS, ACL from the file
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing router``."""
    parser.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, or the config file's)",
    )
    parser.add_argument("--config", metavar="FILE", help="zenoh JSON5 config file (the zenohd format); --listen overrides its endpoints")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")


def main(args: argparse.Namespace) -> int:
    """Run the router until SIGTERM or SIGINT. Exit code 0, or 2 for a bad config or a busy port."""
    import zenoh

    from skills import netconfig

    try:
        if args.config:
            overrides: dict[str, object] = {"mode": "router"}
            if args.listen:
                overrides["listen"] = {"endpoints": [netconfig.check_endpoint(e) for e in args.listen]}
            conf = netconfig.zenoh_config(overrides, args.config)
        else:
            conf = netconfig.zenoh_config(netconfig.router_config(args.listen or [netconfig.DEFAULT_ENDPOINT]))
    except (ValueError, OSError) as exc:
        print(f"onwing router: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"onwing router: cannot start: {netconfig.zenoh_error_text(exc)} (is the port already in use?)", file=sys.stderr)
        return 2
    try:
        listen = conf.get_json("listen/endpoints")
        if not args.quiet:
            print(f"onwing router: listening on {listen} (zid {session.zid()}); Ctrl-C stops", flush=True)
        while not stop.wait(0.1):
            pass
    finally:
        session.close()
    if not args.quiet:
        print("onwing router: stopped", flush=True)
    return 0
