"""HRSF orbiting: Vardy's orbit rules (as in CWaggle), shared by both HRSF controllers.

A robot follows the contour `tau` of the field clockwise (on screen, y down), so the field's
peak lies on its right: sensor C (right) reads more than A (centre), which reads more than B.

- left contact (obstacle bit 0) -> turn right hard;
- else if C >= A >= B: keep the contour: A < tau (too far out) -> turn gently right, else
  gently left (gentle = `gentle_turn_permille` of the maximum turn, 0.3);
- else if A is the highest reading: turn left hard;
- else turn right hard.

Reversing along the orbit (the paper's "anticlockwise", a back-off) keeps the contour: the
gentle contour-keeping turn is mirrored while the speed is negative, since a robot moving
backwards drifts the opposite way for the same turn. The hard turns restore the robot's
orientation along the orbit and are not mirrored (mirroring them too makes a reversing robot
swing between facing the peak and facing anticlockwise).

`Contour` keeps what both HRSF controllers track: the floor readings, the lowest centre reading
seen, and the contour tau = max(lowest, tau_floor) (tau_floor: the lowest contour that keeps r_c
from the walls, set by the host). A robot starts by descending the gradient: the rules turn it
outwards while A >= tau, and tau follows A down until it reaches tau_floor.

Integers only, no allocation. Imports only hal and firmware.
"""

from hal.compat import zeros
from hal.contract import OBSTACLE_LEFT


def orbit_turn(a, b, c, tau, contact, w_max, w_gentle, reversing):
    """Turn rate in mrad/s (positive = right) from floor readings A, B, C and contour tau."""
    if contact & OBSTACLE_LEFT:
        return w_max
    if c >= a and a >= b:
        w = w_gentle if a < tau else -w_gentle
        return -w if reversing else w
    if a >= b and a >= c:
        return -w_max
    return w_max


class Contour:
    """One robot's floor readings and the contour it follows."""

    def __init__(self, hal, params):
        self.hal = hal
        self.w_max = params.w_max_mrad_s
        self.w_gentle = params.w_max_mrad_s * params.gentle_turn_permille // 1000
        self.tau_floor = params.tau_floor
        self.floor = zeros("H", 3)
        self.lowest = 1023
        self.tau = 1023

    def nbytes(self):
        return 6 + 5 * 4

    def read(self):
        """Read sensors A, B, C and update tau; return A."""
        floor = self.floor
        self.hal.floor(floor)
        a = floor[0]
        lowest = self.lowest
        if a < lowest:
            self.lowest = lowest = a
        tau_floor = self.tau_floor
        self.tau = lowest if lowest > tau_floor else tau_floor
        return a

    def turn(self, reversing):
        """The orbit rules' turn rate for the last readings (mrad/s)."""
        f = self.floor
        return orbit_turn(f[0], f[1], f[2], self.tau, self.hal.obstacle(), self.w_max, self.w_gentle, reversing)
