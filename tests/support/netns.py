"""Hosts on one machine for the network-cut tests: Linux network namespaces joined by veth pairs.

A :class:`NetLab` makes namespaces (one per "host": the router, the pack, the executive) and
links them with veth pairs whose addresses exist only inside those namespaces (10.77.N.0/30:
never any other host's), starts processes in them (``ip netns exec``), and cuts a link by
setting one end down (``ip link set DEV down``): TCP then stays half-open, as with a pulled
cable, unlike a killed process. :meth:`NetLab.close` stops every process it started and deletes
every namespace (which deletes their veths) whatever happened; a lab left behind by a killed
test run is removed by the next one (names carry the creating pid).

Needs root, ``ip`` (iproute2) and a kernel with network namespaces and veth: :func:`unavailable`
says what is missing. There is no latency or loss emulation here (this kernel has no ``netem``).

Example::

    with NetLab("cut") as lab:
        r, p = lab.host("r"), lab.host("p")
        link = lab.link(r, p)                    # link.a_ip in r, link.b_ip in p
        lab.popen(r, [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/{link.a_ip}:7447"])
        lab.cut(link, side="b"); time.sleep(3); lab.restore(link, side="b")
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import psutil

from executive.embedded import stop_process

__all__ = ["NetLab", "Link", "unavailable"]

_PREFIX = "ow21"
_NAME = re.compile(rf"^{_PREFIX}-(\d+)-")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


def unavailable() -> str | None:
    """Why this machine cannot run the namespace tests (None: it can)."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add): run the tests as root"
    if shutil.which("ip") is None:
        return "iproute2's ip command is not installed"
    probe = f"{_PREFIX}-{os.getpid()}-probe"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"cannot make a network namespace: {r.stderr.strip()}"
    try:
        r = _ip("-n", probe, "link", "add", "owprobe0", "type", "veth", "peer", "name", "owprobe1", check=False)
        if r.returncode != 0:
            return f"cannot make a veth pair: {r.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def _remove_stale() -> None:
    """Delete namespaces of labs whose creating process is gone."""
    r = _ip("netns", "list", check=False)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = _NAME.match(name)
        if m and not psutil.pid_exists(int(m.group(1))):
            _ip("netns", "del", name, check=False)


@dataclass(frozen=True)
class Link:
    """A veth pair between two namespaces: ``a_dev``/``a_ip`` in ``a``, ``b_dev``/``b_ip`` in ``b``."""

    a: str
    b: str
    a_dev: str
    b_dev: str
    a_ip: str
    b_ip: str


@dataclass
class NetLab:
    """Namespaces, veth links and the processes started in them (a context manager)."""

    tag: str
    hosts: list[str] = field(default_factory=list)
    links: list[Link] = field(default_factory=list)
    procs: list[subprocess.Popen[Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[a-z0-9]{1,6}", self.tag):
            raise ValueError(f"lab tag {self.tag!r}: 1 to 6 lower-case letters or digits")
        _remove_stale()

    def __enter__(self) -> NetLab:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def host(self, name: str) -> str:
        """A new namespace (its loopback up); returns its full name."""
        ns = f"{_PREFIX}-{os.getpid()}-{self.tag}{name}"
        _ip("netns", "add", ns)
        self.hosts.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")
        return ns

    def link(self, a: str, b: str) -> Link:
        """A veth pair from ``a`` to ``b`` with a /30 of its own (a: .1, b: .2), both ends up."""
        n = len(self.links) + 1
        a_dev, b_dev = f"ow{n}a{os.getpid() % 10000}", f"ow{n}b{os.getpid() % 10000}"
        _ip("link", "add", a_dev, "netns", a, "type", "veth", "peer", "name", b_dev, "netns", b)
        a_ip, b_ip = f"10.77.{n}.1", f"10.77.{n}.2"
        _ip("-n", a, "addr", "add", f"{a_ip}/30", "dev", a_dev)
        _ip("-n", b, "addr", "add", f"{b_ip}/30", "dev", b_dev)
        _ip("-n", a, "link", "set", a_dev, "up")
        _ip("-n", b, "link", "set", b_dev, "up")
        lk = Link(a, b, a_dev, b_dev, a_ip, b_ip)
        self.links.append(lk)
        return lk

    def popen(self, ns: str, cmd: Sequence[str], **kwargs: Any) -> subprocess.Popen[Any]:
        """Start ``cmd`` in namespace ``ns`` (stopped by :meth:`close`)."""
        proc = subprocess.Popen(["ip", "netns", "exec", ns, *cmd], **kwargs)
        self.procs.append(proc)
        return proc

    def run(self, ns: str, cmd: Sequence[str], **kwargs: Any) -> subprocess.CompletedProcess[Any]:
        """Run ``cmd`` in namespace ``ns`` to its end."""
        return subprocess.run(["ip", "netns", "exec", ns, *cmd], **kwargs)

    def _set(self, link: Link, side: str, state: str) -> None:
        if side not in ("a", "b"):
            raise ValueError(f"side {side!r}: 'a' or 'b'")
        ns, dev = (link.a, link.a_dev) if side == "a" else (link.b, link.b_dev)
        _ip("-n", ns, "link", "set", dev, state)

    def cut(self, link: Link, side: str = "b") -> None:
        """Set one end of ``link`` down (the other loses its carrier too): nothing crosses it."""
        self._set(link, side, "down")

    def restore(self, link: Link, side: str = "b") -> None:
        """Set that end up again (the addresses and routes come back with it)."""
        self._set(link, side, "up")

    def close(self) -> None:
        """Stop every process started here and delete every namespace (idempotent)."""
        for p in reversed(self.procs):
            with contextlib.suppress(Exception):
                stop_process(p)
        self.procs.clear()
        for ns in reversed(self.hosts):
            _ip("netns", "del", ns, check=False)
        self.hosts.clear()
        self.links.clear()
