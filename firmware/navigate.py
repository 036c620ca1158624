"""LRSF navigation: random spots in a quadrant, and turn-to-target steering from the pose sensor.

Quadrants (y down): Q1 upper-left, Q2 upper-right, Q3 lower-right, Q4 lower-left. A target is a
uniform random spot in the chosen quadrant, keeping r_c / 2 from the quadrant's sides (and so
from the walls). Steering: turn rate = heading error x 3 (the error is corrected in a third of
a second), clamped to the maximum; forward speed scales down linearly with the error and is zero
beyond a quarter turn, so a badly aimed robot turns on the spot.

Shared by the LRSF controllers. Integers only; `pick`, `reached` and `steer` allocate nothing.
Imports only array, hal and firmware.
"""

from firmware.geometry import atan2_mrad, wrap_mrad
from hal.compat import const, zeros
from hal.palette import LED_BLUE, LED_GREEN, LED_PURPLE, LED_RED

#: The paper's Fig. 4 colours of a robot heading for Q1, Q2, Q3, Q4.
QUADRANT_LEDS = (LED_RED, LED_GREEN, LED_PURPLE, LED_BLUE)

_QUARTER_MRAD = const(1571)
_TURN_GAIN = const(3)


def quadrant_of(a):
    """Quadrant 1..4 from the LRSF field's centre reading A (0..1023)."""
    return (a * 4 >> 10) + 1


class Navigator:
    """One robot's current target and the steering towards it."""

    def __init__(self, hal, params):
        self.hal = hal
        # The arena's halves and the margin (r_c / 2) are read from `params` when a target is drawn:
        # on MicroPython every attribute name is a string in RAM. tol2 is kept: reached() runs twice
        # a tick (reading it from params costs the host's closed loop 23 ns a call).
        self.params = params
        self.w_max = params.w_max_mrad_s
        self.tol2 = params.target_tol_mm * params.target_tol_mm
        self.pose = zeros("h", 3)
        self.tx = 0
        self.ty = 0
        self.dest = 0  # destination quadrant 1..4; 0 = no target

    def nbytes(self):
        return 6 + 5 * 4

    def pick(self, q):
        """Draw a random spot in quadrant q (1..4) as the new target (two rand() calls)."""
        hw = self.params.arena_w_mm // 2
        hh = self.params.arena_h_mm // 2
        m = self.params.r_c_mm // 2  # the margin from the quadrant's sides
        # rand() < 2**16 and spans < 2**14: products stay inside 31 bits.
        x = m + ((self.hal.rand() * (hw - 2 * m)) >> 16)
        y = m + ((self.hal.rand() * (hh - 2 * m)) >> 16)
        if q == 2 or q == 3:
            x += hw
        if q == 3 or q == 4:
            y += hh
        self.tx = x
        self.ty = y
        self.dest = q

    def read_pose(self):
        """Read the position sensor into `pose`."""
        self.hal.pose(self.pose)

    def reached(self):
        """1 when the last pose read lies within target_tol_mm of the target."""
        dx = self.tx - self.pose[0]
        dy = self.ty - self.pose[1]
        return 1 if dx * dx + dy * dy <= self.tol2 else 0

    def steer(self, v_max):
        """Drive towards the target (from the last pose read) at up to v_max mm/s."""
        pose = self.pose
        err = wrap_mrad(atan2_mrad(self.ty - pose[1], self.tx - pose[0]) - pose[2])
        w = err * _TURN_GAIN
        if w > self.w_max:
            w = self.w_max
        elif w < -self.w_max:
            w = -self.w_max
        aim = _QUARTER_MRAD - (err if err >= 0 else -err)
        v = v_max * aim // _QUARTER_MRAD if aim > 0 else 0
        self.hal.drive(v, w)
