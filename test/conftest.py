"""Shared fixtures: every test that touches DDS gets a ROS domain of its own, localhost only."""
from __future__ import annotations

import itertools
import os

import pytest

_counter = itertools.count()


# The longest files first: under pytest-xdist (--dist loadfile) each starts at once on a worker
# of its own while the others share the rest, instead of one of them ending the run alone.
_FIRST = ('test_protocol.py', 'test_inprocess.py', 'test_sweep.py', 'test_sync_graph.py')


def pytest_collection_modifyitems(session, config, items) -> None:
    def rank(item) -> int:
        name = item.path.name
        return _FIRST.index(name) if name in _FIRST else len(_FIRST)
    items.sort(key=rank)        # stable: the order within a file is kept
    # tools/run-tests: the tests that need the machine to themselves (marked solo) run after the
    # rest, one at a time (PAM_POGO_SOLO=only), and are left out of the parallel part (=exclude).
    # Unset (plain pytest, tools/flake-hunt) runs everything.
    solo = os.environ.get('PAM_POGO_SOLO', '')
    if solo in ('only', 'exclude'):
        want = solo == 'only'
        keep, drop = [], []
        for item in items:
            (keep if (item.get_closest_marker('solo') is not None) == want else drop).append(item)
        if drop:
            config.hook.pytest_deselected(items=drop)
            items[:] = keep


def pytest_configure(config) -> None:
    config.addinivalue_line(
        'markers', 'graph: starts node processes and talks DDS (left out by make test-quick)')
    config.addinivalue_line(
        'markers', 'slow: runs whole in-process sessions or sweeps, tens of seconds (left out '
        'by make test-quick)')
    config.addinivalue_line(
        'markers', 'solo: needs the machine to itself (a wall-clock rate) or loads it on '
        'purpose; make test runs these after the rest, one at a time')


def _next_domain() -> int:
    """A ROS domain for the next graph of this process.

    Under pytest-xdist each worker draws from its own share of 1..100 (``make test`` runs the
    suite on the machine's cores), and so does each run of ``tools/flake-hunt -j``, so two
    graphs of one suite never share a domain; within the share the pid spreads parallel runs of
    the suite.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    workers = max(1, int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1')))
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    # tools/flake-hunt -j: whole pytest runs side by side, each with a slot of its own.
    slots = max(1, int(os.environ.get('PAM_POGO_TEST_SLOTS', '1')))
    if slots > 1:
        index = index * slots + int(os.environ.get('PAM_POGO_TEST_SLOT', '0'))
        workers *= slots
    span = max(1, 100 // workers)
    return 1 + (index % workers) * span + (os.getpid() * 7 + next(_counter)) % span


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
