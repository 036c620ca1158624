"""Recording every robot's HAL traffic in a simulation, for replay on other hosts (hal/replay.py).

`RecordingSimHal` is a SimHal that appends each reading it serves and each actuator call it
receives to its robot's event list, in the format hal/replay.py documents; the simulation marks
the start of every step with `begin_tick`. `write_recording` writes the header and the streams.
Recording costs time (one Python list append per value): it is on only with `--record-io`.

Must not import tools.
"""

from __future__ import annotations

import sys
from array import array
from pathlib import Path
from typing import Iterator

from firmware.params import Params
from hal.contract import MSG_MAX
from hal.replay import (
    EV_CLUSTER_SIZE, EV_COVERAGE, EV_DRIVE, EV_FLOOR, EV_LED, EV_NEIGHBORS, EV_OBSTACLE, EV_POSE, EV_RADIO_ID,
    EV_RAND, EV_RECV, EV_RECV_OVERFLOW, EV_SEND, EV_STORE_READ, EV_STORE_WRITE, EV_TICK, EV_TICKS, MAGIC, VERSION,
)
from simhost.simhal import SimHal


_FIXED = {EV_TICK: 1, EV_FLOOR: 3, EV_OBSTACLE: 1, EV_CLUSTER_SIZE: 1, EV_COVERAGE: 1, EV_POSE: 3,
          EV_TICKS: 1, EV_RAND: 1, EV_DRIVE: 2, EV_LED: 1, EV_RECV_OVERFLOW: 1, EV_RADIO_ID: 1}
_COUNTED = (EV_NEIGHBORS, EV_STORE_READ, EV_STORE_WRITE, EV_SEND)


def _length(code: int, count: int) -> int:
    """Words after the code of a counted event whose count word is `count` (RECV n > 0 also
    holds the sender and the distance)."""
    if code == EV_RECV:
        return 1 + (count + 2 if count else 0)
    return 1 + count


def iter_events(words) -> "Iterator[tuple[int, int, list[int]]]":
    """(position, code, values) of each event of one robot's stream (for tools and tests)."""
    p, n = 0, len(words)
    while p < n:
        code = words[p]
        if code in _FIXED:
            k = _FIXED[code]
        elif code in _COUNTED or code == EV_RECV:
            k = _length(code, words[p + 1])
        else:
            raise ValueError(f"recording: unknown event code {code} at word {p}")
        yield p, code, list(words[p + 1:p + 1 + k])
        p += 1 + k


def check_stream(words, robot: int, ticks: int) -> None:
    """Check robot `robot`'s stream as a recording writes it: known event codes, each whole, counts
    in range, TICK 0, 1, 2, ... and at most `ticks` of them (the header's); ValueError "damaged
    recording: ..." in one line otherwise. A replay of a stream that passes this can only stop on
    the firmware's own divergence, never on a cut or damaged file."""
    p, n = 0, len(words)
    seen = 0
    while p < n:
        code = words[p]
        if code in _FIXED:
            k = _FIXED[code]
        elif code in _COUNTED or code == EV_RECV:
            k = _length(code, words[p + 1] if p + 1 < n else 0)
            if p + 1 < n and not 0 <= words[p + 1] <= 0xFFFF:
                raise ValueError(f"damaged recording: robot {robot}'s stream: event at word {p} counts "
                                 f"{words[p + 1]} values")
        else:
            raise ValueError(f"damaged recording: robot {robot}'s stream: word {p} ({code}) is no event code")
        if p + 1 + k > n:
            raise ValueError(f"damaged recording: robot {robot}'s stream ends inside its last event (truncated?)")
        if code == EV_TICK:
            if words[p + 1] != seen:
                raise ValueError(f"damaged recording: robot {robot}'s stream: tick {words[p + 1]:,} where tick {seen:,} "
                                 "was due")
            seen += 1
        p += 1 + k
    if seen > ticks:  # (fewer is a robot whose firmware faulted: the simulator stopped stepping it)
        raise ValueError(f"damaged recording: robot {robot}'s stream holds {seen:,} ticks, the header says {ticks:,}")


