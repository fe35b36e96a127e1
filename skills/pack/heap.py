"""Give the C heap's free memory back to the system now and then, in long-running processes.

glibc's malloc keeps memory that Python, numpy and the Zenoh bindings have freed inside its
heaps for reuse; a live block above a free region keeps the region mapped, and with many
threads allocating (Zenoh's, the camera worker, the tick loop) the resident size of a process
that serves mission after mission carries freed memory along. Measured on the simulated pack
in a soak of demos: one ``malloc_trim(0)`` took it from 348 to 299 MB.

The trim is not what made the pack's memory grow in that soak: that was cyclic garbage. The
tip cameras re-meshed a cut blade as a ``trimesh.Trimesh``, a nest of reference cycles freed only
by Python's full collection, which came every few demos (a sawtooth of 285-332 MB over 17
demos). They now re-mesh to plain arrays (``skills.world.meshes.aerofoil_triangles``), and a
replay of a demo's commands into a pack process stays within 280-286 MB (``docs/safety.md``).

:class:`HeapTrimmer` calls ``malloc_trim(0)`` at most once per period of wall time; a call
takes well under a millisecond. Where the C library has no ``malloc_trim`` (not glibc) it does
nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable

__all__ = ["HeapTrimmer", "trim_heap"]

_trim: Callable[[int], int] | None = None
_looked_up = False


def _malloc_trim() -> Callable[[int], int] | None:
    global _trim, _looked_up
    if not _looked_up:
        _looked_up = True
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            fn = libc.malloc_trim
            fn.argtypes = [ctypes.c_size_t]
            fn.restype = ctypes.c_int
            _trim = fn
        except (OSError, AttributeError):
            _trim = None
    return _trim


def trim_heap() -> bool:
    """Return the C heap's free pages to the system. False where that is not available."""
    fn = _malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True


class HeapTrimmer:
    """Trims the heap at most once every ``period_s`` of wall time.

    Args:
        period_s: shortest wall time between two trims, s (> 0); the pack's loop and the
            executive's use the default.
    """

    def __init__(self, period_s: float = 5.0) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s = {period_s} must be > 0")
        self.period_s = float(period_s)
        self.trims = 0
        self._last = time.monotonic()
        self._available = _malloc_trim() is not None

    def maybe_trim(self) -> bool:
        """Trim if a period has passed since the last trim; True if it trimmed."""
        if not self._available:
            return False
        now = time.monotonic()
        if now - self._last < self.period_s:
            return False
        self._last = now
        trim_heap()
        self.trims += 1
        return True
