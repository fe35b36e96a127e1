"""The live viewer: a viewer URL checked and normalised, a viewer spawned on a free loopback port."""

from __future__ import annotations

import os
import socket
import sys
from urllib.parse import urlparse

import rerun as rr

from executive.recording.entities import RecordingError


def normalise_viewer_url(url: str) -> str:
    """``HOST:PORT`` -> ``rerun+http://HOST:PORT/proxy``; a ``rerun://``/``rerun+http(s)://`` URL is checked.

    Raises:
        RecordingError: the URL is not one the viewer accepts.
    """
    u = url.strip()
    if "://" not in u:
        u = f"rerun+http://{u}/proxy"
    p = urlparse(u)
    if p.scheme not in ("rerun", "rerun+http", "rerun+https") or not p.hostname or not p.port:
        raise RecordingError(f"viewer URL {url!r} is not valid (use rerun+http://HOST:PORT/proxy or HOST:PORT)")
    if p.path in ("", "/"):
        u = u.rstrip("/") + "/proxy"
    return u


def check_reachable(url: str, timeout_s: float = 1.0) -> None:
    """Connect to the viewer at ``url`` (normalised) once.

    Raises:
        RecordingError: nothing listens there; the message says how to start a viewer.
    """
    p = urlparse(url)
    try:
        with socket.create_connection((p.hostname, p.port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RecordingError(
            f"no Rerun viewer at {url}: {exc.strerror or exc} (start one with `rerun --port {p.port}` or drop --connect-viewer)"
        ) from None


def start_viewer(rec: rr.RecordingStream) -> str:
    """Start a Rerun viewer on a free loopback port for ``rec``; returns its URL.

    Raises:
        RecordingError: there is no display, or the viewer does not start.
    """
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RecordingError(
            "no display for the live viewer (DISPLAY and WAYLAND_DISPLAY are unset); run headless and use `onwing replay` later"
        )
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    try:
        rr.spawn(port=port, connect=False, hide_welcome_screen=True, recording=rec)
    except Exception as exc:  # the bindings raise plain RuntimeError/OSError
        raise RecordingError(f"cannot start the Rerun viewer: {exc} (is a display available? run without --viewer)") from None
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    check_reachable(url, timeout_s=2.0)
    return url
