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
`SensorModel.python_max` robots (PYTHON_MAX, 20) in plain Python, where numpy's cost per call
(about a microsecond, some sixty calls a frame) would outweigh the work; beyond, in numpy, with
the neighbour search of `simhost.spatial.close_pairs` (a k-d tree beyond 96 robots) and
labels from `simhost.spatial.components`, so no step is O(n^2) at scale. Both take sines and
cosines (and every `hypot`) from numpy, so the floats they compare and floor are the same; the
rest is +, -, *, / and comparisons, which IEEE 754 makes the same in Python and numpy.
`tests/test_sensors.py` checks the two paths against each other.

The plain-Python twin is kept because it pays at the paper's size, 8 robots (CPU time, best of
5 interleaved runs of 2,000 ticks of the default scenario, metrics every 10 ticks, 2-core Xeon,
numpy 2.4; the same trace and metrics in every variant): a frame takes 31.1 us against 60.7 us
in numpy (best of 9 over 1,204 frames of real runs), and the closed loop runs 1.36-1.45x slower
with the numpy frame (hrsf-hardcoded 85.6 against 116.2 us a tick, lrsf-hardcoded 90.3 against
130.3, hrsf-rl 92.1 against 133.4, lrsf-rl 98.5 against 141.7). Its plain-Python neighbour
search (`_py_close_pairs`, the twin of `close_pairs`) alone is worth 1.05-1.10x.

A plain-Python frame asked for with the very same bytes of x, y and heading as the last one is
that frame again, read-only (its coverage and metrics, computed once, included): a swarm standing
still, as an 8-robot HRSF or LRSF hard-coded swarm does once it is whole (60-77% of the ticks of
the default 10,000-tick trial, seeds 0-2), costs a byte string and a comparison a tick instead
of a frame (0.9 against 27 us, CPU time, best of 5). The test is `pose_key` and
`SensorModel.still_frame`, which `simhost.batch_sensors` applies to each of its arenas. The numpy
path keeps no such copy: a large swarm is seldom all still (0.1% of hrsf-hardcoded's robot-ticks
at 64 robots).

Module above 400 lines: the two frame builders share the SensorFrame and the coverage, and the
measurement above is about the pair of them.

Compiled by `make compiled` (tools/compiled.py, simhost/firmware_path.HOST_MODULES) for the fast
path, as written: its plain-Python frame (the small swarms') then runs as C, the same floats bit for bit (the C is
built with -ffp-contract=off; numpy's calls stay numpy's); tests/test_compiled.py reruns its tests
interpreted.

