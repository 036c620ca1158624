"""Schedules of a training parameter over the episodes: `Schedule`, parsed from ``START[:END[:KIND]]``.

    Schedule.parse("0.3:0.02", "--epsilon")          # linear, 0.3 at the first episode, 0.02 at the last
    Schedule.parse("0.3:0.02:exp", "--epsilon")      # exponential: the same ratio from episode to episode
    Schedule.parse("0.1", "--epsilon")               # constant

`value(e, episodes)` is episode e's value (e = 0 .. episodes-1): with t = e / (episodes - 1) (0 for
one episode), linear START + (END - START) t, exponential START (END / START)^t (both ends > 0).
The value is rounded to 9 decimals, so that a schedule gives the same number on every platform
before the scenario turns it into the firmware's integers (alpha_256 = round(256 alpha),
eps16 = round(65536 epsilon): simhost.scenario.Scenario.firmware_params).

Must not import tools.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.errors import InitError

KINDS = ("linear", "exp")


class ScheduleError(InitError):
    """A schedule that cannot be read, or whose values leave their range."""


@dataclass(frozen=True)
class Schedule:
    start: float
    end: float
    kind: str = "linear"

    @classmethod
    def constant(cls, value: float) -> Schedule:
        return cls(float(value), float(value), "linear")

    @classmethod
    def parse(cls, text: str, option: str, lo: float = 0.0, hi: float = 1.0, lo_open: bool = False) -> Schedule:
        """``START[:END[:KIND]]`` with both ends in [lo, hi] ((lo, hi] with lo_open), or one line."""
        usage = (f"{option} takes START[:END[:linear|exp]] with values in {'(' if lo_open else '['}{lo:g}, {hi:g}], "
                 f"e.g. 0.3:0.02 or 0.3:0.02:exp; got {text!r}")
        parts = text.strip().split(":")
        if not 1 <= len(parts) <= 3:
            raise ScheduleError(usage)
        kind = parts[2].strip() if len(parts) == 3 else "linear"
        try:
            start = float(parts[0])
            end = float(parts[1]) if len(parts) >= 2 else start
        except ValueError:
            raise ScheduleError(usage) from None
        if kind not in KINDS:
            raise ScheduleError(usage)
        for v in (start, end):
            if not math.isfinite(v) or not (lo < v if lo_open else lo <= v) or v > hi:
                raise ScheduleError(usage)
        if kind == "exp" and (start <= 0 or end <= 0):
            raise ScheduleError(f"{option} {text}: an exponential schedule needs both ends above 0; use linear "
                                "(START:END) to reach 0")
        return cls(start, end, kind)

    def value(self, e: int, episodes: int) -> float:
        t = e / (episodes - 1) if episodes > 1 else 0.0
        if self.kind == "exp":
            v = self.start * (self.end / self.start) ** t
        else:
            v = self.start + (self.end - self.start) * t
        return round(v, 9)

    def values(self, episodes: int) -> list[float]:
        return [self.value(e, episodes) for e in range(episodes)]

    def text(self) -> str:
        """The form it is parsed from (what the sidecar and the checkpoint record)."""
        if self.start == self.end and self.kind == "linear":
            return f"{self.start:.12g}"
        return f"{self.start:.12g}:{self.end:.12g}" + (":exp" if self.kind == "exp" else "")
