"""The command line's one progress bar (``pam-pogo analyze``, ``pam-pogo sweep``).

One line on a stream, redrawn in place::

    analyze [#############.................]  45.0% (22913/50912 messages)
    sweep [######........................]  20.0% (2/10 cells, 0 failed, 11.8 cells/h, ETA 40.7 min)

The core reports to it without knowing it: :func:`pam_pogo_core.analysis.analyze` takes any
object with ``start(total)``, ``advance(n)`` and ``close()`` (or a callback), this among them.
"""
from __future__ import annotations

import math
import sys
import time
from typing import TextIO


class Progress:
    """A one-line progress bar, redrawn at most 10 times a second and when the last step is done.

    Args:
        total: steps to do; 0 until :meth:`start` says.
        label: the text before the bar.
        unit: what one step is ("messages", "cells").
        stream: where to draw (default stderr).
        enabled: False draws nothing (the counts are still kept).
        min_total: draw only when there are at least this many steps (short jobs stay quiet).
        failures: show how many steps failed (:meth:`update` with ``ok=False``).
        eta: show the rate and the estimated time left.
    """

    def __init__(self, total: int = 0, label: str = '', *, unit: str = '',
                 stream: TextIO | None = None, enabled: bool = True, min_total: int = 0,
                 failures: bool = False, eta: bool = False) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream or sys.stderr
        self.min_total = int(min_total)
        self.failures = failures
        self.eta = eta
        self._wanted = bool(enabled)
        self.start(total)

    def start(self, total: int) -> None:
        """(Re)start with ``total`` steps to do: counts and clock from zero."""
        self.total = max(int(total), 0)
        self.enabled = self._wanted and self.total >= self.min_total
        self.done = 0
        self.failed = 0
        self.t0 = time.monotonic()
        self._last = -math.inf
        self._drawn = False

    def advance(self, n: int = 1) -> None:
        """``n`` more steps done."""
        self.done += n
        self._draw()

    def update(self, ok: bool) -> None:
        """One more step done, failed unless ``ok``."""
        self.failed += 0 if ok else 1
        self.advance(1)

    def line(self) -> str:
        """The bar as it is now (without the carriage return)."""
        part = min(1.0, self.done / self.total) if self.total else 1.0
        bar = '#' * int(30 * part) + '.' * (30 - int(30 * part))
        counts = f'{self.done}/{self.total}' + (f' {self.unit}' if self.unit else '')
        if self.failures:
            counts += f', {self.failed} failed'
        if self.eta:
            elapsed = time.monotonic() - self.t0
            rate = self.done / elapsed if elapsed > 0 else 0.0
            left = (self.total - self.done) / rate if rate > 0 else math.inf
            per = f'{rate:.1f} {self.unit or "steps"}/s' if rate >= 1.0 else \
                f'{rate * 3600:.1f} {self.unit or "steps"}/h'
            counts += f', {per}, ETA ' + (f'{left / 60:.1f} min' if math.isfinite(left) else '?')
        return f'{self.label} [{bar}] {100 * part:5.1f}% ({counts})'

    def _draw(self) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last >= 0.1 or self.done >= self.total:
            self._last = now
            self.stream.write('\r' + self.line())
            self.stream.flush()
            self._drawn = True

    def close(self) -> None:
        """End the line (nothing if nothing was drawn)."""
        if self.enabled and self._drawn:
            self.stream.write('\n')
            self.stream.flush()


def analyze_bar() -> Progress:
    """The bar of ``pam-pogo analyze`` and of the protocol's analysis: drawn only for bags of
    more than 50000 messages (a quick session's analysis stays quiet)."""
    return Progress(label='analyze', unit='messages', min_total=50_001)