Must not import tools or firmware.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hal.contract import COVERAGE_ONE, FLOOR_MAX, HEADING_MRAD
from simhost.field import Field
from simhost.metrics import (
    LIBM_TRIG, cluster_union, frame_metrics_from_pairs, frame_metrics_lists, union_area_lists, union_area_per_disc,
)
from simhost.spatial import (
    BRUTE_FORCE_MAX, PYTHON_EDGES_MAX, NeighbourList, close_pairs, components, components_lists, int_list,
)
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

    `floor` is one flat list of ints, robot k's readings A, B, C at floor[3k], floor[3k + 1],
    floor[3k + 2] (a list from numpy's tolist, not 512 tuples a tick, which cost twice as much
    and fed the garbage collector's young generation); `pose[k]` a tuple (x, y, heading);
    `obstacle`, `cluster_size`, `nb_count`, `nb_start` and `nb_dist` lists of ints. `pairs` and
    `labels` (numpy, for the metrics and the coverage) are built on first use.
    """

    __slots__ = (
        "floor", "obstacle", "nb_dist", "nb_start", "nb_count", "cluster_size", "_pose", "_pose_src",
        "xy", "_xy_lists", "_labels", "_label_list", "_pairs", "_pair_lists", "_model", "_coverage", "contrib",
        "_metrics",
    )

    def __init__(self) -> None:
        self.floor: list[int] = []  # a, b, c of robot 0, then robot 1, ...
        self.obstacle: list[int] = []
        self.nb_dist: list[int] = []  # all robots' neighbour distances, robot by robot
        self.nb_start: list[int] = []  # robot k's distances are nb_dist[nb_start[k]:...+nb_count[k]]
        self.nb_count: list[int] = []
        self.cluster_size: list[int] = []
        self._pose: list[tuple[int, int, int]] | None = []
        #: (x, y, heading): lists, or numpy arrays; or (FrameBlock, arena) for a frame that
        #: `simhost.batch_sensors` built with others.
        self._pose_src: Any = None
        self.xy: np.ndarray = _NO_XY  # the positions these readings were taken at
        self._xy_lists: tuple | None = None  # the same, as lists x, y (plain-Python frames)
        self._labels: np.ndarray | None = _NO_LABELS
        self._label_list: Any = None  # list[int] | None
        self._pairs: tuple | None = ()
        self._pair_lists: Any = None  # (i, j, d) as lists | None
        self._model: Any = None  # the SensorModel that built it
        self._coverage: list[int] | None = None
        #: Each robot's share of the union area (`simhost.metrics.union_area_per_disc`), once
        #: the coverage has been computed this tick (a list for a plain-Python frame); None before.
        self.contrib: Any = None  # np.ndarray | list[float] | None
        self._metrics: tuple[float, dict] | None = None  # (r, metrics(r)), the last asked for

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
            src = self._pose_src
            if len(src) == 2:
                block, k = src
                self._pose = block.part(k)
            else:
                self._pose = self._model._pose_of(*src)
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

    def metrics(self, r: float) -> dict:
        """This frame's `simhost.metrics.frame_metrics_from_pairs` for discs of radius r, from
        the frame's own pairs and labels (and union shares, when the coverage was computed with
        the same radius)."""
        r = float(r)
        done = self._metrics
        if done is not None and done[0] == r:  # a frame reused for a swarm standing still
            return dict(done[1])
        contrib = self.contrib if self.contrib is not None and r == self._model.r_c else None
        if self._xy_lists is not None and self._pair_lists is not None:
            xs, ys = self._xy_lists
            pi, pj, pd = self._pair_lists
            m = frame_metrics_lists(xs, ys, r, pi, pj, pd, self._label_list, contrib, self.arcs(r))
        else:
            i, j, d = self.pairs
            m = frame_metrics_from_pairs(self.xy, r, i, j, d, labels=self.labels, contrib=contrib)
        self._metrics = (r, m)
        return dict(m)

    def arcs(self, r: float) -> Any:
        """The union's arc angles of this frame's pairs for radius r, from the `FrameBlock` it was
        built in (`union_area_lists`'s `arcs`); None for a frame built alone."""
        src = self._pose_src
        if src is None or len(src) != 2:
            return None
        block, k = src
        return block.arcs(k, r)


#: Up to this many robots, `SensorModel.frame` works in plain Python (see the module docstring).
PYTHON_MAX = 20
_FLOOR_ANGLES = np.array(FLOOR_SENSOR_ANGLES)[None, :]
_FLOOR_ANGLES_COL = _FLOOR_ANGLES.T  # [3, 1]
_TWO_PI = 2.0 * math.pi
#: Robot indices below this fit an int16, whose stable argsort numpy does by radix
#: (`simhost.batch_sensors`' range E).
_INT16_SORT_MAX = 32767


class FrameBlock:
    """What the frames of several arenas of n robots built together (`simhost.batch_sensors`)
    share: a copy of their positions and headings, and their close pairs (global indices, sorted,
    arena after arena: arena k's are [bounds[k], bounds[k + 1])). From it, when the first frame
    asks, every arena's part is computed in one numpy pass, the others take theirs:

    - Position F (`SensorModel._pose_of`'s numpy branch: the integers its plain-Python branch
      gives). In the paper's LRSF batches (every controller reads its pose) it replaces some
      thirteen plain-Python passes a tick; the HRSF controllers never ask, and pay only the copy.
    - the union's arc angles (`arcs`): each pair's direction both ways and its half-angle, what
      `simhost.metrics.union_area_lists` computes with numpy for one frame (the same operations
      on the same operands: numpy's arctan2 and arccos give each element the bits they give it in
      a shorter array), so the coverage of the RL controllers and the recorded metrics call numpy
      once a tick for the batch instead of some eight times a frame."""

    __slots__ = ("xy", "heading", "n", "pairs", "bounds", "_poses", "_arcs")

    def __init__(self, xy: np.ndarray, heading: np.ndarray, n: int, pairs: tuple, bounds: list[int]) -> None:
        self.xy = xy  # [arenas n, 2], owned (a copy)
        self.heading = heading  # [arenas n], owned
        self.n = n
        self.pairs = pairs  # (i, j, d) arrays
        self.bounds = bounds
        self._poses: list[tuple[int, int, int]] | None = None
        self._arcs: tuple[list[float], list[float], int, float] | None = None

    def part(self, k: int) -> list[tuple[int, int, int]]:
        """Arena k's poses (its robots in order)."""
        poses = self._poses
        if poses is None:
            poses = SensorModel._pose_of(self.xy[:, 0], self.xy[:, 1], self.heading)
            self._poses = poses
        s = k * self.n
        return poses[s : s + self.n]

    def arcs(self, k: int, r: float) -> tuple[list[float], list[float]]:
        """Arena k's (phi, alpha) for discs of radius r, as `union_area_lists` takes them."""
        done = self._arcs
        if done is None or done[3] != r:
            # Fewer numpy calls than the obvious concatenations (this pass is a numpy call's
            # cost each, on some seventy pairs): each difference and its negation written into
            # one array, arctan2 of contiguous arrays as union_area_lists makes them (numpy's
            # SIMD arctan2 differs from a strided or scalar one), the wrap to [0, 2 pi) left
            # to union_area_lists, on the arenas that ask; d >= 0, so clipping is a minimum.
            i, j, d = self.pairs
            m = len(d)
            x = self.xy[:, 0]
            y = self.xy[:, 1]
            dx = np.empty(2 * m)
            dy = np.empty(2 * m)
            np.subtract(x[j], x[i], out=dx[:m])
            np.negative(dx[:m], out=dx[m:])
            np.subtract(y[j], y[i], out=dy[:m])
            np.negative(dy[:m], out=dy[m:])
            phi = np.arctan2(dy, dx).tolist()
            q = d / (2.0 * r)
            np.minimum(q, 1.0, out=q)
            alpha = np.arccos(q).tolist()
            done = (phi, alpha, m, r)
            self._arcs = done
        phi, alpha, m, _ = done
        p0, p1 = self.bounds[k], self.bounds[k + 1]
        return phi[p0:p1] + phi[m + p0 : m + p1], alpha[p0:p1]


def pose_key(xy: np.ndarray, heading: np.ndarray) -> bytes:
    """The bits of a swarm's pose: x and y robot by robot (the bytes of xy [n, 2]), then the
    headings. Equal keys, equal frames (`SensorModel.still_frame`); bytes, not values, so -0.0
    and NaN are told apart as the frame would tell them. `simhost.batch_sensors` lays out the
    same bytes for all its arenas at once."""
    return xy.tobytes() + heading.tobytes()


def clusters_py(n: int, pi: list[int], pj: list[int]) -> tuple[list[int], list[int]]:
    """Tracker of a plain-Python frame: each robot's cluster label (canonical, as
    `simhost.spatial.components`) and its cluster's size, from the close pairs as lists."""
    if not pi:
        return list(range(n)), [1] * n
    labels = components_lists(n, pi, pj)
    sizes = [0] * n
    for lab in labels:
        sizes[lab] += 1
    return labels, [sizes[lab] for lab in labels]


def _py_close_pairs(xs: list[float], ys: list[float], radius: float) -> tuple[list[int], list[int], list[float]]:
    """`simhost.spatial.close_pairs` for a few points, as lists: the same pairs, in the same
    (i, j) order, with the same d (np.hypot of the same differences)."""
    n = len(xs)
    # Candidates: a sweep along x (a pair |dx| apart is at least |dx| apart), then squared
    # distances below the radius squared, both with a margin far above any rounding of either
    # side; np.hypot then decides "d < radius" exactly, as in close_pairs.
    lim = radius * (1.0 + 1e-9)
    r2 = lim * lim
    order = sorted(range(n), key=xs.__getitem__)
    cand: list[tuple[int, int]] = []
    for p in range(n - 1):
        a = order[p]
        xa = xs[a]
        ya = ys[a]
        for q in range(p + 1, n):
            b = order[q]
            dx = xs[b] - xa
            if dx >= lim:
                break
            dy = ys[b] - ya
            if dx * dx + dy * dy < r2:
                cand.append((a, b) if a < b else (b, a))
    if not cand:
        return [], [], []
    if len(cand) > 1:
        cand.sort()
    d = np.hypot(np.array([xs[j] - xs[i] for i, j in cand]), np.array([ys[j] - ys[i] for i, j in cand])).tolist()
    pi: list[int] = []
    pj: list[int] = []
    pd: list[float] = []
    for (i, j), dd in zip(cand, d):
        if dd < radius:
            pi.append(i)
            pj.append(j)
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
        self._neighbour_list = NeighbourList(2.0 * self.r_c)
        #: The far walls' x and y, as `_obstacle` subtracts its [2, 2, n] contact points from them.
        self._far_walls = np.array([self.width_mm, self.height_mm]).reshape(2, 1, 1)
        #: The last plain-Python frame and the bytes of the x, y and headings it was built from.
        self._last_py: tuple[bytes, SensorFrame] | None = None

    def pairs(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Close pairs (i < j, d < 2 r_c), the one neighbour search of a tick: close_pairs'
        answer, from a Verlet list (`simhost.spatial.NeighbourList`) for a large swarm, which
        searches again only every few ticks."""
        if len(xy) > BRUTE_FORCE_MAX:
            return self._neighbour_list.pairs(xy)
        return close_pairs(xy, 2.0 * self.r_c)

    def frame(self, xy: np.ndarray, heading: np.ndarray, pairs=None, trig=None) -> SensorFrame:
        """All readings for robots at `xy` [n, 2] (mm) with `heading` [n] (rad).

        :param trig: (cos, sin) of `heading` itself, [n] each (`simhost.world.World.heading_trig`),
            which the numpy frame then takes for its centre floor sensor instead of computing
            them again; only where `simhost.metrics.LIBM_TRIG` holds (numpy's cosines are libm's
            element by element, so the same bits whatever the array's layout: the world's
            headings are a strided view), else, and by the plain-Python frame, ignored.
        """
        if len(xy) <= self.python_max:
            return self._frame_py(xy, heading, pairs)
        return self._frame_np(xy, heading, pairs, trig if LIBM_TRIG else None)

    # -- small swarms: plain Python ------------------------------------------------------

    def _frame_py(self, xy: np.ndarray, heading: np.ndarray, pairs) -> SensorFrame:
        n = len(xy)
        if pairs is None:
            # A swarm standing still (an HRSF swarm once whole: 60-77% of the ticks of the
            # paper's 8-robot trials) gets the last frame again: the same bits in, the same
            # frame out, its lazily computed coverage and metrics included. A frame is read-only.
            key = pose_key(xy, heading)
            still = self.still_frame(key)
            if still is not None:
                return still
        f = SensorFrame()
        f._model = self
        f.xy = xy
        xs = xy[:, 0].tolist()
        ys = xy[:, 1].tolist()
        f._xy_lists = (xs, ys)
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

        # Floor A, B, C: three points per robot, x + 20 cos(angle), y + 20 sin(angle).
        rd = self.field.readings_around(xs, ys, cs, ss, FLOOR_SENSOR_DISTANCE_MM, 3)
        f.floor = rd

        f.obstacle = self._contacts_py(n, xs, ys, cs, ss, pi, pj, pd)

        # Range E: each robot's neighbours, nearest first, ties by index.
        nb_start = [0] * n
        nb_count = [0] * n
        nb_dist: list[int] = []
        if pi:
            nb: list = [None] * n
            for a, b, d in zip(pi, pj, pd):
                lst = nb[a]
                if lst is None:
                    nb[a] = [(d, b)]
                else:
                    lst.append((d, b))
                lst = nb[b]
                if lst is None:
                    nb[b] = [(d, a)]
                else:
                    lst.append((d, a))
            pos = 0
            for k in range(n):
                nb_start[k] = pos
                lst = nb[k]
                if lst is not None:
                    m = len(lst)
                    if m > 1:
                        lst.sort()
                    nb_count[k] = m
                    pos += m
                    for d, _ in lst:
                        q = int(d)
                        nb_dist.append(q if q < UINT16_MAX else UINT16_MAX)
        f.nb_dist = nb_dist
        f.nb_start = nb_start
        f.nb_count = nb_count

        # Tracker: clusters are connected components (simhost.spatial's labels).
        f._labels = None
        f._label_list, f.cluster_size = clusters_py(n, pi, pj)

        # Position F, when first asked for.
        f._pose = None
        f._pose_src = (xs, ys, heading.tolist())
        if pairs is None:
            self.keep_frame(key, f)
        return f

    def still_frame(self, key: bytes) -> SensorFrame | None:
        """The last plain-Python frame, if it was built for the pose `key` (`pose_key`): the test
        of a swarm standing still, for a trial alone and for each arena of
        `simhost.batch_sensors`. Whoever builds a frame for a new key keeps it (`keep_frame`)."""
        last = self._last_py
        return last[1] if last is not None and last[0] == key else None

    def keep_frame(self, key: bytes, f: SensorFrame) -> None:
        """Keep `f` as the frame of pose `key`, for `still_frame`."""
        self._last_py = (key, f)

    def _contacts_py(self, n, xs, ys, cs, ss, pi, pj, pd) -> list[int]:
        """Contact bits D of every robot, in plain Python (`_obstacle`'s floats and tests).

        A robot whose centre is more than r + range + 1 mm inside every wall cannot touch one
        (a rim point is within r of the centre), so its rim points are only computed when an
        obstacle or another robot is near enough to matter.
        """
        r = self.robot_radius_mm
        rng = self.contact_range_mm
        w = self.width_mm
        h = self.height_mm
        inner = r + rng + 1.0
        x_hi = w - inner
        y_hi = h - inner
        if self.obstacles:
            px = []
            py = []
            for k in range(n):
                b = 3 * k
                px.append(xs[k] + r * cs[b + 1])
                px.append(xs[k] + r * cs[b + 2])
                py.append(ys[k] + r * ss[b + 1])
                py.append(ys[k] + r * ss[b + 2])
            ax = np.array(px).reshape(-1, 2)
            ay = np.array(py).reshape(-1, 2)
            near = np.zeros(ax.shape, dtype=bool)
            for ob in self.obstacles:
                near |= ob.distance(ax, ay) < rng
            near_bits = near[:, 0].astype(np.int64) | (near[:, 1].astype(np.int64) << 1)
            bits = near_bits.tolist()
        else:
            bits = [0] * n
        for k in range(n):
            x = xs[k]
            y = ys[k]
            if inner < x < x_hi and inner < y < y_hi:
                continue
            b = 3 * k
            lx = x + r * cs[b + 1]
            ly = y + r * ss[b + 1]
            rx = x + r * cs[b + 2]
            ry = y + r * ss[b + 2]
            if lx < rng or w - lx < rng or ly < rng or h - ly < rng:
                bits[k] |= 1
            if rx < rng or w - rx < rng or ry < rng or h - ry < rng:
                bits[k] |= 2
        # Robots: only pairs whose bodies are within reach of a contact point can trip it.
        reach = 2.0 * r + rng
        if reach > 2.0 * self.r_c:  # coverage discs smaller than contact reach: search again
            pi, pj, pd = _py_close_pairs(xs, ys, reach)
        src: list[int] = []
        ddx: list[float] = []
        ddy: list[float] = []
        for a, b, d in zip(pi, pj, pd):
            if d < reach:
                for s_, t_ in ((a, b), (b, a)):
                    xt = xs[t_]
                    yt = ys[t_]
                    xs_ = xs[s_]
                    ys_ = ys[s_]
                    q = 3 * s_
                    src.append(s_)
                    ddx.append((xs_ + r * cs[q + 1]) - xt)
                    ddy.append((ys_ + r * ss[q + 1]) - yt)
                    ddx.append((xs_ + r * cs[q + 2]) - xt)
                    ddy.append((ys_ + r * ss[q + 2]) - yt)
        if src:
            gap = np.hypot(np.array(ddx), np.array(ddy)).tolist()
            for m, k in enumerate(src):
                if gap[2 * m] - r < rng:
                    bits[k] |= 1
                if gap[2 * m + 1] - r < rng:
                    bits[k] |= 2
        return bits

    # -- large swarms: numpy -------------------------------------------------------------

    def _frame_np(self, xy: np.ndarray, heading: np.ndarray, pairs, trig=None) -> SensorFrame:
        n = len(xy)
        own = pairs is None
        i, j, d = self.pairs(xy) if own else pairs
        f = SensorFrame()
        f._model = self
        f.xy = xy
        f._pairs = (i, j, d)
        # One cosine and one sine per floor sensor; the contact points' angles are the last
        # two floor angles (-45 and +45 degrees), so their cosines are those same values.
        # Sensor by sensor ([3, n], passed on as [n, 3] views): numpy's loops then run along
        # the robots, where [n, 3] arrays broadcast against [n, 1] or [1, 3] ones run a loop of
        # three elements per robot (a third of the add's and the sampling's time at 512 robots).
        if trig is None:
            ang = heading + _FLOOR_ANGLES_COL
            cos = np.cos(ang).T
            sin = np.sin(ang).T
        else:
            # The centre sensor's angle is heading + 0.0: the heading's own bits (but -0.0,
            # whose sine's sign no floor point sees: y + 20 * -0.0 is y), so its cosine and sine
            # are the world's (1,024 libm calls a tick less at 512 robots).
            ang = heading + _FLOOR_ANGLES_COL[1:]
            c3 = np.empty((3, n))
            s3 = np.empty((3, n))
            c3[0] = trig[0]
            s3[0] = trig[1]
            np.cos(ang, out=c3[1:])
            np.sin(ang, out=s3[1:])
            cos = c3.T
            sin = s3.T
        rd = self._floor_readings(xy, cos, sin)
        f.floor = int_list(rd.ravel(), FLOOR_MAX + 1)
        f.obstacle = self._obstacle(xy, cos[:, 1:3], sin[:, 1:3], i, j, d).tolist()
        self._neighbors(f, n, i, j, d, sorted_pairs=own)
        if len(i) <= PYTHON_EDGES_MAX:
            # components() would run the same union-find on these lists and make an array of
            # its labels; the sizes counted here, natively when compiled, and the array only
            # when the metrics or the coverage ask (`labels`): 12 us less a tick at 512 robots.
            f._labels = None
            f._label_list, f.cluster_size = clusters_py(n, int_list(i, n), int_list(j, n))
        else:
            labels = components(n, i, j)
            f._labels = labels
            sizes = np.bincount(labels, minlength=1)
            f.cluster_size = sizes[labels].tolist()
        f._pose = None
        f._pose_src = (xy[:, 0].copy(), xy[:, 1].copy(), heading.copy())
        return f

    def _floor_readings(self, xy: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
        """[n, 3] readings A, B, C from the cosines and sines of the floor sensors' angles."""
        # The points' x and y in one [2, 3, n] array (`Field.reading_at`), x + 20 cos and
        # y + 20 sin sensor by sensor (loops along the robots); the readings as an [n, 3] view.
        p = np.empty((2, cos.shape[1], cos.shape[0]))
        np.multiply(cos.T, FLOOR_SENSOR_DISTANCE_MM, out=p[0])
        np.multiply(sin.T, FLOOR_SENSOR_DISTANCE_MM, out=p[1])
        p += xy.T[:, None, :]
        return self.field.reading_at(p).T

    def _obstacle(self, xy, cos, sin, i, j, d) -> np.ndarray:
        """Contact bits D from the cosines and sines of the contact angles, [n, 2].

        The contact points' x and y lie in one [2, 2, n] array (x or y, left or right, robot),
        as the floor's points do (`_floor_readings`), so that the walls take five numpy calls
        instead of nine, each a loop along the robots, and the robots' hits are set by two
        fancy assignments instead of a logical_or.at: the same floats, compared the same way."""
        n = len(xy)
        r = self.robot_radius_mm
        rng = self.contact_range_mm
        p = np.empty((2, cos.shape[1], n))
        np.multiply(cos.T, r, out=p[0])
        np.multiply(sin.T, r, out=p[1])
        p += xy.T[:, None, :]  # x + r cos, y + r sin
        # Distance from each contact point to the nearest wall face.
        wall = p < rng
        wall |= self._far_walls - p < rng
        hit = wall[0] | wall[1]  # [2, n]: left, right
        if self.obstacles:
            px, py = p[0], p[1]
            for ob in self.obstacles:
                hit |= ob.distance(px, py) < rng
        # Robots: only pairs whose bodies are within reach of a contact point can trip it.
        reach = 2.0 * r + rng
        if reach > 2.0 * self.r_c:  # coverage discs smaller than contact reach: search again
            i, j, d = close_pairs(xy, reach)
        near = (d < reach).nonzero()[0]
        if len(near):
            a, b = i[near], j[near]
            src = np.concatenate((a, b))
            dst = np.concatenate((b, a))
            gap = p[:, :, src] - xy.T[:, None, dst]  # [2, 2, pairs]
            dd = np.hypot(gap[0], gap[1])
            dd -= r
            touched = dd < rng  # [2, pairs]
            hit[0, src[touched[0]]] = True
            hit[1, src[touched[1]]] = True
        h8 = hit.view(np.uint8)
        bits = np.left_shift(h8[1], 1, dtype=np.int64)
        bits |= h8[0]
        return bits

    def _neighbors(self, f: SensorFrame, n: int, i, j, d, sorted_pairs: bool = False) -> None:
        """Range E of every robot: its neighbours' distances in whole mm, nearest first.

        The HAL serves each robot's distances in the order of the floats (ties by the other
        robot's index), floored. Flooring keeps order (d <= d' gives floor(d) <= floor(d')), so
        that list is the robot's floored distances sorted as integers, which one sort of int64
        keys (robot << 16 | mm) gives, whatever order the pairs come in: it replaced a stable
        float argsort, a radix argsort and three gathers (28 against 12 us at 512 robots, 282
        pairs, CPU time, best of 7 x 200).

        :param sorted_pairs: accepted for the callers that know their pairs are sorted; the
            keys need no order.
        """
        q = d.astype(np.int64)  # d >= 0: truncation is the floor
        if 2.0 * self.r_c > UINT16_MAX:  # (d < 2 r_c: with r_c in whole mm up to 8 m, never)
            np.minimum(q, UINT16_MAX, out=q)
        src = np.concatenate((i, j))
        keys = src << 16
        keys |= np.concatenate((q, q))
        keys.sort()
        counts = np.bincount(src, minlength=n) if n else np.zeros(0, dtype=np.int64)
        starts = counts.cumsum()
        starts -= counts  # each robot's first entry
        keys &= UINT16_MAX
        f.nb_dist = keys.tolist()  # (mm under 2 r_c: below 257, which CPython caches, for r_c <= 128 mm)
        f.nb_start = int_list(starts, len(keys) + 1)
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
        if f._xy_lists is not None and f._pair_lists is not None:
            # The plain-Python frame: the same sums in the same order as below.
            xs, ys = f._xy_lists
            pi, pj, pd = f._pair_lists
            contrib = union_area_lists(xs, ys, self.r_c, pi, pj, pd, f.arcs(self.r_c))
            f.contrib = contrib
            labels = f._label_list
            union = [0.0] * (max(labels) + 1 if labels else 0)
            for c, w in zip(labels, contrib):
                union[c] += w
            best = self.best_union
            out = []
            for c in labels:
                q = math.floor(union[c] * COVERAGE_ONE / best)
                out.append(0 if q < 0 else (COVERAGE_ONE if q > COVERAGE_ONE else q))
            return out
        i, j, d = f.pairs
        shares = union_area_per_disc(f.xy, self.r_c, i, j, d)
        f.contrib = shares
        label_array = f.labels
        q_array = np.floor(cluster_union(label_array, shares)[label_array] * COVERAGE_ONE / self.best_union)
        return np.clip(q_array, 0, COVERAGE_ONE).astype(np.int64).tolist()
