"""How much memory a trial will take, estimated before anything is built, and the memory there is.

`check_memory(scenario, record_every, record_io)` refuses, in one line with the estimate, a
trial that would not fit in the memory this process can still get (a 100,000-robot swarm was
OOM-killed at 24 GB: the estimate below says 29 GB). The run path calls it before it builds a
`Simulation`; nothing is allocated to make the estimate.

The model and its constants come from measurements (CPython 3.11, pymunk 7.4, numpy 2: RSS growth
of building a Simulation and stepping it, at 1,000 to 32,000 robots; reproduce with
tests/test_footprint.py, which checks the estimate against a measured build):

- per robot, about 11 KB to build (pymunk body, shape and control body with its joints, the HAL,
  its random generator, the controller's objects) and 2.5-4 KB of per-tick working arrays;
- per robot *pair*, 2 bytes: every controller keeps a uint16 neighbour buffer of TR entries, so
  the swarm's buffers grow as robots squared (2.1 B x N^2 measured; 21 GB at 100,000 robots);
- per robot per recorded frame, 26 bytes of trace (x, y, heading float64; LED and state uint8),
  held twice while the result arrays are made;
- with --record-io, about 330 bytes per robot per tick of Python lists, and the int32 file image.

Must not import tools.
"""

from __future__ import annotations

import os
from pathlib import Path

from hal.errors import InitError
from simhost.scenario import Scenario

#: Imports' caches, the first tick's lazily built tables, the PNG at the end.
FIXED_BYTES = 100 * 2**20
#: Build plus per-tick working memory per robot (measured 11 + 4 KB), rounded up.
ROBOT_BYTES = 16 * 2**10
#: Each robot's uint16 neighbour buffer of TR entries (measured 2.1 B per robot squared).
PAIR_BYTES = 2.2
#: Trace per robot per recorded frame: 3 float64 + 2 uint8, twice (lists, then arrays).
FRAME_ROBOT_BYTES = 2 * (3 * 8 + 2)
#: --record-io per robot per tick: list items (measured 330 B) and the int32 copy written out.
IO_TICK_ROBOT_BYTES = 500


class MemoryEstimateError(InitError):
    """A trial would need more memory than this machine can give it."""


def estimate_bytes(sc: Scenario, record_every: int = 10, record_io: bool = False) -> int:
    """Peak memory a trial of `sc` takes beyond what this process holds already (bytes)."""
    n = sc.robots
    frames = sc.ticks // max(1, record_every) + 2
    total = FIXED_BYTES + ROBOT_BYTES * n + PAIR_BYTES * n * n + FRAME_ROBOT_BYTES * frames * n
    if record_io:
        total += IO_TICK_ROBOT_BYTES * sc.ticks * n
    return int(total)


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def available_bytes() -> int | None:
    """Memory this process can still get: MemAvailable, capped by a cgroup's limit (containers),
    or physical memory where /proc is absent; None when nothing says."""
    found: list[int] = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append(int(line.split()[1]) * 1024)
                break
    except (OSError, ValueError, IndexError):
        pass
    cg = Path("/sys/fs/cgroup")
    for limit_file, usage_file in (("memory.max", "memory.current"),  # cgroup v2
                                   ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes")):  # v1
        limit, usage = _read_int(cg / limit_file), _read_int(cg / usage_file)
        if limit is not None and usage is not None and limit < 2**60:  # v1 says "no limit" with a huge number
            found.append(max(0, limit - usage))
    if not found:
        try:
            found.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (AttributeError, ValueError, OSError):
            return None
    return min(found)


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def check_memory(sc: Scenario, record_every: int = 10, record_io: bool = False,
                 available: int | None = None) -> int:
    """The estimate (bytes); a MemoryEstimateError of one line when it exceeds `available`
    (default: `available_bytes()`; no check when that is unknown)."""
    need = estimate_bytes(sc, record_every, record_io)
    have = available_bytes() if available is None else available
    if have is not None and need > have:
        n = sc.robots
        parts = (f"{_gb(ROBOT_BYTES * n)} for the robots, {_gb(PAIR_BYTES * n * n)} for their TR-long neighbour "
                 f"buffers, {_gb(FRAME_ROBOT_BYTES * (sc.ticks // max(1, record_every) + 2) * n)} for the trace")
        if record_io:
            parts += f", {_gb(IO_TICK_ROBOT_BYTES * sc.ticks * n)} for --record-io"
        raise MemoryEstimateError(
            f"{n:,} robots x {sc.ticks:,} ticks need about {_gb(need)} of memory ({parts}), more than the "
            f"{_gb(have)} available; use fewer robots or ticks, a larger --record-every, or no --record-io")
    return need
