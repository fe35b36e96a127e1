"""Zenoh session configurations for onwing's nodes: pure builders, no I/O, no Zenoh import.

Every onwing node (the pack, the router, the executive, an operator's remote) opens its Zenoh
session from a config built here, so that all of them agree on the few settings that matter:

- explicit endpoints only: a client ``connect``\\s to named endpoints, a router or peer
  ``listen``\\s on named endpoints (never the default "all interfaces");
- multicast scouting off (nothing is discovered on the LAN by accident);
- gossip scouting off (a router does not tell its clients about each other, so nobody can
  bypass the router's access control by connecting to a peer directly);
- Zenoh's shared-memory transport off (``transport/shared_memory/enabled``): messages go over
  the link as bytes (with it on, the router's memory stepped once in every demo soak, and a
  real pack at the end of a cable cannot use it: ``docs/safety.md``, "Load and soak");
- a link lease of :data:`LEASE_MS` with :data:`KEEP_ALIVE` keep-alives per lease
  (``transport/link/tx``): a cut cable leaves TCP half-open (neither side sees a reset), and
  Zenoh notices only when nothing has come over the link for a lease; zenoh's default of 10 s
  becomes 1 s, so a partition is seen within 1 s on every side (the pack's liveliness token
  disappears, queries waiting for its replies end: ``docs/safety.md``, "Network cuts");
- reconnection every :data:`RETRY_MIN_MS`..:data:`RETRY_MAX_MS` (``connect/retry``), so a
  client is back within a second of its link;
- optional user name and password (``transport/auth/usrpwd``), and optional extra settings
  merged in (TLS, access control: the security work in ``deploy/``).

The builders return a plain ``dict`` in zenoh's own configuration schema (the same keys as zenoh's
``DEFAULT_CONFIG.json5``), or its JSON5 text (:func:`to_json5`) which both
``zenoh.Config.from_json5`` and the standard ``zenohd --config FILE`` read. Checked against
eclipse-zenoh 1.10.2. :func:`zenoh_config` (the only function that imports zenoh, lazily)
turns a dict into a ``zenoh.Config``, optionally on top of a JSON5 file.

Example::

    import zenoh
    from skills.pack import netconfig
    cfg = zenoh.Config.from_json5(netconfig.to_json5(netconfig.client_config(["tcp/127.0.0.1:7447"])))
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = [
    "DEFAULT_ENDPOINT",
    "LEASE_MS",
    "KEEP_ALIVE",
    "RETRY_MIN_MS",
    "RETRY_MAX_MS",
    "client_config",
    "peer_config",
    "router_config",
    "to_json5",
    "merge",
    "check_endpoint",
    "loopback_endpoint",
    "zenoh_config",
    "zenoh_error_text",
]

#: The router's default endpoint (zenoh's usual port, loopback only).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: link lease, ms: a link over which nothing came for this long is closed (zenoh's default 10 000)
LEASE_MS = 1000
#: keep-alive messages per lease (one every LEASE_MS / KEEP_ALIVE ms when there is no other traffic)
KEEP_ALIVE = 4
#: reconnection attempts of a lost connect endpoint: first after RETRY_MIN_MS, doubling up to RETRY_MAX_MS
RETRY_MIN_MS = 250
RETRY_MAX_MS = 1000

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/(\S+)$")


def check_endpoint(endpoint: str) -> str:
    """Check a Zenoh endpoint's form (``proto/address[:port]``) and return it.

    Raises:
        ValueError: naming the endpoint and the form expected.
    """
    if not isinstance(endpoint, str) or not _ENDPOINT.match(endpoint):
        raise ValueError(
            f"invalid Zenoh endpoint {endpoint!r}: expected '<proto>/<host>:<port>', e.g. 'tcp/127.0.0.1:7447' "
            "(proto one of tcp, udp, tls, quic, ws, unixsock-stream)"
        )
    proto, addr = endpoint.split("/", 1)
    if proto in ("tcp", "udp", "tls", "quic", "ws"):
        host, sep, port = addr.rpartition(":")
        port = port.split("#", 1)[0]
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"invalid Zenoh endpoint {endpoint!r}: the address must end in ':<port>' (0..65535)")
    return endpoint


def loopback_endpoint(port: int, proto: str = "tcp") -> str:
    """``tcp/127.0.0.1:<port>``."""
    return check_endpoint(f"{proto}/127.0.0.1:{int(port)}")


def _endpoints(name: str, endpoints: Iterable[str] | str) -> list[str]:
    eps = [endpoints] if isinstance(endpoints, str) else list(endpoints)
    return [check_endpoint(e) for e in eps]


def _base(
    mode: str,
    connect: list[str],
    listen: list[str],
    user: str | None,
    password: str | None,
    connect_timeout_ms: int | None,
) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "mode": mode,
        "connect": {"endpoints": connect},
        "listen": {"endpoints": listen},
        "scouting": {
            "multicast": {"enabled": False},
            "gossip": {"enabled": False},
        },
        "transport": {
            # bytes over the link, no shared-memory pools (module docstring)
            "shared_memory": {"enabled": False},
            # a cut link is seen within a lease (module docstring)
            "link": {"tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVE}},
        },
    }
    if connect:
        cfg["connect"]["retry"] = {"period_init_ms": RETRY_MIN_MS, "period_max_ms": RETRY_MAX_MS, "period_increase_factor": 2}
    if connect_timeout_ms is not None:
        # how long opening the session waits for the connect endpoints (-1: for ever)
        cfg["connect"]["timeout_ms"] = int(connect_timeout_ms)
    if (user is None) != (password is None):
        raise ValueError("give both user and password, or neither")
    if user is not None:
        cfg["transport"]["auth"] = {"usrpwd": {"user": user, "password": password}}
    return cfg


def client_config(
    connect_endpoints: Iterable[str] | str,
    *,
    user: str | None = None,
    password: str | None = None,
    connect_timeout_ms: int | None = 5000,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A client session that connects to the given router endpoint(s) and listens nowhere.

    Args:
        connect_endpoints: e.g. ``["tcp/127.0.0.1:7447"]``.
        user, password: credentials for a router with ``transport/auth/usrpwd``.
        connect_timeout_ms: opening fails if no endpoint answers within this time.
        extra: settings merged over the result (see :func:`merge`), e.g. TLS.

    Raises:
        ValueError: no endpoint, or a malformed one.
    """
    connect = _endpoints("connect", connect_endpoints)
    if not connect:
        raise ValueError("a client needs at least one connect endpoint, e.g. tcp/127.0.0.1:7447")
    cfg = _base("client", connect, [], user, password, connect_timeout_ms)
    return merge(cfg, extra) if extra else cfg


