"""A one-line progress bar with rate and ETA, drawn on stderr when it is a terminal.

Usage: ``bar = ProgressBar(total, "hrsf-hardcoded seed 0", unit="ticks")``, then
``bar.update(done)`` as often as you like (it redraws at most 10 times a second) and
``bar.close()``. Off a terminal (CI, a pipe) it draws nothing, so logs stay clean.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_time(s: float) -> str:
    s = int(max(0.0, s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class ProgressBar:
    def __init__(self, total: int, label: str = "", unit: str = "it", stream: TextIO | None = None,
                 enabled: bool | None = None, width: int = 30) -> None:
        self.total = max(1, int(total))
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.width = width
        self.t0 = time.perf_counter()
        self._last_draw = 0.0
        self.done = 0
        #: Text shown after the ETA (e.g. the last episode's mean reward).
        self.postfix = ""

    def line(self, done: int) -> str:
        """The bar's text for `done` units (no carriage return)."""
        frac = min(1.0, done / self.total)
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else 0.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        tail = f" {self.postfix}" if self.postfix else ""
        return (f"{self.label} [{bar}] {done}/{self.total} {self.unit} {frac * 100:5.1f}% "
                f"{rate:,.0f} {self.unit}/s ETA {_fmt_time(eta)}{tail}")

    def update(self, done: int) -> None:
        self.done = done
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last_draw < 0.1 and done < self.total:
            return
        self._last_draw = now
        self.stream.write("\r" + self.line(done))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r" + self.line(self.done) + "\n")
            self.stream.flush()
