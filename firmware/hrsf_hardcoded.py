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
   them, and the swarm halts by itself at n = TR;
5. detour round an obstacle: in the orbit branch (every overlap <= 2%, so no neighbour is
   nearer than 141 mm and a contact is an obstacle, not a robot) once I have descended to my
   orbit (contour.lowest <= tau_floor) and am on it (A within DETOUR_ENTER of tau_floor: a wall
   is r_c further out), a contact sensor that trips starts a detour: follow the
   obstacle's edge, turning hard away from a contact and gently back towards the obstacle's side
   while clear, at Eq. 3's speed, LED red as on the orbit (the paper has no colour for it);
   leave when no contact came for DETOUR_QUIET ticks and A is at most DETOUR_BAND above tau
   (back on my contour or outside it, where the orbit rules bring me back), or after DETOUR_MAX
   ticks. The orbit rules alone turn away only from a left contact and leave a robot pushing against an obstacle on its right. With no
   obstacle in the arena the rule never fires (a contact there is a robot, which overlaps more than 2%, or a wall, which
   the orbit at tau_floor keeps r_c from), so the paper's set-up runs as before.

LEDs as in the paper's Fig. 7: red forward (orbit and detour), green backward, yellow stopped.

`state` (for traces and the wire): 0 orbit, 1 back-off, 2 stopped, 3 detour.

Needs the floor sensors, the range sensor and the tracker's cluster_size(). Integers only, no
allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.cluster_estimate import ClusterEstimate
from firmware.geometry import GOOD_FRAC
from firmware.orbit import Contour
from firmware.overlap import Overlap
from hal.compat import const
from hal.contract import OBSTACLE_LEFT, OBSTACLE_RIGHT, require_tracker
from hal.palette import LED_GREEN, LED_RED, LED_YELLOW

_ORBIT = const(0)
_BACKOFF = const(1)
_STOPPED = const(2)
_DETOUR = const(3)

#: A detour ends once DETOUR_QUIET ticks passed with no contact and A is at most DETOUR_BAND
#: above tau, or after DETOUR_MAX ticks whatever the readings.
DETOUR_BAND = const(24)
#: A contact starts a detour only within DETOUR_ENTER of tau_floor: a wall is r_c beyond it, so a
#: robot touching a wall reads less (60 mm of the cone: 96 in the paper's arena, 24 at 130 robots).
DETOUR_ENTER = const(16)
DETOUR_QUIET = const(30)
DETOUR_MAX = const(300)


class HrsfHardcoded:
    """Orbit the central light clockwise; back off from overlaps; stop when the swarm is whole."""

    NAME = "hrsf-hardcoded"
    FIELD = "cone"
    STATE_NAMES = ("orbit", "backoff", "stopped", "detour")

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
        self.side = 0  # the obstacle's side while on a detour (OBSTACLE_LEFT/RIGHT); 0 = none
        self.quiet = 0  # ticks since the last contact on this detour
        self.age = 0  # ticks on this detour
        self.detours = 0  # how many detours I started (for tests and traces)

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return self.contour.nbytes() + self.overlap.nbytes() + self.backoff.nbytes() + 8 * 4 + (
            0 if self.est is None else self.est.nbytes())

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
        contact = hal.obstacle()
        if contact and self.side == 0 and contour.lowest <= contour.tau_floor \
                and contour.floor[0] + DETOUR_ENTER >= contour.tau_floor:
            self._start(contact)
        if self.side:
            hal.drive(v, self._edge(contact))
            hal.led(LED_RED)
            self.state = _DETOUR
            return
        hal.drive(v, contour.turn(0))
        hal.led(LED_RED)
        self.state = _ORBIT

    def _start(self, contact):
        """A contact that is no robot: follow the obstacle on that side (both: the inner side,
        the left, so that I pass it on the light's side as the orbit does)."""
        self.side = OBSTACLE_LEFT if contact & OBSTACLE_LEFT else OBSTACLE_RIGHT
        self.quiet = 0
        self.age = 0
        self.detours += 1

    def _edge(self, contact):
        """The detour's turn rate: hard away from a contact, gently back towards the obstacle's
        side while clear; ends the detour (and returns the orbit's turn) when it is over."""
        contour = self.contour
        self.age += 1
        if contact:
            self.quiet = 0
            if contact & OBSTACLE_LEFT:
                return contour.w_max
            return -contour.w_max
        self.quiet += 1
        a = contour.floor[0]
        d = a - contour.tau
        if (self.quiet >= DETOUR_QUIET and d <= DETOUR_BAND) or self.age >= DETOUR_MAX:
            self.side = 0
            return contour.turn(0)
        if self.side == OBSTACLE_LEFT:
            return -contour.w_gentle
        return contour.w_gentle
