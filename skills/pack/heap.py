"""Give the C heap's free memory back to the system now and then, in long-running processes.

:class:`HeapTrimmer` calls glibc's ``malloc_trim(0)`` at most once per period of wall time,
from a loop that runs for the process's life (the pack's, the executive's); where the C
library has no ``malloc_trim`` (not glibc) it does nothing. Why, and what a trim gives back
in a soak of demos: ``docs/safety.md``, "Load and soak".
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
