"""Real-time pacing of the plant: SYNC(t) no earlier than t / TICK_HZ of wall time after the start.

Unpaced, the plant ticks as fast as its nodes and its pose input let it; a real robot's motors
then get DRIVEs far faster than it moves. `Pacer.wait(t)`, called by `simhost.plant.BusPlant`
just before it sends SYNC(t) (`lcn run --realtime`), sleeps until tick t is due: the start (the
first tick paced) plus (t - first) / hz seconds, on a fixed schedule. A tick that is already due
when it is asked for does not sleep and is counted as an overrun: the work of the tick before it
(readings, the nodes' answers, the pose input, physics) took longer than its period. The schedule
does not slip after an overrun: the ticks behind go out at once until the plant is back on time,
so tick t stays at t / hz of wall time and a camera's "now" is the plant's tick.

`clock` and `sleep` are injectable (tests use a fake clock: no timed assertions).

Must not import tools.
"""

from __future__ import annotations

import time
from typing import Callable

from hal.contract import TICK_HZ
from hal.errors import InitError


class Pacer:
    """Hold each tick's SYNC until it is due; count the ticks that were late (see the module docstring).

    :param hz: ticks per second of wall time (hal.contract.TICK_HZ).
    :param clock: seconds, monotonic (time.monotonic).
    :param sleep: sleeps that many seconds (time.sleep).
    """

    def __init__(self, hz: float = TICK_HZ, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not (isinstance(hz, (int, float)) and 0 < hz <= 10_000):
            raise InitError(f"real-time pacing: {hz!r} ticks per second; want 0 < hz <= 10000 (TICK_HZ is {TICK_HZ})")
        self.hz = float(hz)
        self.period_s = 1.0 / self.hz
        self.clock = clock
        self.sleep = sleep
        self.first: int | None = None  # the first tick paced, due at `start`
        self.start = 0.0
        self.ticks = 0  # ticks paced
        self.overruns = 0  # ... already due when asked for (their period overran)
        self.max_late_s = 0.0  # the most a SYNC went out after it was due
        self.slept_s = 0.0  # wall time spent waiting for ticks to fall due

    def due(self, tick: int) -> float:
        """When tick `tick`'s SYNC may go out (clock seconds)."""
        return self.start + (tick - (self.first or 0)) / self.hz

    def wait(self, tick: int) -> None:
        """Return when tick `tick` is due (at once, counted as an overrun, if it already is)."""
        now = self.clock()
        if self.first is None:
            self.first, self.start = tick, now
            self.ticks = 1
            return
        self.ticks += 1
        left = self.due(tick) - now
        if left <= 0:
            self.overruns += 1
            self.max_late_s = max(self.max_late_s, -left)
            return
        self.sleep(left)
        self.slept_s += left

    def summary(self) -> dict:
        """summary.json's ``link.realtime``."""
        return {"tick_hz": self.hz, "ticks": self.ticks, "overruns": self.overruns,
                "max_late_ms": round(1000.0 * self.max_late_s, 3), "slept_s": round(self.slept_s, 3)}


def pacing_line(r: dict) -> str:
    """The printed part of ``link.realtime``."""
    line = f"paced at {r['tick_hz']:g} Hz: {r['overruns']:,} of {r['ticks']:,} tick(s) overran their period"
    if r["overruns"]:
        line += f" (the latest SYNC {r['max_late_ms']:,.1f} ms behind)"
    return line
