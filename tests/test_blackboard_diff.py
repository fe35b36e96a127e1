"""The blackboard diff: text of every entry, the changes since the last look, the journal's cadence, the results."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest

import executive.blackboard_diff as D
from executive.blackboard_diff import BlackboardDiff, summarise


def _bb() -> py_trees.blackboard.Client:
    c = py_trees.blackboard.Client(name="test")
    for k in ("a", "b", "q", "mine"):
        c.register_key(key=k, access=py_trees.common.Access.WRITE)
    return c


def test_changes_report_every_entry_first_then_only_what_changed() -> None:
    c = _bb()
    c.a, c.b = 1.5, "x"
    d = BlackboardDiff()
    bb, ch = d.changes()
    assert bb == {"a": "1.5", "b": "'x'"} and ch == bb, "the first look reports every entry"
    c.a = 2.0
    bb, ch = d.changes()
    assert ch == {"a": "2"} and bb == {"a": "2", "b": "'x'"}
    assert d.changes()[1] == {}


def test_array_summaries_are_cached_and_redone_when_their_head_or_shape_changes(monkeypatch: pytest.MonkeyPatch) -> None:
    c = _bb()
    c.q = np.zeros(24)
    d = BlackboardDiff()
    calls: list[str] = []
    real = D.summarise
    monkeypatch.setattr(D, "summarise", lambda v, n=100: (calls.append(type(v).__name__), real(v, n))[1])
    first = d.snapshot()["q"]
    assert first == "array(24,) [0.,0.,0.,0.,0.,0.]" and calls == ["ndarray"]
    d.snapshot()
    assert calls == ["ndarray"], "an unchanged array is not summarised again"
    c.q[10] = 5.0  # beyond the six values shown: the text cannot change
    assert d.snapshot()["q"] == first and calls == ["ndarray"]
    c.q[0] = 1.0
    assert d.snapshot()["q"] == "array(24,) [1.,0.,0.,0.,0.,0.]" and len(calls) == 2
    c.q = np.zeros((12, 2))  # same first six values, another shape
    assert d.snapshot()["q"] == "array(12, 2) [0.,0.,0.,0.,0.,0.]" and len(calls) == 3
    c.q = np.zeros((12, 2), dtype=np.int64)  # the same bytes and shape, another dtype
    assert d.snapshot()["q"] == "array(12, 2) [0,0,0,0,0,0]" and len(calls) == 4


def test_the_journal_gets_changes_at_transitions_or_every_n_ticks_latest_value_wins() -> None:
    c = _bb()
    c.a = 1.0
    d = BlackboardDiff(journal_every_ticks=5)
    d.changes()
    assert d.journal_due(1, transition=True) == {"a": "1"}
    c.a = 2.0
    d.changes()
    assert d.journal_due(2, transition=False) is None, "not due: held back"
    c.a, c.b = 3.0, "y"
    d.changes()
    assert d.journal_due(3, transition=False) is None
    assert d.journal_due(5, transition=False) == {"a": "3", "b": "'y'"}, "every 5th tick: the newest values"
    assert d.journal_due(10, transition=True) is None, "nothing waits"
    c.a = 4.0
    d.changes()
    assert d.take_pending() == {"a": "4"} and d.take_pending() == {}
    with pytest.raises(ValueError, match="at least 1"):
        BlackboardDiff(journal_every_ticks=0)


def test_results_are_the_entries_that_differ_from_the_start_but_the_executives_own() -> None:
    c = _bb()
    c.a, c.mine = 1.0, None
    d = BlackboardDiff(not_results=("mine",))
    d.mark_initial()
    c.b = "new"
    c.mine = {"yaw_rad": 0.1}
    assert d.results() == {"b": "'new'"}
    c.a = 2.0
    assert d.results() == {"a": "2", "b": "'new'"}
    c.a = 1.0
    assert d.results({"a": "1", "b": "'other'"}) == {"b": "'other'"}, "of the snapshot given"


def test_blackboard_array_summaries_match_numpys_text() -> None:
    rng = np.random.default_rng(7)
    for _ in range(2000):
        k = int(rng.integers(1, 30))
        a = rng.normal(size=k) * 10.0 ** int(rng.integers(-6, 9))
        a[rng.random(k) < 0.3] = 0.0
        ref = f"array{a.shape} " + np.array2string(a.ravel()[:6], precision=3, separator=",")
        assert summarise(a) == (ref if len(ref) <= 100 else ref[:97] + "...")
    assert summarise(np.array([np.nan, 1.0])) == "array(2,) [nan, 1.]"
    assert summarise(np.arange(3)) == "array(3,) [0,1,2]"
    assert summarise("x" * 200) == "'" + "x" * 96 + "..."
