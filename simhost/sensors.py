"""The robots' sensors A-F, computed for all robots at once from the world's state.

One `SensorFrame` per tick holds every reading the HAL serves, already converted to the HAL's
integers and to Python lists (a HAL call then indexes a list instead of a numpy array, which is
several times faster per call). Geometry, as ARCHITECTURE.md gives it:

- floor A, B, C: the field under three points 20 mm from the centre at 0, -45 and +45 degrees
  from the heading (B left, C right in the y-down frame);
- obstacle D: two contact points on the rim at -45 (bit 0) and +45 (bit 1) degrees; a bit is set
  when a wall, an obstacle or another robot's body lies within `contact_range_mm` (5) of it;
- range E: centre distances of the robots at distance < 2 r_c, floored to whole mm (so
  "d_mm < 2 r_c" in firmware agrees with the tracker's "d < 2 r_c"), nearest first, ties by id;
- tracker: cluster size (connected components, edge iff d < 2 r_c) and, lazily, the union area
  of each cluster (exact, `simhost.metrics`), as a fraction of TR pi r_c^2 in 1/1024;
- position F: x, y rounded to mm, heading in mrad in [0, 6283).

Two ways to build a frame, chosen by the swarm's size, give the same frame bit for bit: up to
`SensorModel.python_max` robots (PYTHON_MAX, 32) in plain Python, where numpy's cost per call
(about a microsecond, some sixty calls a frame) would outweigh the work; beyond, in numpy, with
the neighbour search of `simhost.spatial.close_pairs` (a k-d tree beyond a few dozen robots) and
labels from `simhost.spatial.components`, so no step is O(n^2) at scale. Both take sines and
cosines (and every `hypot`) from numpy, so the floats they compare and floor are the same; the
rest is +, -, *, / and comparisons, which IEEE 754 makes the same in Python and numpy.
`tests/test_sensors.py` checks the two paths against each other.

Must not import tools or firmware.
"""

from __future__ import annotations

import math

import numpy as np

from hal.contract import COVERAGE_ONE, HEADING_MRAD
from simhost.field import Field
from simhost.metrics import cluster_union, union_area_per_disc
from simhost.spatial import close_pairs, components
from simhost.world import Obstacle

FLOOR_SENSOR_DISTANCE_MM = 20.0
FLOOR_SENSOR_ANGLES = (0.0, -math.pi / 4.0, math.pi / 4.0)  # A (centre), B (left), C (right)
CONTACT_ANGLES = (-math.pi / 4.0, math.pi / 4.0)  # bit 0 (left), bit 1 (right)
CONTACT_RANGE_MM = 5.0
UINT16_MAX = 65535


_NO_XY = np.zeros((0, 2))
_NO_LABELS = np.zeros(0, dtype=np.int64)


