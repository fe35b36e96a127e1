"""The blackboard as text, and what changed in it: for the journal, the recorder and the status.

The tick loop looks at the whole blackboard every tick. :class:`BlackboardDiff` renders every
entry with :func:`summarise` (an array's summary, its shape and first six values, costs about
50 us, so it is cached and redone only when the array's dtype, shape or first six values
change), hands back the entries that changed since the last look (the recorder logs those),
and holds them for the journal, which takes them at every tree transition and otherwise every
``journal_every_ticks`` ticks (entries that change every tick, such as ``q_cmd``, would
otherwise fill it). The run's results are the entries that differ from the blackboard at the
start.
"""

from __future__ import annotations

import sys
from collections.abc import Collection
from typing import Any, NamedTuple

import numpy as np
import py_trees

try:  # the formatter np.array2string uses for floats (an internal: summarise falls back without it)
    from numpy._core.arrayprint import FloatingFormat as _FloatingFormat  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout
    _FloatingFormat = None  # type: ignore[assignment,misc]

__all__ = ["BlackboardDiff", "summarise", "BLACKBOARD_JOURNAL_TICKS"]

#: blackboard changes are journaled at every tree transition and otherwise every this many ticks
BLACKBOARD_JOURNAL_TICKS = 25


def _head_text(head: np.ndarray) -> str:
    """``np.array2string(head, precision=3, separator=",")`` for up to 6 values, faster for finite floats."""
    if _FloatingFormat is not None and head.dtype.kind == "f" and head.size > 0 and bool(np.all(np.isfinite(head))):
        try:
            fmt = _FloatingFormat(head, 3, "maxprec", False, "-", legacy=sys.maxsize)
            text = "[" + ",".join(fmt(x) for x in head) + "]"
            if len(text) <= 70:  # no line wrapping to mimic
                return text
        except Exception:  # noqa: BLE001 - numpy's internals moved: the public function below
            pass
    return np.array2string(head, precision=3, separator=",")


def summarise(value: Any, n: int = 100) -> str:
    """A short, readable rendering of a blackboard value (at most ``n`` characters)."""
    if isinstance(value, np.ndarray):
        s = f"array{value.shape} " + _head_text(value.ravel()[:6])
    elif isinstance(value, float):
        s = f"{value:.6g}"
    else:
        s = repr(value)
    return s if len(s) <= n else s[: n - 3] + "..."


class _ArrayText(NamedTuple):
    """A cached array summary and what it was made from."""

    dtype_num: int
    head: bytes  # the first six values' bytes
    shape: tuple[int, ...]
    text: str


class BlackboardDiff:
    """The blackboard's entries as text, the changes since the last look, the journal's share.

    Args:
        journal_every_ticks: without a tree transition, changes go to the journal this often.
        not_results: entries never counted among the run's results (the executive's own).
    """

    def __init__(self, journal_every_ticks: int = BLACKBOARD_JOURNAL_TICKS, not_results: Collection[str] = ()) -> None:
        if journal_every_ticks < 1:
            raise ValueError(f"journal_every_ticks must be at least 1, not {journal_every_ticks}")
        self.journal_every_ticks = journal_every_ticks
        self._not_results = frozenset(not_results)
        self._arrays: dict[str, _ArrayText] = {}
        self._prev: dict[str, str] = {}  # empty: the first look reports every entry as changed
        self._pending: dict[str, str] = {}
        self._initial: dict[str, str] = {}

    def snapshot(self) -> dict[str, str]:
        """Every blackboard entry (name without the leading ``/``) -> its summary, now."""
        out = {}
        cache = self._arrays
        for k, v in py_trees.blackboard.Blackboard.storage.items():
            key = k.lstrip("/")
            if isinstance(v, np.ndarray) and not v.dtype.hasobject:
                head = v.ravel()[:6].tobytes()
                hit = cache.get(key)
                if hit is not None and hit.dtype_num == v.dtype.num and hit.head == head and hit.shape == v.shape:
                    out[key] = hit.text
                    continue
                text = summarise(v)
                cache[key] = _ArrayText(v.dtype.num, head, v.shape, text)
                out[key] = text
            else:
                out[key] = summarise(v)
        return out

    def mark_initial(self) -> None:
        """Take the blackboard as it is now as the start of the run (see :meth:`results`)."""
        self._initial = self.snapshot()

    def changes(self) -> tuple[dict[str, str], dict[str, str]]:
        """(the blackboard now, the entries that changed since the last call); the changes also
        wait for the journal (:meth:`journal_due`)."""
        bb = self.snapshot()
        prev = self._prev
        changed = {k: v for k, v in bb.items() if prev.get(k) != v}
        self._pending.update(changed)
        self._prev = bb
        return bb, changed

    def journal_due(self, tick: int, transition: bool) -> dict[str, str] | None:
        """The changes waiting for the journal, taken, if any wait and they are due (a tree
        transition this tick, or ``tick`` a multiple of ``journal_every_ticks``); else None."""
        if self._pending and (transition or tick % self.journal_every_ticks == 0):
            out, self._pending = self._pending, {}
            return out
        return None

    def take_pending(self) -> dict[str, str]:
        """Every change still waiting for the journal, taken (at the end of the run)."""
        out, self._pending = self._pending, {}
        return out

    def results(self, bb: dict[str, str] | None = None) -> dict[str, str]:
        """The entries of ``bb`` (default: the blackboard now) that differ from the start's, the
        executive's own excepted."""
        now = self.snapshot() if bb is None else bb
        return {k: v for k, v in now.items() if k not in self._not_results and self._initial.get(k) != v}