def peer_config(
    listen_endpoints: Iterable[str] | str = (),
    connect_endpoints: Iterable[str] | str = (),
    *,
    user: str | None = None,
    password: str | None = None,
    connect_timeout_ms: int | None = 5000,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A peer session that listens on and/or connects to explicit endpoints.

    A peer with no listen endpoint listens nowhere (zenoh's default would be every interface).
    Note that since zenoh 1.9 peers do not relay for other peers: with more than two nodes,
    use a router.
    """
    listen = _endpoints("listen", listen_endpoints)
    connect = _endpoints("connect", connect_endpoints)
    if not listen and not connect:
        raise ValueError("a peer needs a listen or a connect endpoint")
    cfg = _base("peer", connect, listen, user, password, connect_timeout_ms if connect else None)
    return merge(cfg, extra) if extra else cfg


def router_config(
    listen_endpoints: Iterable[str] | str = (DEFAULT_ENDPOINT,),
    connect_endpoints: Iterable[str] | str = (),
    *,
    user: str | None = None,
    password: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A router that listens on explicit endpoints (and may connect to other routers).

    Timestamping is left at zenoh's router default; the admin space is left off.
    """
    listen = _endpoints("listen", listen_endpoints)
    if not listen:
        raise ValueError("a router needs at least one listen endpoint, e.g. tcp/127.0.0.1:7447")
    connect = _endpoints("connect", connect_endpoints)
    cfg = _base("router", connect, listen, user, password, None)
    return merge(cfg, extra) if extra else cfg


def merge(base: Mapping[str, Any], extra: Mapping[str, Any] | None) -> dict[str, Any]:
    """Deep-merge ``extra`` over ``base`` (mappings merge key by key; anything else replaces)."""
    out = copy.deepcopy(dict(base))
    for k, v in (extra or {}).items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def to_json5(cfg: Mapping[str, Any], comment: str = "") -> str:
    """The config as JSON5 text (valid JSON, which is JSON5) for ``zenoh.Config.from_json5`` or zenohd.

    Args:
        cfg: a config dict from this module.
        comment: an optional ``//`` comment block put first.
    """
    head = "".join(f"// {line}\n" for line in comment.splitlines()) if comment else ""
    return head + json.dumps(cfg, indent=2) + "\n"


#: settings zenoh sets only whole (``insert_json5`` refuses their sub-keys)
_WHOLE = frozenset({"connect/retry", "listen/retry"})


def _leaves(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}/{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v and key not in _WHOLE:
            out.extend(_leaves(v, key))
        else:
            out.append((key, v))
    return out


def zenoh_config(cfg: Mapping[str, Any], base_file: str | None = None) -> Any:
    """A ``zenoh.Config`` from a dict of this module, optionally over a JSON5 config file.

    With ``base_file`` the file is read first (zenoh's own JSON5 format, as zenohd reads it)
    and every leaf of ``cfg`` is then set over it, so the file may carry TLS or access-control
    settings while the endpoints come from the command line.

    Raises:
        ValueError: the file or a value is not valid zenoh configuration (the message says which).
    """
    import zenoh

    try:
        if base_file is None:
            return zenoh.Config.from_json5(json.dumps(cfg))
        conf = zenoh.Config.from_file(base_file)
        for key, value in _leaves(cfg):
            conf.insert_json5(key, json.dumps(value))
        return conf
    except zenoh.ZError as exc:
        where = f" (file {base_file})" if base_file else ""
        raise ValueError(f"invalid zenoh configuration{where}: {zenoh_error_text(exc)}") from None


def zenoh_error_text(exc: BaseException) -> str:
    """A zenoh error's message without the Rust source location zenoh appends (`` at /path/x.rs:12.``)."""
    return re.sub(r"\s+at\s+\S+?\.rs:\d+\.?", "", str(exc)).strip()
