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
import ctypes
import signal
import sys
import threading

__all__ = ["add_arguments", "main", "bound_allocator"]

M_MMAP_THRESHOLD = -3  # glibc mallopt parameters (malloc.h)
M_ARENA_MAX = -8
ARENA_MAX = 2
MMAP_THRESHOLD_BYTES = 128 * 1024


def bound_allocator() -> bool:
    """Bound glibc's allocator for this process: at most ``ARENA_MAX`` arenas and a fixed
    ``MMAP_THRESHOLD_BYTES`` mmap threshold. Call it before Zenoh starts its threads.

    By default glibc gives each thread that contends for the heap an arena of its own and raises
    the mmap threshold after the first large free, so blocks the size of a camera frame come
    from arenas afterwards and stay there. Through the router, each new session (one per
    mission) grew its private memory for the first ~10 sessions and kept it (9.6 -> 10.8-11.1 MB,
    11.3-11.6 after 100; ``bench/bench_router_churn.py``), what the 50-demo soak saw as a creep;
    bounded here, 9.4-9.5 -> 10.1-10.4 MB, 10.3-10.5 after 100 (set in the environment before the
    process starts, as for ``zenohd``: ``MALLOC_ARENA_MAX=2 MALLOC_MMAP_THRESHOLD_=131072``,
    9.3 -> 9.9 MB, 9.9 after 100). Returns False where there is no glibc (nothing done).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_ARENA_MAX, ARENA_MAX)) and bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))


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
    parser.add_argument(
        "--malloc",
        choices=("bounded", "system"),
        default="bounded",
        help="bounded (default): 2 glibc arenas and a fixed 128 KiB mmap threshold, so the router's memory stays flat "
        "over many sessions; system: glibc's defaults (for comparison)",
    )


def main(args: argparse.Namespace) -> int:
    """Run the router until SIGTERM or SIGINT. Exit code 0, or 2 for a bad config or a busy port."""
    if getattr(args, "malloc", "bounded") == "bounded":
        bound_allocator()  # before zenoh is imported and starts its runtime's threads
    import zenoh

    from skills.pack import netconfig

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
