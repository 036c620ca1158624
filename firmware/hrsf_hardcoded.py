"""HRSF hard-coded controller (paper, section 2.2.1): orbit the central light, stop when whole.

Every tick:
1. track the contour: tau = max(lowest centre reading seen, tau_floor). A robot starts by
   descending the gradient (the orbit rules turn it outwards while A >= tau, and tau follows
   A down) until it reaches tau_floor, the lowest contour that keeps r_c from the walls;
2. some neighbour overlaps more than 2% -> reverse along the orbit at Eq. 1's speed (green),
   with the back-off window of `firmware.backoff`;
3. else, every overlap good and cluster_size() == TR -> stop (yellow);
4. else orbit clockwise at Eq. 3's speed, v = V_MAX (1 - n/TR), n = cluster_size() (red):
   every member of a cluster moves at one speed, bigger clusters are slower, smaller ones catch
   them, and the swarm halts by itself at n = TR.

LEDs as in the paper's Fig. 7: red forward, green backward, yellow stopped.
`state` (for traces and the wire): 0 orbit, 1 back-off, 2 stopped.

Needs the floor sensors, the range sensor and the tracker's cluster_size(). Integers only, no
allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.orbit import orbit_turn
from firmware.overlap import Overlap
from hal.compat import const, zeros
from hal.contract import require_tracker
from hal.palette import LED_GREEN, LED_RED, LED_YELLOW

_ORBIT = const(0)
_BACKOFF = const(1)
_STOPPED = const(2)


class HrsfHardcoded:
    """Orbit the central light clockwise; back off from overlaps; stop when the swarm is whole."""

    NAME = "hrsf-hardcoded"
    FIELD = "cone"
    STATE_NAMES = ("orbit", "backoff", "stopped")

    def __init__(self, hal, params):
        require_tracker(hal, self.NAME)
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.w_max = params.w_max_mrad_s
        self.w_gentle = params.w_max_mrad_s * params.gentle_turn_permille // 1000
        self.tau_floor = params.tau_floor
        self.floor = zeros("H", 3)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params)
        self.lowest = 1023
        self.tau = 1023
        self.state = _ORBIT

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return 6 + self.overlap.nbytes() + self.backoff.nbytes() + 8 * 4

    def step(self):
        hal = self.hal
        floor = self.floor
        hal.floor(floor)
        a = floor[0]
        if a < self.lowest:
            self.lowest = a
        self.tau = self.lowest if self.lowest > self.tau_floor else self.tau_floor
        ov = self.overlap
        ov.read()
        n = hal.cluster_size()
        if ov.too_much():
            v = self.backoff.speed(ov.f_max)
            w = orbit_turn(a, floor[1], floor[2], self.tau, hal.obstacle(), self.w_max, self.w_gentle, v < 0)
            hal.drive(v, w)
            hal.led(LED_GREEN)
            self.state = _BACKOFF
            return
        self.backoff.stop()
        if n >= self.tr:
            hal.drive(0, 0)
            hal.led(LED_YELLOW)
            self.state = _STOPPED
            return
        v = self.v_max * (self.tr - n) // self.tr
        w = orbit_turn(a, floor[1], floor[2], self.tau, hal.obstacle(), self.w_max, self.w_gentle, 0)
        hal.drive(v, w)
        hal.led(LED_RED)
        self.state = _ORBIT
