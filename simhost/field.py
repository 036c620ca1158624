"""Scalar fields projected on the arena floor, and how floor sensors sample them.

A field is a grid of values in [0, 1] laid over the whole arena, row 0 at the top (y down):
cell (row, col) covers x in [col*cw, (col+1)*cw), y in [row*ch, (row+1)*ch). Kinds:

- ``cone``: the HRSF of the paper, a central light: 1.0 at the arena's centre, falling linearly
  with distance to 0.0 at the corners (so there is a gradient everywhere, walls included),
  sampled at the cell centres of a `resolution` x `resolution` grid (64 x 64 by default).
- ``quadrants``: the LRSF layout, a 2 x 2 grid, Q1 upper-left, Q2 upper-right, Q3 lower-right,
  Q4 lower-left, with the values (2q - 1) / 8 (0.125, 0.375, 0.625, 0.875), so that the 10-bit
  reading A identifies the quadrant as q = A * 4 // 1024 + 1.
- ``image``: a grey-scale PNG stretched over the arena, black = 0.0, white = 1.0.
- ``uniform``: one value everywhere.

Sampling: ``bilinear`` interpolates between cell centres (a photodiode under a projected image
sees a smooth ramp, and the orbit rules compare three close readings, so steps of one cell would
make them chatter); ``nearest`` returns the cell's value (the default for ``quadrants``, whose
boundaries must stay sharp). Points outside the arena read the nearest edge.
A reading is round(value * 1023), the 10-bit ADC of the HAL contract.

Must not import tools or firmware.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hal.contract import FLOOR_MAX
from hal.errors import InitError

SAMPLINGS = ("bilinear", "nearest")


class FieldImageError(InitError):
    """The image of an ``image`` field is missing or unreadable."""


class Field:
    """A grid of values in [0, 1] over a width_mm x height_mm arena."""

    def __init__(self, grid: np.ndarray, width_mm: float, height_mm: float, sampling: str = "bilinear") -> None:
        if sampling not in SAMPLINGS:
            raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
        g = np.asarray(grid, dtype=np.float64)
        if g.ndim != 2 or g.shape[0] < 1 or g.shape[1] < 1:
            raise ValueError(f"a field grid must be 2-D and non-empty, got shape {g.shape}")
        self.grid = np.clip(g, 0.0, 1.0)
        self.width_mm = float(width_mm)
        self.height_mm = float(height_mm)
        self.sampling = sampling

    # -- constructors ------------------------------------------------------------------

    @classmethod
    def cone(cls, width_mm: float, height_mm: float, resolution: int = 64, sampling: str = "bilinear") -> "Field":
        cw, ch = width_mm / resolution, height_mm / resolution
        cx = (np.arange(resolution) + 0.5) * cw
        cy = (np.arange(resolution) + 0.5) * ch
        dist = np.hypot(cx[None, :] - width_mm / 2.0, cy[:, None] - height_mm / 2.0)
        d_max = np.hypot(width_mm / 2.0, height_mm / 2.0)
        return cls(np.maximum(0.0, 1.0 - dist / d_max), width_mm, height_mm, sampling)

    @classmethod
    def quadrants(cls, width_mm: float, height_mm: float, sampling: str = "nearest") -> "Field":
        grid = np.array([[1.0, 3.0], [7.0, 5.0]]) / 8.0  # rows: top (Q1, Q2), bottom (Q4, Q3)
        return cls(grid, width_mm, height_mm, sampling)

    @classmethod
    def uniform(cls, width_mm: float, height_mm: float, value: float) -> "Field":
        return cls(np.full((1, 1), float(value)), width_mm, height_mm, "nearest")

    @classmethod
    def image(cls, path: str | Path, width_mm: float, height_mm: float, sampling: str = "bilinear") -> "Field":
        from PIL import Image, UnidentifiedImageError

        p = Path(path)
        if not p.is_file():
            raise FieldImageError(f"field image {str(p)!r} does not exist")
        try:
            with Image.open(p) as im:
                grey = np.asarray(im.convert("L"), dtype=np.float64) / 255.0
        except (UnidentifiedImageError, OSError) as exc:
            raise FieldImageError(f"field image {str(p)!r} is not a readable image ({exc})") from exc
        return cls(grey, width_mm, height_mm, sampling)

    # -- sampling ------------------------------------------------------------------------

    def value(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Field value in [0, 1] at arena points (mm), vectorized."""
        rows, cols = self.grid.shape
        # Continuous cell coordinates: cell centres at integers.
        u = np.asarray(x, dtype=np.float64) * (cols / self.width_mm) - 0.5
        v = np.asarray(y, dtype=np.float64) * (rows / self.height_mm) - 0.5
        if self.sampling == "nearest":
            c = np.clip(np.floor(u + 0.5), 0, cols - 1).astype(np.intp)
            r = np.clip(np.floor(v + 0.5), 0, rows - 1).astype(np.intp)
            return self.grid[r, c]
        u = np.clip(u, 0.0, cols - 1.0)
        v = np.clip(v, 0.0, rows - 1.0)
        c0 = np.minimum(np.floor(u).astype(np.intp), max(cols - 2, 0))
        r0 = np.minimum(np.floor(v).astype(np.intp), max(rows - 2, 0))
        c1 = np.minimum(c0 + 1, cols - 1)
        r1 = np.minimum(r0 + 1, rows - 1)
        fu = u - c0
        fv = v - r0
        g = self.grid
        top = g[r0, c0] * (1.0 - fu) + g[r0, c1] * fu
        bot = g[r1, c0] * (1.0 - fu) + g[r1, c1] * fu
        return top * (1.0 - fv) + bot * fv

    def reading(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """10-bit ADC reading 0..1023 (int64) at arena points (mm)."""
        return np.rint(self.value(x, y) * FLOOR_MAX).astype(np.int64)

    def wall_band_max(self, margin_mm: float, step_mm: float = 2.0) -> int:
        """Highest reading within `margin_mm` of any wall.

        An HRSF robot floors its contour at this value, so that the orbit it follows keeps at
        least `margin_mm` from the walls (walls trap robots). For the cone it is the value at
        distance (half side - margin) from the centre.
        """
        xs = np.arange(0.0, self.width_mm + step_mm / 2, step_mm)
        ys = np.arange(0.0, self.height_mm + step_mm / 2, step_mm)
        gx, gy = np.meshgrid(xs, ys)
        to_wall = np.minimum.reduce([gx, self.width_mm - gx, gy, self.height_mm - gy])
        band = to_wall <= margin_mm
        if not band.any():
            return 0
        return int(self.reading(gx[band], gy[band]).max())
