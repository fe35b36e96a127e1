"""Shared test fixtures: a clean py_trees blackboard per test, free loopback ports."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import py_trees
import pytest


@pytest.fixture(autouse=True)
def _clean_blackboard() -> Iterator[None]:
    """py_trees' blackboard is process-global: clear it around every test."""
    py_trees.blackboard.Blackboard.enable_activity_stream(maximum_size=500)
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def port() -> int:
    """A free loopback port for this test."""
    return free_port()
