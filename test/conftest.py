"""Shared fixtures: every test that touches DDS gets a ROS domain of its own, localhost only."""
from __future__ import annotations

import itertools
import os

import pytest

_counter = itertools.count()


def pytest_configure(config) -> None:
    config.addinivalue_line(
        'markers', 'graph: starts node processes and talks DDS (left out by make test-quick)')


def _next_domain() -> int:
    # Spread over 1..100 by pid so parallel runs of the suite do not cross-talk either.
    return 1 + (os.getpid() * 7 + next(_counter)) % 100


@pytest.fixture
def domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """A fresh ROS_DOMAIN_ID, set in this process's environment for the test's duration."""
    d = _next_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(d))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return d


def pytest_sessionfinish(session, exitstatus) -> None:
    """Nodes killed on purpose (fault tests) leave Fast DDS segments in /dev/shm: remove them."""
    try:
        from pam_pogo_common.shm import clean_dead_segments
    except ImportError:
        return
    removed = clean_dead_segments()
    if removed:
        print(f'\n/dev/shm: removed {len(removed)} Fast DDS segment(s) of killed processes')
