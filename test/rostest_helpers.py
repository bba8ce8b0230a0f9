"""Helpers for node and graph tests."""
from __future__ import annotations

from pam_pogo_common.client import BackgroundNode


class TestClient(BackgroundNode):
    """A test client node in its own context, spun by a background thread (see BackgroundNode)."""

    __test__ = False  # not a pytest test class

    def __init__(self, name: str = 'test_client', domain_id: int | None = None,
                 use_sim_time: bool = False) -> None:
        super().__init__(name, domain_id, use_sim_time=use_sim_time)
