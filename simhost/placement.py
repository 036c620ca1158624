"""Random start positions: robots anywhere in the arena, not touching walls, obstacles or each other.

Positions are uniform over the arena shrunk by the robot radius + 1 mm, headings uniform in
[0, 2 pi); a candidate is kept when its body keeps 1 mm from every obstacle and from every robot
placed before it (dart throwing, checked against a hash grid, so 4,096 robots place quickly).
The generator is PCG64 seeded from SeedSequence(seed, spawn_key=(0,)): the same seed gives the
same start in every process, and it is independent of every robot's rand() stream.

Must not import tools or firmware.
"""

from __future__ import annotations

import math

import numpy as np

from hal.errors import InitError
from simhost.world import Obstacle

CLEARANCE_MM = 1.0
_BATCH = 256


class PlacementError(InitError):
    """The robots could not be placed (too many for the free space)."""


def placement_rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0,))))


def _clear_of_obstacles(cand: np.ndarray, r: float, obstacles: tuple[Obstacle, ...]) -> np.ndarray:
    """Bool per candidate centre: its body keeps r from every obstacle."""
    ok = np.ones(len(cand), dtype=bool)
    for ob in obstacles:
        ok &= ob.distance(cand[:, 0], cand[:, 1]) >= r
    return ok


def place_robots(
    n: int,
    width_mm: float,
    height_mm: float,
    robot_radius_mm: float,
    seed: int,
    obstacles: tuple[Obstacle, ...] = (),
    max_tries_per_robot: int = 2000,
) -> tuple[np.ndarray, np.ndarray]:
    """[n, 2] positions (mm) and [n] headings (rad) for a trial with `seed`."""
    rng = placement_rng(seed)
    r = float(robot_radius_mm)
    lo = r + CLEARANCE_MM
    hi_x, hi_y = width_mm - lo, height_mm - lo
    min_d = 2.0 * r + CLEARANCE_MM
    cell = min_d
    grid: dict[tuple[int, int], list[int]] = {}
    xy = np.zeros((n, 2), dtype=np.float64)
    placed = 0
    tries = 0
    budget = max_tries_per_robot * max(n, 1)
    while placed < n:
        cand = rng.uniform((lo, lo), (hi_x, hi_y), size=(_BATCH, 2))
        clear = _clear_of_obstacles(cand, r + CLEARANCE_MM, obstacles).tolist()
        for (x, y), free in zip(cand.tolist(), clear):
            tries += 1
            if tries > budget:
                raise PlacementError(
                    f"robots: placed only {placed} of {n} robots of radius {r:g} mm in the "
                    f"{width_mm:g} x {height_mm:g} mm arena after {budget} tries; use fewer robots or a larger arena"
                )
            if not free:
                continue
            cx, cy = int(x // cell), int(y // cell)
            ok = True
            for gx in (cx - 1, cx, cx + 1):
                for gy in (cy - 1, cy, cy + 1):
                    for k in grid.get((gx, gy), ()):
                        if math.hypot(x - xy[k, 0], y - xy[k, 1]) < min_d:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                continue
            xy[placed] = (x, y)
            grid.setdefault((cx, cy), []).append(placed)
            placed += 1
            if placed == n:
                break
    heading = rng.uniform(0.0, 2.0 * math.pi, size=n)
    return xy, heading