class SensorFrame:
    """Every reading of one tick, as HAL integers. Built by `SensorModel.frame`.

    `floor[k]` and `pose[k]` are tuples (a, b, c) and (x, y, heading); `obstacle`, `cluster_size`,
    `nb_count`, `nb_start` and `nb_dist` lists of ints. `pairs` and `labels` (numpy, for the
    metrics and the coverage) are built on first use.
    """

    __slots__ = (
        "floor", "obstacle", "nb_dist", "nb_start", "nb_count", "cluster_size", "_pose", "_pose_src",
        "xy", "_labels", "_label_list", "_pairs", "_pair_lists", "_model", "_coverage", "contrib",
    )

    def __init__(self) -> None:
        self.floor: list[tuple[int, int, int]] = []
        self.obstacle: list[int] = []
        self.nb_dist: list[int] = []  # all robots' neighbour distances, robot by robot
        self.nb_start: list[int] = []  # robot k's distances are nb_dist[nb_start[k]:...+nb_count[k]]
        self.nb_count: list[int] = []
        self.cluster_size: list[int] = []
        self._pose: list[tuple[int, int, int]] | None = []
        self._pose_src: tuple | None = None
        self.xy: np.ndarray = _NO_XY  # the positions these readings were taken at
        self._labels: np.ndarray | None = _NO_LABELS
        self._label_list: list[int] | None = None
        self._pairs: tuple | None = ()
        self._pair_lists: tuple | None = None
        self._model = None
        self._coverage: list[int] | None = None
        #: Each robot's share of the union area (`simhost.metrics.union_area_per_disc`), once
        #: the coverage has been computed this tick; None before.
        self.contrib: np.ndarray | None = None

    @property
    def labels(self) -> np.ndarray:
        """Cluster label per robot, int64 [n] (`simhost.spatial.components`)."""
        if self._labels is None:
            self._labels = np.array(self._label_list, dtype=np.int64)
        return self._labels

    @labels.setter
    def labels(self, value: np.ndarray) -> None:
        self._labels = value

    @property
    def pose(self) -> list[tuple[int, int, int]]:
        """Position F per robot, (x mm, y mm, heading mrad); computed on first use (the HRSF
        controllers never ask), from a copy of the positions taken with the frame."""
        if self._pose is None:
            self._pose = self._model._pose_of(*self._pose_src)
        return self._pose

    @pose.setter
    def pose(self, value: list[tuple[int, int, int]]) -> None:
        self._pose = value

    @property
    def pairs(self) -> tuple:
        """(i, j, d): the close pairs, i < j and d < 2 r_c, sorted by (i, j), as from
        `simhost.spatial.close_pairs`."""
        if self._pairs is None:
            pi, pj, pd = self._pair_lists
            self._pairs = (np.array(pi, dtype=np.int64), np.array(pj, dtype=np.int64), np.array(pd, dtype=np.float64))
        return self._pairs

    @pairs.setter
    def pairs(self, value: tuple) -> None:
        self._pairs = value

    def coverage(self, k: int) -> int:
        """Robot k's cluster coverage, 0..1024, computed on first use in this tick."""
        if self._coverage is None:
            self._coverage = self._model.coverage(self)
        return self._coverage[k]


#: Up to this many robots, `SensorModel.frame` works in plain Python (see the module docstring).
PYTHON_MAX = 32
_FLOOR_ANGLES = np.array(FLOOR_SENSOR_ANGLES)[None, :]
_CONTACT_ANGLES = np.array(CONTACT_ANGLES)[None, :]
_TWO_PI = 2.0 * math.pi


def _py_close_pairs(xs: list[float], ys: list[float], radius: float) -> tuple[list[int], list[int], list[float]]:
    """`simhost.spatial.close_pairs` for a few points, as lists: the same pairs, in the same
    (i, j) order, with the same d (np.hypot of the same differences)."""
    n = len(xs)
    # A pair is a candidate when its squared distance is below the radius squared with a
    # margin far above the rounding of either side; np.hypot then decides "d < radius" exactly.
    r2 = (radius * (1.0 + 1e-9)) ** 2
    ci: list[int] = []
    cj: list[int] = []
    cdx: list[float] = []
    cdy: list[float] = []
    for a in range(n - 1):
        xa = xs[a]
        ya = ys[a]
        for b in range(a + 1, n):
            dx = xs[b] - xa
            if dx * dx < r2:
                dy = ys[b] - ya
                if dx * dx + dy * dy < r2:
                    ci.append(a)
                    cj.append(b)
                    cdx.append(dx)
                    cdy.append(dy)
    if not ci:
        return ci, cj, []
    d = np.hypot(np.array(cdx), np.array(cdy)).tolist()
    pi: list[int] = []
    pj: list[int] = []
    pd: list[float] = []
    for a, b, dd in zip(ci, cj, d):
        if dd < radius:
            pi.append(a)
            pj.append(b)
            pd.append(dd)
    return pi, pj, pd


