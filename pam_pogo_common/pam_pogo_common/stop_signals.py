"""Ctrl-C (SIGINT) and SIGTERM in a tool that drives the graph (``pam-pogo protocol``, ``up``,
``play``): taken at the tool's next wait, never at whatever bytecode runs when the signal arrives.

A Python signal handler that raises runs between any two bytecodes of the main thread, and so
also inside a call rclpy's C++ makes back into Python (the message it builds while taking a
sample, the fields it reads while publishing one). There pybind11 cannot convert the pending
exception and replaces it with ``RuntimeError: Unable to convert call argument '0' to Python
object``: the tool took that for a failure, skipped its interrupted path and exited 1 instead
of 130 (seen in CI: the protocol's Ctrl-C test, the signal landing in ``Latest.poll``'s take of
a gait-phase sample). The nodes met the same error and take their signals in a thread of their
own (:mod:`pam_pogo_common.node_main`).

A tool's main thread spends its time waiting: on the lockstep loop, a service's answer, a
lifecycle transition. Every such wait sleeps through :func:`pause`; a loop that need not wait
at all calls :func:`checkpoint`. Within :class:`StopSignals` the handler only records the
signal, and the main thread's next :func:`checkpoint` raises ``KeyboardInterrupt``, once: a
later signal (Ctrl-C pressed again) is recorded and never raised, so it cannot cut short the
venting and the stop the first one started. Outside :class:`StopSignals`, :func:`pause` is
``time.sleep`` and the default handlers apply.
"""
from __future__ import annotations

import signal
import threading
import time
from typing import Any

#: The signals that stop a tool or a node (a node blocks them and takes them with ``sigwait``).
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


class StopSignals:
    """While in it (main thread only), SIGINT and SIGTERM are recorded (:attr:`received`) and
    raised as ``KeyboardInterrupt`` at the main thread's next :func:`checkpoint` (every
    :func:`pause` holds two); on exit the previous handlers are back."""

    _active: 'StopSignals | None' = None

    def __init__(self) -> None:
        self.received = ''          # the first signal's name ('' before any)
        self.raised = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> 'StopSignals':
        if StopSignals._active is not None:
            raise RuntimeError('StopSignals is already active')
        self._old = {sig: signal.signal(sig, self._on_signal) for sig in sorted(STOP_SIGNALS)}
        StopSignals._active = self
        return self

    def __exit__(self, *exc: object) -> None:
        StopSignals._active = None
        for sig, handler in self._old.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum: int, frame: Any) -> None:
        if not self.received:
            self.received = signal.Signals(signum).name

    def raise_if_requested(self) -> None:
        """Raise ``KeyboardInterrupt`` if a signal came and none was raised yet."""
        if self.received and not self.raised:
            self.raised = True
            raise KeyboardInterrupt


def checkpoint() -> None:
    """On the main thread within :class:`StopSignals`: raise a stop signal received (for a loop
    that may not wait at all, a bag played faster than it can be)."""
    active = StopSignals._active
    if active is not None and threading.current_thread() is threading.main_thread():
        active.raise_if_requested()


def pause(seconds: float) -> None:
    """``time.sleep(seconds)``, and a :func:`checkpoint` before and after it."""
    checkpoint()
    time.sleep(seconds)     # a signal interrupts it; the handler returns, the sleep goes on
    checkpoint()