class RecordingSimHal(SimHal):
    """A SimHal that records its traffic into `events` (a list of ints)."""

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        self.events: list[int] = []

    def begin_tick(self, tick: int) -> None:
        self.events += (EV_TICK, tick)

    def floor(self, buf3) -> int:
        n = super().floor(buf3)
        self.events += (EV_FLOOR, buf3[0], buf3[1], buf3[2])
        return n

    def obstacle(self) -> int:
        v = super().obstacle()
        self.events += (EV_OBSTACLE, v)
        return v

    def neighbors(self, buf) -> int:
        n = super().neighbors(buf)
        self.events += (EV_NEIGHBORS, n)
        self.events += buf[:n]
        return n

    def cluster_size(self) -> int:
        v = super().cluster_size()
        self.events += (EV_CLUSTER_SIZE, v)
        return v

    def cluster_coverage(self) -> int:
        v = super().cluster_coverage()
        self.events += (EV_COVERAGE, v)
        return v

    def pose(self, buf3) -> int:
        n = super().pose(buf3)
        self.events += (EV_POSE, buf3[0], buf3[1], buf3[2])
        return n

    def ticks(self) -> int:
        v = super().ticks()
        self.events += (EV_TICKS, v)
        return v

    def rand(self) -> int:
        v = super().rand()
        self.events += (EV_RAND, v)
        return v

    def store_read(self, buf) -> int:
        n = super().store_read(buf)
        self.events += (EV_STORE_READ, n)
        self.events += bytes(buf[:n])
        return n

    def recv(self, buf) -> int:
        n = super().recv(buf)
        if n:
            self.events += (EV_RECV, n, self._from, self._dist)
            self.events += buf[:n]
        else:
            self.events += (EV_RECV, 0)
        return n

    def recv_overflow(self) -> int:
        v = super().recv_overflow()
        self.events += (EV_RECV_OVERFLOW, v)
        return v

    def radio_id(self) -> int:
        v = super().radio_id()
        self.events += (EV_RADIO_ID, v)
        return v

    def send(self, buf, n) -> int:
        if type(n) is int and 1 <= n <= min(MSG_MAX, len(buf)):  # (else SimHal refuses it: a fault, no call)
            self.events += (EV_SEND, n)
            self.events += bytes(buf[:n])
        return super().send(buf, n)

    def drive(self, v, w) -> None:
        self.events += (EV_DRIVE, v, w)  # what the firmware asked for, before saturation
        super().drive(v, w)

    def led(self, color) -> None:
        self.events += (EV_LED, color)
        super().led(color)

    def store_write(self, buf) -> int:
        data = bytes(buf)
        self.events += (EV_STORE_WRITE, len(data))
        self.events += data
        return super().store_write(buf)


def write_recording(path: str | Path, controller: str, ticks: int, params: Params, hals: list[RecordingSimHal]) -> Path:
    """Write a recording file (hal/replay.py's format) of these robots' streams."""
    name = controller.encode("ascii")
    values = [int(getattr(params, f)) for f in Params.FIELDS]
    n = len(hals)
    head = [MAGIC, VERSION, n, ticks, len(name), *name, len(values), *values]
    start = len(head) + 2 * n
    offsets, lengths = [], []
    for h in hals:
        offsets.append(start)
        lengths.append(len(h.events))
        start += len(h.events)
    words = array("i", head + offsets + lengths)
    for h in hals:
        words.extend(h.events)
    if words.itemsize != 4:  # pragma: no cover (every platform CPython runs on)
        raise RuntimeError("array('i') is not 32-bit here")
    if sys.byteorder != "little":  # pragma: no cover
        words.byteswap()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("wb") as fh:
        words.tofile(fh)
    return p
