"""LRSF hard-coded controller (paper, section 2.1.1): quadrant by quadrant down to Q1, then wait.

The floor reading A tells the quadrant (q = A * 4 // 1024 + 1: Q1 upper-left, Q2 upper-right,
Q3 lower-right, Q4 lower-left); the position sensor F steers to targets. Every tick:
1. some neighbour overlaps more than 2% -> back off backwards at Eq. 1's speed (cyan), with the
   back-off window of `firmware.backoff`, turning slightly (a rate drawn once per back-off, up to
   1/16 of the maximum): straight back and forth cannot part two robots that overlap side by
   side, facing the same way (pinned against a wall they stay stuck for good); when the back-off
   ends, a new target is drawn, since the way to the old one ran into a neighbour;
2. else, if (connected, every overlap good, and in Q1) or the cluster is the whole swarm: stop
   (yellow) and wait. If cluster_size() < TR after `wait_ticks`, move on: pick a new target and
   ignore the Q1 stop rule for `leave_ticks` (without that the robot would stop again at once);
3. else navigate (turn to the target, forward at V_MAX, slower while badly aimed) to a random
   spot in the next lower quadrant (Q4 -> Q3 -> Q2 -> Q1); in Q1 keep picking random spots.
   A new target is drawn when the current one is reached or when a contact sensor trips.

Stopping wherever two robots meet (not only in Q1) strands clusters in every quadrant: the
paper's "once two robots or more form a small cluster in the first quadrant" is kept.
LEDs as in the paper's Fig. 4: red, green, purple, blue = heading for Q1, Q2, Q3, Q4; yellow
stopped; cyan backing off (the paper leaves it unsaid).
`state`: 0 navigate, 1 back-off, 2 waiting.

Needs floor, range, pose and the tracker. Integers only, no allocation in step().
Imports only array, hal and firmware.
"""

from array import array

from firmware.backoff import Backoff
from firmware.geometry import atan2_mrad, wrap_mrad
from firmware.overlap import Overlap
from hal.compat import const
from hal.contract import require_pose, require_tracker
from hal.palette import LED_BLUE, LED_CYAN, LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW

_NAVIGATE = const(0)
_BACKOFF = const(1)
_WAITING = const(2)

# A quarter turn in mrad: aimed worse than this, the robot turns on the spot.
_QUARTER_MRAD = const(1571)
# Heading error (mrad) -> turn rate (mrad/s): correct the error in a third of a second.
_TURN_GAIN = const(3)


class LrsfHardcoded:
    """Walk the quadrants down to Q1; back off from overlaps; wait in Q1 for the swarm."""

    NAME = "lrsf-hardcoded"
    FIELD = "quadrants"
    STATE_NAMES = ("navigate", "backoff", "waiting")
    QUADRANT_LEDS = (LED_RED, LED_GREEN, LED_PURPLE, LED_BLUE)

    def __init__(self, hal, params):
        require_pose(hal, self.NAME)
        require_tracker(hal, self.NAME)
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.w_max = params.w_max_mrad_s
        self.half_w = params.arena_w_mm // 2
        self.half_h = params.arena_h_mm // 2
        # Targets keep r_c / 2 from the quadrant's sides (and so from the walls).
        self.margin = params.r_c_mm // 2
        self.tol2 = params.target_tol_mm * params.target_tol_mm
        self.wait_ticks = params.wait_ticks
        self.leave_ticks = params.leave_ticks
        self.floor = array("H", [0, 0, 0])
        self.pose = array("h", [0, 0, 0])
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params)
        self.tx = 0
        self.ty = 0
        self.dest = 0  # destination quadrant 1..4; 0 = no target yet
        self.wait_start = 0
        self.leave = 0
        self.back_w = 0
        self.state = _NAVIGATE

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return 6 + 6 + len(self.overlap.dist) * 2 + 9 * 4

    def pick_target(self, q):
        """Draw a random spot in quadrant q (1..4) as the new target."""
        hw = self.half_w
        hh = self.half_h
        m = self.margin
        span_x = hw - 2 * m
        span_y = hh - 2 * m
        # rand() < 2**16 and spans < 2**14: products stay inside 31 bits.
        x = m + ((self.hal.rand() * span_x) >> 16)
        y = m + ((self.hal.rand() * span_y) >> 16)
        if q == 2 or q == 3:
            x += hw
        if q == 3 or q == 4:
            y += hh
        self.tx = x
        self.ty = y
        self.dest = q

    def step(self):
        hal = self.hal
        hal.floor(self.floor)
        q = (self.floor[0] * 4 >> 10) + 1
        ov = self.overlap
        ov.read()
        n = hal.cluster_size()
        if self.leave > 0:
            self.leave -= 1

        if ov.too_much():
            if self.state != _BACKOFF:
                # A slight turn, drawn once per back-off, in [-w_max/16, w_max/16).
                self.back_w = ((hal.rand() * (self.w_max >> 3)) >> 16) - (self.w_max >> 4)
            hal.drive(self.backoff.speed(ov.f_max), self.back_w)
            hal.led(LED_CYAN)
            self.state = _BACKOFF
            return
        if self.state == _BACKOFF:
            # The way to the target ran into a neighbour: try another spot.
            self.dest = 0
        self.backoff.stop()

        if (ov.n > 0 and q == 1 and self.leave == 0) or n >= self.tr:
            now = hal.ticks()
            if self.state != _WAITING:
                self.state = _WAITING
                self.wait_start = now
            if n >= self.tr or now - self.wait_start < self.wait_ticks:
                hal.drive(0, 0)
                hal.led(LED_YELLOW)
                return
            # Waited long enough for a swarm that did not come: move on.
            self.leave = self.leave_ticks
            self.dest = 0

        self.state = _NAVIGATE
        pose = self.pose
        hal.pose(pose)
        dx = self.tx - pose[0]
        dy = self.ty - pose[1]
        if self.dest == 0 or dx * dx + dy * dy <= self.tol2 or hal.obstacle():
            self.pick_target(q - 1 if q > 1 else 1)
            dx = self.tx - pose[0]
            dy = self.ty - pose[1]
        err = wrap_mrad(atan2_mrad(dy, dx) - pose[2])
        w = err * _TURN_GAIN
        if w > self.w_max:
            w = self.w_max
        elif w < -self.w_max:
            w = -self.w_max
        aim = _QUARTER_MRAD - (err if err >= 0 else -err)
        v = self.v_max * aim // _QUARTER_MRAD if aim > 0 else 0
        hal.drive(v, w)
        hal.led(self.QUADRANT_LEDS[self.dest - 1])
