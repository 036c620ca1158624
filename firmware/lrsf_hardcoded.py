"""LRSF hard-coded controller (paper, section 2.1.1): quadrant by quadrant down to Q1, then wait.

The floor reading A tells the quadrant (q = A * 4 // 1024 + 1: Q1 upper-left, Q2 upper-right,
Q3 lower-right, Q4 lower-left); the position sensor F steers to targets. Every tick:
1. some neighbour overlaps more than 2% -> back off backwards at Eq. 1's speed (cyan), with the
   back-off window and the slight turn ("wiggle") of `firmware.backoff`; when the back-off ends,
   a new target is drawn, since the way to the old one ran into a neighbour;
2. else, if (connected, every overlap good, and in Q1) or the cluster is the whole swarm: stop
   (yellow) and wait. If cluster_size() < TR after `wait_ticks`, move on: pick a new target and
   ignore the Q1 stop rule for `leave_ticks` (without that the robot would stop again at once);
3. else navigate (`firmware.navigate`: turn to the target, forward at V_MAX, slower while badly
   aimed) to a random spot in the next lower quadrant (Q4 -> Q3 -> Q2 -> Q1); in Q1 keep picking random spots.
   A new target is drawn when the current one is reached or when a contact sensor trips.

Stopping wherever two robots meet (not only in Q1) strands clusters in every quadrant: the
paper's "once two robots or more form a small cluster in the first quadrant" is kept.
LEDs as in the paper's Fig. 4: red, green, purple, blue = heading for Q1, Q2, Q3, Q4; yellow
stopped; cyan backing off (the paper leaves it unsaid).
`state`: 0 navigate, 1 back-off, 2 waiting.

Needs floor, range, pose and the tracker. Integers only, no allocation in step().
Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC
from firmware.navigate import QUADRANT_LEDS, Navigator, quadrant_of
from firmware.overlap import Overlap
from hal.compat import const, zeros
from hal.contract import require_pose, require_tracker
from hal.palette import LED_CYAN, LED_YELLOW

_NAVIGATE = const(0)
_BACKOFF = const(1)
_WAITING = const(2)


class LrsfHardcoded:
    """Walk the quadrants down to Q1; back off from overlaps; wait in Q1 for the swarm."""

    NAME = "lrsf-hardcoded"
    FIELD = "quadrants"
    STATE_NAMES = ("navigate", "backoff", "waiting")
    QUADRANT_LEDS = QUADRANT_LEDS

    def __init__(self, hal, params):
        require_pose(hal, self.NAME)
        require_tracker(hal, self.NAME)
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.wait_ticks = params.wait_ticks
        self.leave_ticks = params.leave_ticks
        self.floor = zeros("H", 3)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params, wiggle=1)
        self.nav = Navigator(hal, params)
        self.wait_start = 0
        self.leave = 0
        self.state = _NAVIGATE

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return 6 + self.overlap.nbytes() + self.backoff.nbytes() + self.nav.nbytes() + 5 * 4

    def step(self):
        hal = self.hal
        hal.floor(self.floor)
        q = quadrant_of(self.floor[0])
        ov = self.overlap
        ov.read()
        n = hal.cluster_size()
        if self.leave > 0:
            self.leave -= 1

        if ov.f_max > GOOD_FRAC:  # ov.too_much() without a call: step() runs every tick
            hal.drive(self.backoff.speed(ov.f_max), self.backoff.w)
            hal.led(LED_CYAN)
            self.state = _BACKOFF
            return
        nav = self.nav
        if self.state == _BACKOFF:
            # The way to the target ran into a neighbour: try another spot.
            nav.dest = 0
        if self.backoff.active:  # most ticks: no back-off to end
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
            nav.dest = 0

        self.state = _NAVIGATE
        nav.read_pose()
        if nav.dest == 0 or nav.reached() or hal.obstacle():
            nav.pick(q - 1 if q > 1 else 1)
        nav.steer(self.v_max)
        hal.led(self.QUADRANT_LEDS[nav.dest - 1])
