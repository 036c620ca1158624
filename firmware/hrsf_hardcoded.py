"""HRSF hard-coded controller (paper, section 2.2.1): orbit the central light, stop when whole.

Every tick:
1. track the contour (`firmware.orbit.Contour`): tau = max(lowest centre reading seen,
   tau_floor), descending the gradient first, until tau_floor, the lowest contour that keeps r_c
   from the walls;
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
from firmware.cluster_estimate import ClusterEstimate
from firmware.geometry import GOOD_FRAC
from firmware.orbit import Contour
from firmware.overlap import Overlap
from hal.compat import const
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
        # params.tracker = 0: the cluster's size from messages only (no arena tracker).
        self.est = None if params.tracker else ClusterEstimate(hal, params)
        if self.est is None:
            require_tracker(hal, self.NAME)
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.contour = Contour(hal, params)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params)
        self.state = _ORBIT

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return self.contour.nbytes() + self.overlap.nbytes() + self.backoff.nbytes() + 4 * 4

    def step(self):
        hal = self.hal
        contour = self.contour
        contour.read()
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        if ov.f_max > GOOD_FRAC:  # ov.too_much() without a call: step() runs every tick
            v = self.backoff.speed(ov.f_max)
            hal.drive(v, contour.turn(v < 0))
            hal.led(LED_GREEN)
            self.state = _BACKOFF
            return
        if self.backoff.active:  # most ticks: no back-off to end
            self.backoff.stop()
        if n >= self.tr:
            hal.drive(0, 0)
            hal.led(LED_YELLOW)
            self.state = _STOPPED
            return
        v = self.v_max * (self.tr - n) // self.tr
        hal.drive(v, contour.turn(0))
        hal.led(LED_RED)
        self.state = _ORBIT
