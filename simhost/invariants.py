"""Physical invariants of a run, checked at every recorded tick: a run that breaks one stops.

A wrong number that looks right is the worst result a simulator can give (a pymunk release
once moved every robot's x into its angle and the runs printed plausible summaries), so every
recorded tick is checked against what the world allows, and a violation is an
`InvariantError` of one line (tick, robot, what, value, the allowed range, the likely cause)
instead of a summary:

- every value of every robot's state (x, y, heading, vx, vy, turn rate) is finite;
- every robot's centre lies inside the arena, at least its body radius from each wall, less
  `POSITION_TOLERANCE_MM` (contacts may sink a little; measured: 0.0 mm over 4 controllers x
  3 seeds x 3,000 ticks);
- no robot moves faster than `SPEED_FACTOR` times the motors' top speed, nor turns faster than
  `SPEED_FACTOR` times their top turn rate: a robot's own traction reaches the limit and another
  robot can shove it at no more than its own (measured peak: 1.00 x the limit).

Host code, numpy only; must not import tools.
"""

from __future__ import annotations

import numpy as np

from hal.errors import LcnError

#: How far (mm) a centre may sit inside the "radius from the wall" line before it is an error:
#: this much, or a quarter of the body radius if that is more.
POSITION_TOLERANCE_MM = 1.0
#: A robot's speed and turn rate may reach this multiple of the motors' limits (shoves included).
SPEED_FACTOR = 2.0


class InvariantError(LcnError):
    """The physics broke an invariant: the run's numbers cannot be trusted.

    `exit_code` is 3 (the command line's 2 means bad input): the input was fine, the result is not.
    """

    exit_code = 3


class InvariantChecker:
    """Checks a world's [n, 6] state (x, y, heading, vx, vy, w) against the arena and the motors.

    :param width_mm, height_mm: the arena's inner size; :param radius_mm: the robots' body radius;
    :param v_limit_mm_s, w_limit_rad_s: the motors' top speed and turn rate.
    """

    def __init__(self, width_mm: float, height_mm: float, radius_mm: float, v_limit_mm_s: float,
                 w_limit_rad_s: float) -> None:
        tol = max(POSITION_TOLERANCE_MM, 0.25 * radius_mm)
        self.lo = radius_mm - tol
        self.hi_x = width_mm - radius_mm + tol
        self.hi_y = height_mm - radius_mm + tol
        self.width_mm, self.height_mm = width_mm, height_mm
        self.v_max = SPEED_FACTOR * v_limit_mm_s + 1e-9
        self.w_max = SPEED_FACTOR * w_limit_rad_s + 1e-9

    def check(self, state: np.ndarray, tick: int) -> None:
        """:raises InvariantError: the first violation found, in one line."""
        if not np.isfinite(state).all():
            k, j = (int(i) for i in np.argwhere(~np.isfinite(state))[0])
            name = ("x", "y", "heading", "vx", "vy", "turn rate")[j]
            self._fail(tick, k, f"{name} is {float(state[k, j])}", "the physics diverged (a pymunk change, or a scenario "
                       "value at the edge of its range)")
        x, y = state[:, 0], state[:, 1]
        outside = (x < self.lo) | (x > self.hi_x) | (y < self.lo) | (y > self.hi_y)
        if outside.any():
            k = int(np.argmax(outside))
            self._fail(tick, k, f"centre ({x[k]:.6g}, {y[k]:.6g}) mm is outside the {self.width_mm:g} x "
                       f"{self.height_mm:g} mm arena", "it passed through a wall, or positions are read from the "
                       "wrong batch field (a pymunk change)")
        speed = np.hypot(state[:, 3], state[:, 4])
        if (speed > self.v_max).any():
            k = int(np.argmax(speed))
            self._fail(tick, k, f"speed {speed[k]:.4g} mm/s exceeds {self.v_max:g} mm/s ({SPEED_FACTOR:g} x the "
                       "motors' limit)", "the contact solver went unstable, or velocities are read from the wrong "
                       "batch field (a pymunk change)")
        turn = np.abs(state[:, 5])
        if (turn > self.w_max).any():
            k = int(np.argmax(turn))
            self._fail(tick, k, f"turn rate {turn[k]:.4g} rad/s exceeds {self.w_max:g} rad/s ({SPEED_FACTOR:g} x "
                       "the motors' limit)", "the joints went unstable, or a batch field is misread (a pymunk change)")

    @staticmethod
    def _fail(tick: int, robot: int, what: str, cause: str) -> None:
        raise InvariantError(f"physics invariant broken at tick {tick}, robot {robot}: {what}; likely cause: {cause}; "
                             "no results were written (lcn --version shows the versions in use)")
