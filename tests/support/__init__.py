"""Helpers shared by the tests and the benchmarks: fakes of the pack link and clock, router and
pack subprocesses, test skills, the reliability tests' run helpers. No tests live here; a test
module imports these, never another test module (``tests/test_suite.py`` checks it).

``REPO`` is the checkout these helpers belong to.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
