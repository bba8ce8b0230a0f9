"""Shared fixtures: every test that touches DDS gets a ROS domain of its own, localhost only."""
from __future__ import annotations

import itertools
import os

import pytest

_counter = itertools.count()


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
