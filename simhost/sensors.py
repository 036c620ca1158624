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

The neighbour search is `simhost.spatial.close_pairs` (every pair directly for a small swarm, a
k-d tree beyond), so no step here is O(n^2) at scale.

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


class SensorFrame:
    """Every reading of one tick, as HAL integers. Built by `SensorModel.frame`."""

    __slots__ = (
        "floor", "obstacle", "nb_dist", "nb_start", "nb_count", "cluster_size", "pose",
        "labels", "xy", "pairs", "_model", "_coverage",
    )

    def __init__(self) -> None:
        self.floor: list[list[int]] = []
        self.obstacle: list[int] = []
        self.nb_dist: list[int] = []  # all robots' neighbour distances, robot by robot
        self.nb_start: list[int] = []  # robot k's distances are nb_dist[nb_start[k]:...+nb_count[k]]
        self.nb_count: list[int] = []
        self.cluster_size: list[int] = []
        self.pose: list[list[int]] = []
        self.labels: np.ndarray = np.zeros(0, dtype=np.int64)  # cluster label per robot
        self.xy: np.ndarray = np.zeros((0, 2))  # the positions these readings were taken at
        self.pairs: tuple = ()  # (i, j, d) close pairs, d < 2 r_c, from simhost.spatial
        self._coverage: list[int] | None = None

    def coverage(self, k: int) -> int:
        """Robot k's cluster coverage, 0..1024, computed on first use in this tick."""
        if self._coverage is None:
            self._coverage = self._model.coverage(self)
        return self._coverage[k]


class SensorModel:
    """Computes `SensorFrame`s for one arena: its field, walls, obstacles and radii."""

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

    def pairs(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Close pairs (i < j, d < 2 r_c), the one neighbour search of a tick."""
        return close_pairs(xy, 2.0 * self.r_c)

    def frame(self, xy: np.ndarray, heading: np.ndarray, pairs=None) -> SensorFrame:
        """All readings for robots at `xy` [n, 2] (mm) with `heading` [n] (rad)."""
        n = len(xy)
        i, j, d = self.pairs(xy) if pairs is None else pairs
        f = SensorFrame()
        f._model = self
        f.xy = xy
        f.pairs = (i, j, d)
        f.floor = self._floor(xy, heading).tolist()
        f.obstacle = self._obstacle(xy, heading, i, j, d).tolist()
        self._neighbors(f, n, i, j, d)
        f.labels = components(n, i, j)
        sizes = np.bincount(f.labels, minlength=1)
        f.cluster_size = sizes[f.labels].tolist()
        f.pose = self._pose(xy, heading).tolist()
        return f

    # -- the sensors -------------------------------------------------------------------

    def _floor(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        angles = heading[:, None] + np.array(FLOOR_SENSOR_ANGLES)[None, :]
        px = xy[:, 0:1] + FLOOR_SENSOR_DISTANCE_MM * np.cos(angles)
        py = xy[:, 1:2] + FLOOR_SENSOR_DISTANCE_MM * np.sin(angles)
        return self.field.reading(px, py)

    def contact_points(self, xy: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[n, 2] x and y of the two contact points (left, right) on each robot's rim."""
        angles = heading[:, None] + np.array(CONTACT_ANGLES)[None, :]
        r = self.robot_radius_mm
        return xy[:, 0:1] + r * np.cos(angles), xy[:, 1:2] + r * np.sin(angles)

    def _obstacle(self, xy, heading, i, j, d) -> np.ndarray:
        n = len(xy)
        px, py = self.contact_points(xy, heading)
        rng = self.contact_range_mm
        # Distance from each contact point to the nearest wall face.
        gap = np.minimum.reduce([px, self.width_mm - px, py, self.height_mm - py])
        hit = gap < rng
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

    def _pose(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        out = np.empty((len(xy), 3), dtype=np.int64)
        out[:, 0:2] = np.rint(xy)
        mrad = np.rint(np.mod(heading, 2.0 * math.pi) * 1000.0).astype(np.int64)
        out[:, 2] = np.mod(mrad, HEADING_MRAD)
        return out

    def coverage(self, f: SensorFrame) -> list[int]:
        """Each robot's cluster union over TR pi r_c^2, in 1/1024, clamped to 0..1024."""
        i, j, d = f.pairs
        contrib = union_area_per_disc(f.xy, self.r_c, i, j, d)
        union = cluster_union(f.labels, contrib)
        q = np.floor(union[f.labels] * COVERAGE_ONE / self.best_union)
        return np.clip(q, 0, COVERAGE_ONE).astype(np.int64).tolist()