class SensorModel:
    """Computes `SensorFrame`s for one arena: its field, walls, obstacles and radii.

    :param python_max: frames of up to this many robots are built in plain Python, larger ones
        with numpy (the same frame either way; tests set it to compare the two).
    """

    def __init__(
        self,
        field: Field,
        width_mm: float,
        height_mm: float,
        robot_radius_mm: float,
        coverage_radius_mm: float,
        total_robots: int,
        obstacles: tuple[Obstacle, ...] = (),
        contact_range_mm: float = CONTACT_RANGE_MM,
        python_max: int = PYTHON_MAX,
    ) -> None:
        self.field = field
        self.width_mm = float(width_mm)
        self.height_mm = float(height_mm)
        self.robot_radius_mm = float(robot_radius_mm)
        self.r_c = float(coverage_radius_mm)
        self.total_robots = int(total_robots)
        self.contact_range_mm = float(contact_range_mm)
        self.obstacles = tuple(obstacles)
        self.best_union = self.total_robots * math.pi * self.r_c**2
        self.python_max = int(python_max)

    def pairs(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Close pairs (i < j, d < 2 r_c), the one neighbour search of a tick."""
        return close_pairs(xy, 2.0 * self.r_c)

    def frame(self, xy: np.ndarray, heading: np.ndarray, pairs=None) -> SensorFrame:
        """All readings for robots at `xy` [n, 2] (mm) with `heading` [n] (rad)."""
        if len(xy) <= self.python_max:
            return self._frame_py(xy, heading, pairs)
        return self._frame_np(xy, heading, pairs)

    # -- small swarms: plain Python ------------------------------------------------------

    def _frame_py(self, xy: np.ndarray, heading: np.ndarray, pairs) -> SensorFrame:
        n = len(xy)
        f = SensorFrame()
        f._model = self
        f.xy = xy
        xs = xy[:, 0].tolist()
        ys = xy[:, 1].tolist()
        # Angles as the numpy path makes them ([n, 3], heading + 0, -45, +45 degrees); the
        # contact points use the last two columns, which are the contact angles.
        ang = heading[:, None] + _FLOOR_ANGLES
        cs = np.cos(ang).ravel().tolist()
        ss = np.sin(ang).ravel().tolist()
        if pairs is None:
            pi, pj, pd = _py_close_pairs(xs, ys, 2.0 * self.r_c)
            f._pairs = None
            f._pair_lists = (pi, pj, pd)
        else:
            f._pairs = pairs
            pi, pj, pd = (a.tolist() for a in pairs)

        # Floor A, B, C.
        dist = FLOOR_SENSOR_DISTANCE_MM
        fx: list[float] = []
        fy: list[float] = []
        for k in range(n):
            x = xs[k]
            y = ys[k]
            b = 3 * k
            fx.append(x + dist * cs[b])
            fx.append(x + dist * cs[b + 1])
            fx.append(x + dist * cs[b + 2])
            fy.append(y + dist * ss[b])
            fy.append(y + dist * ss[b + 1])
            fy.append(y + dist * ss[b + 2])
        rd = self.field.readings(fx, fy)
        f.floor = list(zip(rd[0::3], rd[1::3], rd[2::3]))

        # Contact D: the two rim points, against walls, obstacles and other robots.
        r = self.robot_radius_mm
        rng = self.contact_range_mm
        w = self.width_mm
        h = self.height_mm
        px: list[float] = []  # left, right, left, right, ...
        py: list[float] = []
        hit: list[bool] = []
        for k in range(n):
            x = xs[k]
            y = ys[k]
            b = 3 * k
            lx = x + r * cs[b + 1]
            ly = y + r * ss[b + 1]
            rx = x + r * cs[b + 2]
            ry = y + r * ss[b + 2]
            px.append(lx)
            px.append(rx)
            py.append(ly)
            py.append(ry)
            hit.append(lx < rng or w - lx < rng or ly < rng or h - ly < rng)
            hit.append(rx < rng or w - rx < rng or ry < rng or h - ry < rng)
        if self.obstacles:
            ax = np.array(px).reshape(-1, 2)
            ay = np.array(py).reshape(-1, 2)
            near = np.zeros(ax.shape, dtype=bool)
            for ob in self.obstacles:
                near |= ob.distance(ax, ay) < rng
            hit = [a or b for a, b in zip(hit, near.ravel().tolist())]
        reach = 2.0 * r + rng
        if reach > 2.0 * self.r_c:  # coverage discs smaller than contact reach: search again
            ci, cj, cd = _py_close_pairs(xs, ys, reach)
        else:
            ci, cj, cd = pi, pj, pd
        src: list[int] = []
        ddx: list[float] = []
        ddy: list[float] = []
        for a, b, d in zip(ci, cj, cd):
            if d < reach:
                for s_, t_ in ((a, b), (b, a)):
                    xt = xs[t_]
                    yt = ys[t_]
                    src.append(2 * s_)
                    ddx.append(px[2 * s_] - xt)
                    ddy.append(py[2 * s_] - yt)
                    src.append(2 * s_ + 1)
                    ddx.append(px[2 * s_ + 1] - xt)
                    ddy.append(py[2 * s_ + 1] - yt)
        if src:
            gap = np.hypot(np.array(ddx), np.array(ddy)).tolist()
            for m, g in zip(src, gap):
                if g - r < rng:
                    hit[m] = True
        f.obstacle = [int(a) | (int(b) << 1) for a, b in zip(hit[0::2], hit[1::2])]

        # Range E: each robot's neighbours, nearest first, ties by index.
        nb: list[list] = [[] for _ in range(n)]
        for a, b, d in zip(pi, pj, pd):
            nb[a].append((d, b))
            nb[b].append((d, a))
        nb_dist: list[int] = []
        nb_start: list[int] = []
        nb_count: list[int] = []
        for lst in nb:
            nb_start.append(len(nb_dist))
            nb_count.append(len(lst))
            if lst:
                if len(lst) > 1:
                    lst.sort()
                for d, _ in lst:
                    q = int(d)
                    nb_dist.append(q if q < UINT16_MAX else UINT16_MAX)
        f.nb_dist = nb_dist
        f.nb_start = nb_start
        f.nb_count = nb_count

        # Tracker: clusters are connected components; roots are hooked under the smaller root,
        # so each root is its component's smallest index and labels come out canonical.
        parent = list(range(n))
        for a, b in zip(pi, pj):
            while parent[a] != a:
                a = parent[a]
            while parent[b] != b:
                b = parent[b]
            if a < b:
                parent[b] = a
            elif b < a:
                parent[a] = b
        labels = [0] * n
        sizes: list[int] = []
        for k in range(n):
            root = k
            while parent[root] != root:
                root = parent[root]
            if root == k:
                labels[k] = len(sizes)
                sizes.append(1)
            else:
                lab = labels[root]
                labels[k] = lab
                sizes[lab] += 1
        f._labels = None
        f._label_list = labels
        f.cluster_size = [sizes[lab] for lab in labels]

        # Position F, when first asked for.
        f._pose = None
        f._pose_src = (xs, ys, heading.tolist())
        return f

    # -- large swarms: numpy -------------------------------------------------------------

    def _frame_np(self, xy: np.ndarray, heading: np.ndarray, pairs) -> SensorFrame:
        n = len(xy)
        i, j, d = self.pairs(xy) if pairs is None else pairs
        f = SensorFrame()
        f._model = self
        f.xy = xy
        f._pairs = (i, j, d)
        rd = self._floor(xy, heading)
        f.floor = list(zip(rd[:, 0].tolist(), rd[:, 1].tolist(), rd[:, 2].tolist()))
        f.obstacle = self._obstacle(xy, heading, i, j, d).tolist()
        self._neighbors(f, n, i, j, d)
        labels = components(n, i, j)
        f._labels = labels
        sizes = np.bincount(labels, minlength=1)
        f.cluster_size = sizes[labels].tolist()
        f._pose = None
        f._pose_src = (xy[:, 0].copy(), xy[:, 1].copy(), heading.copy())
        return f

    def _floor(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        angles = heading[:, None] + _FLOOR_ANGLES
        px = xy[:, 0:1] + FLOOR_SENSOR_DISTANCE_MM * np.cos(angles)
        py = xy[:, 1:2] + FLOOR_SENSOR_DISTANCE_MM * np.sin(angles)
        return self.field.reading(px, py)

    def contact_points(self, xy: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[n, 2] x and y of the two contact points (left, right) on each robot's rim."""
        angles = heading[:, None] + _CONTACT_ANGLES
        r = self.robot_radius_mm
        return xy[:, 0:1] + r * np.cos(angles), xy[:, 1:2] + r * np.sin(angles)

    def _obstacle(self, xy, heading, i, j, d) -> np.ndarray:
        n = len(xy)
        px, py = self.contact_points(xy, heading)
        rng = self.contact_range_mm
        # Distance from each contact point to the nearest wall face.
        hit = (px < rng) | (self.width_mm - px < rng) | (py < rng) | (self.height_mm - py < rng)
        for ob in self.obstacles:
            hit |= ob.distance(px, py) < rng
        # Robots: only pairs whose bodies are within reach of a contact point can trip it.
        reach = 2.0 * self.robot_radius_mm + rng
        if reach > 2.0 * self.r_c:  # coverage discs smaller than contact reach: search again
            i, j, d = close_pairs(xy, reach)
        near = d < reach
        if near.any():
            a, b = i[near], j[near]
            src = np.concatenate([a, b])
            dst = np.concatenate([b, a])
            dd = np.hypot(px[src] - xy[dst, 0:1], py[src] - xy[dst, 1:2]) - self.robot_radius_mm
            touched = dd < rng  # [pairs, 2]
            np.logical_or.at(hit, src, touched)
        bits = hit[:, 0].astype(np.int64) | (hit[:, 1].astype(np.int64) << 1)
        return bits if n else np.zeros(0, dtype=np.int64)

    def _neighbors(self, f: SensorFrame, n: int, i, j, d) -> None:
        src = np.concatenate([i, j])
        dst = np.concatenate([j, i])
        dd = np.concatenate([d, d])
        order = np.lexsort((dst, dd, src))
        counts = np.bincount(src, minlength=n) if n else np.zeros(0, dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if n else counts
        f.nb_dist = np.minimum(np.floor(dd[order]), UINT16_MAX).astype(np.int64).tolist()
        f.nb_start = starts.tolist()
        f.nb_count = counts.tolist()

    @staticmethod
    def _pose_of(xs, ys, hs) -> list[tuple[int, int, int]]:
        """Position F from x, y and heading: Python lists (the plain-Python frame) or numpy
        arrays (the numpy one), the same integers (rint and round both round half to even, and
        float % is numpy's mod)."""
        if isinstance(xs, list):
            two_pi = _TWO_PI
            return [(round(x), round(y), round((t % two_pi) * 1000.0) % HEADING_MRAD) for x, y, t in zip(xs, ys, hs)]
        mrad = np.mod(np.rint(np.mod(hs, _TWO_PI) * 1000.0).astype(np.int64), HEADING_MRAD)
        return list(zip(np.rint(xs).astype(np.int64).tolist(), np.rint(ys).astype(np.int64).tolist(), mrad.tolist()))

    def coverage(self, f: SensorFrame) -> list[int]:
        """Each robot's cluster union over TR pi r_c^2, in 1/1024, clamped to 0..1024."""
        i, j, d = f.pairs
        contrib = union_area_per_disc(f.xy, self.r_c, i, j, d)
        f.contrib = contrib
        labels = f.labels
        union = cluster_union(labels, contrib)
        q = np.floor(union[labels] * COVERAGE_ONE / self.best_union)
        return np.clip(q, 0, COVERAGE_ONE).astype(np.int64).tolist()
