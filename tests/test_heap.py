"""skills.pack.heap: the C heap's free memory goes back to the system, at most once per period."""

from __future__ import annotations

import ctypes
import sys

import numpy as np
import psutil
import pytest

from skills.pack import heap


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_trim_gives_back_memory_that_glibc_kept() -> None:
    """Fragment the heap (many small arrays freed around a few kept ones), then trim: the
    resident size drops by most of what was freed."""
    if heap._malloc_trim() is None:
        pytest.skip("no malloc_trim in this C library")
    libc = ctypes.CDLL("libc.so.6")
    libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD 1 MiB: the 64 kB blocks below come from the heap
    libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD 1 GiB: free() itself never gives memory back
    try:
        proc = psutil.Process()
        before = proc.memory_info().rss
        blocks = [np.ones(8000) for _ in range(3000)]  # 3000 x 64 kB = 190 MB on the heap
        keep = blocks[::300]
        del blocks
        held = proc.memory_info().rss
        assert held - before > 100 * 2**20  # freed, but glibc keeps it (the pinned blocks above it)
        assert heap.trim_heap()
        after = proc.memory_info().rss
        assert held - after > 100 * 2**20
        assert len(keep) == 10
    finally:
        libc.mallopt(-1, 128 * 1024)  # the defaults back
        libc.mallopt(-3, 128 * 1024)


def test_trimmer_trims_at_most_once_per_period(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(heap, "_trim", lambda pad: calls.append(pad) or 1)
    monkeypatch.setattr(heap, "_looked_up", True)
    now = [100.0]
    monkeypatch.setattr(heap.time, "monotonic", lambda: now[0])
    t = heap.HeapTrimmer(5.0)
    assert not t.maybe_trim()  # no period has passed since it was made
    now[0] += 4.9
    assert not t.maybe_trim()
    now[0] += 0.2
    assert t.maybe_trim() and calls == [0]
    assert not t.maybe_trim()
    now[0] += 5.0
    assert t.maybe_trim() and t.trims == 2 and calls == [0, 0]
    with pytest.raises(ValueError, match="period_s"):
        heap.HeapTrimmer(0.0)


def test_without_malloc_trim_it_does_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(heap, "_trim", None)
    monkeypatch.setattr(heap, "_looked_up", True)
    assert not heap.trim_heap()
    t = heap.HeapTrimmer(1e-9)
    assert not t.maybe_trim() and t.trims == 0
