"""``onwing router``: a Zenoh router (from the Python binding) where pack, executive and operators meet.

Zenoh peers do not relay for each other (zenoh >= 1.9), and with multicast scouting off
nobody finds anybody by chance: every onwing node is a client of one router. Routers link to
each other with ``--connect`` (a cell's router to the site's, the hangar's to the office's):
the routers of such a mesh route between their clients, so every robot is reachable from any
of them (``onwing remote --connect ... list``). The router's config file is zenoh's own JSON5
format, so the same file runs the standard ``zenohd --config FILE`` (see ``deploy/``).

A config file whose user dictionary (``transport/auth/usrpwd/dictionary_file``) still holds the
shipped example passwords (``CHANGE-ME-...``) is refused unless ``--demo`` says this is a
demonstration: the message says how to make real credentials.

Examples::

    onwing router                                   # tcp/127.0.0.1:7447
    onwing router --listen tcp/127.0.0.1:7500
    onwing router --listen tcp/10.0.1.1:7447 --connect tcp/10.0.0.1:7447   # linked to the site router
    onwing router --config deploy/router.json5      # endpoints, TLS, ACL from the file
"""

from __future__ import annotations

import argparse
import ctypes
import json
import signal
import sys
import threading
from pathlib import Path

__all__ = ["add_arguments", "main", "bound_allocator", "demo_credentials"]

#: how the shipped example passwords begin (deploy/secure/users.example.txt)
DEMO_PASSWORD_PREFIX = "CHANGE-ME"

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
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="another router to link to (repeatable; a mesh of routers routes between all their clients)",
    )
    parser.add_argument(
        "--config", metavar="FILE", help="zenoh JSON5 config file (the zenohd format); --listen and --connect override its endpoints"
    )
    parser.add_argument(
        "--demo",
        action="store_true",
        help="allow the shipped example passwords (CHANGE-ME-...) of the config's user dictionary: a demonstration on this machine only",
    )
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
            if args.connect:
                overrides["connect"] = {"endpoints": [netconfig.check_endpoint(e) for e in args.connect]}
            conf = netconfig.zenoh_config(overrides, args.config)
        else:
            conf = netconfig.zenoh_config(netconfig.router_config(args.listen or [netconfig.DEFAULT_ENDPOINT], args.connect or []))
        demo = demo_credentials(conf)
    except (ValueError, OSError) as exc:
        print(f"onwing router: {exc}", file=sys.stderr)
        return 2
    if demo and not args.demo:
        print(_demo_refusal(*demo), file=sys.stderr)
        return 2
    if demo and not args.quiet:
        print(f"onwing router: DEMONSTRATION: {demo[0]} holds the example passwords of {', '.join(demo[1])}; never on a site network")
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
        peers = json.loads(conf.get_json("connect/endpoints") or "[]")
        if not args.quiet:
            linked = f", linked to {peers}" if peers else ""
            print(f"onwing router: listening on {listen}{linked} (zid {session.zid()}); Ctrl-C stops", flush=True)
        while not stop.wait(0.1):
            pass
    finally:
        session.close()
    if not args.quiet:
        print("onwing router: stopped", flush=True)
    return 0


def demo_credentials(conf: object) -> tuple[str, list[str]] | None:
    """(dictionary file, users) when the config's user dictionary holds example passwords
    (``CHANGE-ME...``), else None (no dictionary, or real passwords).

    Raises:
        OSError: the dictionary file cannot be read (the router could not start with it either).
    """
    try:
        raw = conf.get_json("transport/auth/usrpwd/dictionary_file")  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - no such setting
        return None
    path = json.loads(raw) if raw else None
    if not path:
        return None
    users = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        user, sep, password = line.strip().partition(":")
        if sep and password.startswith(DEMO_PASSWORD_PREFIX):
            users.append(user)
    return (str(path), users) if users else None


def _demo_refusal(path: str, users: list[str]) -> str:
    return (
        f"onwing router: {path} holds the shipped example passwords ({DEMO_PASSWORD_PREFIX}-...) of {', '.join(users)}: "
        "anyone who has read this repository could log in as them. Not started.\n"
        "  Make real credentials: deploy/secure/make-credentials.sh DIR writes DIR/users.txt (random passwords, mode 600), "
        "DIR/router.json5 pointing at it and a client config per role in DIR/clients/; start with "
        "onwing router --config DIR/router.json5 and give each node its own client config.\n"
        "  Or by hand: copy the file, give every user a password of its own "
        '(python -c "import secrets; print(secrets.token_urlsafe(18))"), chmod 600, point '
        "transport/auth/usrpwd/dictionary_file at it and put the same passwords in the clients' configs.\n"
        "  For a demonstration on this machine only: onwing router --config ... --demo"
    )
