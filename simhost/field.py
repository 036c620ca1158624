"""Scalar fields projected on the arena floor, and how floor sensors sample them.

A field is a grid of values in [0, 1] laid over the whole arena, row 0 at the top (y down):
cell (row, col) covers x in [col*cw, (col+1)*cw), y in [row*ch, (row+1)*ch). Kinds:

- ``cone``: the HRSF of the paper, a central light: 1.0 at the arena's centre, falling linearly
  with distance to 0.0 at the corners (so there is a gradient everywhere, walls included),
  sampled at the cell centres of a `resolution` x `resolution` grid (64 x 64 by default).
- ``quadrants``: the LRSF layout, a 2 x 2 grid, Q1 upper-left, Q2 upper-right, Q3 lower-right,
  Q4 lower-left, with the values (2q - 1) / 8 (0.125, 0.375, 0.625, 0.875), so that the 10-bit
  reading A identifies the quadrant as q = A * 4 // 1024 + 1.
- ``image``: a grey-scale PNG stretched over the arena, black = 0.0, white = 1.0. An image of
  more than `MAX_IMAGE_PIXELS` (2048 x 2048) pixels is refused from its header, before it is
  decoded: a field holds about 130 bytes a cell (the numpy grid and the plain-Python rows and
  cell corners that `readings` uses; 550 MB measured at 2048 x 2048), and 2048 cells already
  cover the largest arena (16 m) at 8 mm a cell, finer than floor sensors 14 mm apart tell apart.
  A cone's `resolution` has the same bound, `MAX_GRID_SIDE`.
- ``uniform``: one value everywhere.

Sampling: ``bilinear`` interpolates between cell centres (a photodiode under a projected image
sees a smooth ramp, and the orbit rules compare three close readings, so steps of one cell would
make them chatter); ``nearest`` returns the cell's value (the default for ``quadrants``, whose
boundaries must stay sharp). Points outside the arena read the nearest edge.
A reading is round(value * 1023), the 10-bit ADC of the HAL contract.

Compiled by mypyc in the compiled path (`make compiled`, tools/compiled.py), since the plain-Python
sampling (`readings_around`) is a third of an 8-robot sensor frame (10 against 4.7 us compiled, 24
samples): the module must pass mypy, and its annotations are enforced there (a list attribute
must hold a list). The same floats either way (tests/test_compiled.py reruns the sensor and field
tests in the other path).

Must not import tools or firmware.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import numpy as np

from hal.contract import FLOOR_MAX
from hal.errors import InitError

SAMPLINGS = ("bilinear", "nearest")
#: The largest grid a field may have: cells per side of a cone, pixels of an image.
MAX_GRID_SIDE = 2048
MAX_IMAGE_PIXELS = MAX_GRID_SIDE * MAX_GRID_SIDE


#: wall_band_max's answers in this process, by (grid digest, grid shape, width, height, sampling,
#: margin, step); cleared when it holds _BAND_MAX_KEYS of them (a sweep of many arenas).
_BAND_MAX: dict[tuple[bytes, tuple[int, ...], float, float, str, float, float], int] = {}
_BAND_MAX_KEYS = 256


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
        # The grid as Python floats, row by row, and flat: `readings` (plain Python) indexes the
        # rows, `value` (numpy) takes from the flat copy (one gather instead of a 2-D fancy index).
        self._rows: list[list[float]] = self.grid.tolist()
        self._flat = np.ascontiguousarray(self.grid).reshape(-1)
        self._cells: list[tuple[float, float, float, float]] | None = None
        self._corners: np.ndarray | None = None
        rows, cols = self.grid.shape
        # value_at's scale and bounds for x (row 0) and y (row 1).
        self._scale = np.array([[cols / self.width_mm], [rows / self.height_mm]])
        self._uv_max = np.array([[cols - 1.0], [rows - 1.0]])
        self._cr_max = np.array([[max(cols - 2, 0)], [max(rows - 2, 0)]], dtype=np.intp)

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
        too_big = (f"field image {str(p)!r}: more than {MAX_IMAGE_PIXELS:,} pixels ({MAX_GRID_SIDE} x {MAX_GRID_SIDE}) are refused before "
                   "decoding; scale the image down")
        try:
            # Image.open reads the header only: the size is known before a pixel is decoded.
            # PIL's own bomb limit is kept (its warning becomes an error) for formats whose
            # frames are larger than the size the header declares.
            with warnings.catch_warnings():
                warnings.simplefilter("error", Image.DecompressionBombWarning)
                with Image.open(p) as im:
                    w, h = im.size
                    if w * h > MAX_IMAGE_PIXELS:
                        raise FieldImageError(f"{too_big}: it is {w} x {h}")
                    grey = np.asarray(im.convert("L"), dtype=np.float64) / 255.0
        except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
            raise FieldImageError(f"{too_big} ({exc})") from exc
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
            raise FieldImageError(f"field image {str(p)!r} is not a readable image ({exc})") from exc
        return cls(grey, width_mm, height_mm, sampling)

    # -- sampling ------------------------------------------------------------------------

    def value(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Field value in [0, 1] at arena points (mm), vectorized."""
        return self.value_at(np.stack(np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))))

    def value_at(self, p: np.ndarray) -> np.ndarray:
        """`value` at the points p[0] (x), p[1] (y): p is [2, ...] float64, and may be written
        over. x and y go through each step together, as one array of 2 m elements (with a
        [2, 1] bound or scale where they differ), so that a sample takes about half the numpy
        calls of x and y apart (what costs at a frame's few thousand points is numpy's time
        per call); every element sees the same operations in the same order as before."""
        rows, cols = self.grid.shape
        shape = p.shape[1:]
        # Continuous cell coordinates: cell centres at integers.
        uv = p.reshape(2, -1)
        uv *= self._scale
        uv -= 0.5
        if self.sampling == "nearest":
            uv += 0.5
            np.floor(uv, out=uv)
            np.clip(uv, 0.0, self._uv_max, out=uv)
            cr = uv.astype(np.intp)
            k = cr[1]
            k *= cols
            k += cr[0]
            return self._flat.take(k).reshape(shape)
        # Clamped in place (the clip of u >= 0 and <= cols - 1; u is never -0.0 here).
        np.maximum(uv, 0.0, out=uv)
        np.minimum(uv, self._uv_max, out=uv)
        cr = uv.astype(np.intp)  # u >= 0: truncation is floor
        np.minimum(cr, self._cr_max, out=cr)
        f = np.subtract(uv, cr, out=uv)  # fu, fv
        # The four corners of each cell, c1 = min(c0 + 1, cols - 1) and r1 likewise, one table
        # row each, indexed by the cell: one gather, no index arithmetic per point.
        k = cr[1]
        k *= max(cols - 2, 0) + 1
        k += cr[0]
        t = self._corner_table().take(k, axis=1)  # [4, m]: g00, g01, g10, g11
        g = 1.0 - f  # gu, gv
        tb = t[0::2]  # (top, bottom) = (g00, g10) * gu + (g01, g11) * fu
        tb *= g[0]
        t[1::2] *= f[0]
        tb += t[1::2]
        top = tb[0]
        top *= g[1]
        bot = tb[1]
        bot *= f[1]
        top += bot
        return top.reshape(shape)

    def _corner_table(self) -> np.ndarray:
        """[4, cells]: g[r0, c0], g[r0, c1], g[r1, c0], g[r1, c1] for every cell (r0, c0) a
        bilinear sample can start from (c0 <= cols - 2, r0 <= rows - 2), row by row."""
        table = self._corners
        if table is None:
            g = self.grid
            rows, cols = g.shape
            c_hi = max(cols - 2, 0)
            r_hi = max(rows - 2, 0)
            dc = 1 if cols > 1 else 0
            dr = 1 if rows > 1 else 0
            c = np.arange(c_hi + 1)
            r = np.arange(r_hi + 1)[:, None]
            table = self._corners = np.stack(
                [g[r + a, c + b].reshape(-1) for a, b in ((0, 0), (0, dc), (dr, 0), (dr, dc))])
        return table

    def readings(self, xs: list[float], ys: list[float]) -> list[int]:
        """`reading` at the points (xs[k], ys[k]), in plain Python: the same integers, bit for
        bit (the same float operations in the same order), without numpy's per-call cost, which
        dominates for the few dozen points of a small swarm."""
        zero = [0.0] * len(xs)
        return self.readings_around(xs, ys, zero, zero, 0.0)

    def readings_around(
        self, xs: list[float], ys: list[float], cs: list[float], ss: list[float], dist: float, per: int = 1
    ) -> list[int]:
        """`readings` at `per` points around each centre: (xs[k] + dist * cs[per k + m],
        ys[k] + dist * ss[per k + m]) for m < per, in that order (a robot's floor sensors, with
        cs, ss the cosines and sines of their angles). dist = 0 gives the centres themselves."""
        rows_n = len(self._rows)
        cols = len(self._rows[0])
        su = cols / self.width_mm
        sv = rows_n / self.height_mm
        g = self._rows
        out: list[int] = []
        append = out.append
        floor = math.floor  # u, v >= 0 below: the same as int(), and cheaper
        steps = range(per)
        it = iter(zip(cs, ss))
        if self.sampling == "nearest":
            cmax = cols - 1
            rmax = rows_n - 1
            for x0, y0 in zip(xs, ys):
                for _ in steps:
                    c, s = next(it)
                    col = floor((x0 + dist * c) * su - 0.5 + 0.5)
                    row = floor((y0 + dist * s) * sv - 0.5 + 0.5)
                    col = 0 if col < 0 else (cmax if col > cmax else col)
                    row = 0 if row < 0 else (rmax if row > rmax else row)
                    append((g[row][col] * FLOOR_MAX).__round__())
            return out
        umax = cols - 1.0
        vmax = rows_n - 1.0
        cells = self._cells
        if cells is None:
            # The four corners of every cell's interpolation, (r0, c0), (r0, c1), (r1, c0),
            # (r1, c1) with c1 = min(c0 + 1, cols - 1) and r1 likewise, at index r0 * cols + c0:
            # one lookup a sample instead of six. The last column and row are cells too, so a
            # sample at u = cols - 1 (or v = rows - 1) needs no clamp of c0 to cols - 2: there
            # c0 = cols - 1, fu = 0 reads g[c0] * 1 + g[c0] * 0, the very float that c0 = cols - 2,
            # fu = 1 reads (g * 0 + g[cols - 1] * 1), and so for rows (values are finite, >= 0).
            cells = self._cells = [
                (g[r][c], g[r][min(c + 1, cols - 1)], g[min(r + 1, rows_n - 1)][c],
                 g[min(r + 1, rows_n - 1)][min(c + 1, cols - 1)])
                for r in range(rows_n) for c in range(cols)
            ]
        full = FLOOR_MAX
        for x0, y0 in zip(xs, ys):
            for _ in steps:
                c, s = next(it)
                u = (x0 + dist * c) * su - 0.5
                v = (y0 + dist * s) * sv - 0.5
                if u < 0.0:
                    u = 0.0
                elif u > umax:
                    u = umax
                if v < 0.0:
                    v = 0.0
                elif v > vmax:
                    v = vmax
                c0 = floor(u)
                r0 = floor(v)
                fu = u - c0
                fv = v - r0
                gu = 1.0 - fu
                g00, g01, g10, g11 = cells[r0 * cols + c0]
                # float.__round__: round() itself (half to even, an int), without its lookup.
                append((((g00 * gu + g01 * fu) * (1.0 - fv) + (g10 * gu + g11 * fu) * fv) * full).__round__())
        return out

    def reading(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """10-bit ADC reading 0..1023 (int64) at arena points (mm)."""
        return self.reading_at(np.stack(np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))))

    def reading_at(self, p: np.ndarray) -> np.ndarray:
        """`reading` at the points p[0] (x), p[1] (y), p [2, ...] float64 (written over):
        `value_at`'s values, scaled and rounded in place."""
        v = self.value_at(p)
        v *= FLOOR_MAX
        np.rint(v, out=v)
        return v.astype(np.int64)

    def wall_band_max(self, margin_mm: float, step_mm: float = 2.0) -> int:
        """Highest reading within `margin_mm` of any wall.

        An HRSF robot floors its contour at this value, so that the orbit it follows keeps at
        least `margin_mm` from the walls (walls trap robots). For the cone it is the value at
        distance (half side - margin) from the centre.

        Remembered per process (`_BAND_MAX`) by what the answer depends on: the grid's bytes (a
        digest), its shape, the arena, the sampling, the margin and the step. Every trial of an
        experiment builds its own Field of the same grid, and sampling the band took 1.3 ms (the
        quadrants) to 2.8 ms (a 64 x 64 cone) each; the grid's SHA-256 takes ~50 us.
        """
        key = (hashlib.sha256(self.grid.tobytes()).digest(), tuple(self.grid.shape),
               self.width_mm, self.height_mm, self.sampling, float(margin_mm), float(step_mm))
        best = _BAND_MAX.get(key)
        if best is None:
            best = self._wall_band_max(margin_mm, step_mm)
            if len(_BAND_MAX) >= _BAND_MAX_KEYS:
                _BAND_MAX.clear()
            _BAND_MAX[key] = best
        return best

    def _wall_band_max(self, margin_mm: float, step_mm: float) -> int:
        """wall_band_max, sampled."""
        xs = np.arange(0.0, self.width_mm + step_mm / 2, step_mm)
        ys = np.arange(0.0, self.height_mm + step_mm / 2, step_mm)
        # The grid points within the margin lie in four strips along the walls: rows near the
        # top or bottom (every column) and columns near the left or right (every row). Only
        # those are sampled: the whole grid of a 20 m arena is 10^8 points, gigabytes.
        rows = (ys <= margin_mm) | (self.height_mm - ys <= margin_mm)
        cols = (xs <= margin_mm) | (self.width_mm - xs <= margin_mm)
        best = -1
        if rows.any():
            gx, gy = np.meshgrid(xs, ys[rows])
            best = max(best, int(self.reading(gx, gy).max()))
        if cols.any():
            gx, gy = np.meshgrid(xs[cols], ys)
            best = max(best, int(self.reading(gx, gy).max()))
        return best if best >= 0 else 0
