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

Integers only, no allocation. Imports only hal and firmware.
"""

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
