"""Seeded byte corruption on a serial line: `ByteFlipper`, the fault `--fault-flip P` injects.

Each byte is corrupted (one bit flipped) with probability p, in each direction, decided by its
ordinal in that direction's stream, so the same run flips the same bytes however the reads
happen to be chunked. `simhost.serial_link.SerialTransport` applies one per direction.

Must not import tools.
"""

from __future__ import annotations

import numpy as np

from hal.errors import InitError


class ByteFlipper:
    """Flips one bit of each byte with probability `p`, seeded; `count` bytes flipped so far.

    The gaps between flipped bytes are geometric draws from a PCG64 stream of (seed, direction),
    so which bytes are hit depends only on their ordinal in the stream, not on the chunking.
    """

    def __init__(self, p: float, seed: int, direction: int) -> None:
        if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
            raise InitError(f"fault flip: a probability 0..1, got {p!r}")
        self.p = float(p)
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed & (2**63 - 1), direction, 0xF11B])))
        self.count = 0
        self._gap = self._draw() if p > 0 else -1  # bytes to pass before the next flip

    def _draw(self) -> int:
        return int(self._rng.geometric(self.p)) - 1

    def apply(self, buf: bytearray) -> int:
        """Corrupt buf in place; return how many of its bytes were flipped."""
        if self._gap < 0:
            return 0
        n = len(buf)
        i = self._gap
        hit = 0
        while i < n:
            buf[i] ^= 1 << int(self._rng.integers(8))
            hit += 1
            i += 1 + self._draw()
        self._gap = i - n
        self.count += hit
        return hit
