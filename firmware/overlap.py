"""What the range sensor E says about my neighbours: how many, and the largest overlap.

Shared by every controller. `read()` fills a buffer allocated once (one slot per possible
neighbour, TR - 1, at least 1) and keeps the results in attributes; it allocates nothing.

Imports only array, hal and firmware.
"""

from firmware.geometry import GOOD_FRAC, lens_frac
from hal.compat import zeros


class Overlap:
    """Neighbour count `n` and largest overlap fraction `f_max` (Q14) of the last `read()`."""

    def __init__(self, hal, params):
        self.hal = hal
        self.r_c = params.r_c_mm
        size = params.tr - 1
        self.dist = zeros("H", size if size > 0 else 1)
        self.n = 0
        self.f_max = 0

    def nbytes(self):
        return 2 * len(self.dist) + 3 * 4

    def read(self):
        """Read sensor E; return the neighbour count."""
        dist = self.dist
        n = self.hal.neighbors(dist)
        self.n = n
        # Nearest first: the nearest neighbour has the largest overlap.
        self.f_max = lens_frac(dist[0], self.r_c) if n > 0 else 0
        return n

    def too_much(self):
        """1 when some neighbour overlaps more than 2% of a disc."""
        return 1 if self.f_max > GOOD_FRAC else 0
