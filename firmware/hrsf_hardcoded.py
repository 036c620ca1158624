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
   is r_c further out), a contact sensor that trips starts a detour, at Eq. 3's speed, LED red as
   on the orbit (the paper has no colour for it): a contact turns me hard away from it (right
   for both), and while clear the orbit rules steer me back to my contour, so I bounce along the
   obstacle's edge round whichever side I touched it on, and back onto the contour beyond it.
   Squeezed between the obstacle and a wall (A more than DETOUR_WALL below tau), every contact
   turns me right: round the inside. The detour ends when no contact came for _DETOUR_QUIET ticks
   and A is no more than DETOUR_ENTER below tau (where a new contact starts one again), or after
   DETOUR_MAX ticks. (The orbit rules alone turn away only from a left contact and leave a robot
   pushing against an obstacle on its right.)
6. once I have met an obstacle (`detours` > 0), two of the paper's rules change, both to undo
   what obstacles do to the swarm: (a) facing the light or with it on my left-front (A >= C and
   A or B the highest), turn left, the short way to the orbit's heading: the orbit rules turn
   right when B reads most, and with the motors' one-tick lag the two hard turns then alternate
   and march a robot that a contact turned towards the light straight at it, forwards or, on a
   back-off, pinned across the orbit between its neighbours; (b) a back-off while I am well off
   my contour (A more than _BACKOFF_OFF from tau, about 30 mm) holds still for its first
   BACKOFF_HOLD ticks and lets the neighbour on the contour back away: a pair side by side
   across the orbit (one pushed off it by an obstacle) otherwise reverses in step and never parts;
   (c) a back-off holds still in a random half of its BACKOFF_COIN-tick spells (a coin per spell
   from hal.rand()): two robots that see the same overlap both reverse at about one speed, the
   paper's U parts them slowly and the orbit rules' turns, at back-off speed, swing the heading
   more than they move the robot, so pairs stayed an overlap apart for thousands of ticks (a
   back-off took 60-76% of the robot-ticks in the failed small-circles trials, 7-23% without
   obstacles); with one of the two still, the gap changes at the back-off speed.
   With no obstacle in the arena no detour ever starts (a contact there is a robot, which
   overlaps more than 2%, or a wall, which the orbit at tau_floor keeps r_c from), so the
   paper's set-up runs bit for bit as before (tests/test_golden_traces.py).

LEDs as in the paper's Fig. 7: red forward (orbit and detour), green backward, yellow stopped.

`state` (for traces and the wire): 0 orbit, 1 back-off, 2 stopped, 3 detour.

Needs the floor sensors, the range sensor and the tracker's cluster_size(). Integers only, no
allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC
from firmware.orbit import Contour
from firmware.overlap import Overlap
from hal.compat import const
from hal.contract import OBSTACLE_LEFT, require_tracker
from hal.palette import LED_GREEN, LED_RED, LED_YELLOW

_ORBIT = const(0)
_BACKOFF = const(1)
_STOPPED = const(2)
_DETOUR = const(3)
#: `side` while on a detour: round the obstacle on either side, or (squeezed by a wall) inside.
_EITHER = const(1)
_INSIDE = const(2)

#: A detour ends once _DETOUR_QUIET ticks passed with no contact and A is no more than
#: DETOUR_ENTER below tau (where a new contact would start one again), or after DETOUR_MAX ticks.
_DETOUR_QUIET = const(30)
DETOUR_MAX = const(3000)
#: A contact starts a detour only within DETOUR_ENTER of tau_floor: a wall is r_c beyond it, so a
#: robot touching a wall reads less (60 mm of the cone: 96 in the paper's arena, 24 at 130 robots).
DETOUR_ENTER = const(16)
#: A detour DETOUR_WALL below tau (half-way to the wall in the paper's arena) is squeezed between
#: the obstacle and a wall: from then on it turns right at every contact (goes round inside).
DETOUR_WALL = const(48)
#: Once I have met an obstacle, a back-off more than _BACKOFF_OFF off my contour holds still for
#: its first BACKOFF_HOLD ticks, then reverses as the paper's does (two robots both off their
#: contour would otherwise hold still for good). Seeds 10-39 with the tracker, trials of 30 that
#: ended as one cluster with every overlap <= 2%, boxes / large-circle / measured / small-circles
#: on orbit: the first detour (commit 65daee2) 5/21/19/8; the bounce detour and rule 6a without
#: 6b 11/27/28/11; with 6b holding 60 ticks 18/28/28/14, 200 20/29/30/14, 400 17/29/29/14, for
#: good 13/26/29/16.
_BACKOFF_OFF = const(48)
BACKOFF_HOLD = const(200)
#: Once I have met an obstacle, a back-off holds still in a random half of its BACKOFF_COIN-tick
#: spells (6c). Seeds 0-39 with the tracker, trials of 40 that ended as one cluster with every
#: overlap <= 2%, small-circles / boxes on orbit: without 6c 18/28; spells of 10 ticks (the
#: back-off window; why they fail was not looked into) 1/2, 40 ticks 30/28 (32/33 with the coin
#: from the low bit of hal.rand()), 80 ticks 30/29; large-circle 39 without, 35 (40), 37 (80).
BACKOFF_COIN = const(80)


class HrsfHardcoded:
    """Orbit the central light clockwise; back off from overlaps; stop when the swarm is whole."""

    NAME = "hrsf-hardcoded"
    FIELD = "cone"
    STATE_NAMES = ("orbit", "backoff", "stopped", "detour")

    def __init__(self, hal, params):
        # params.tracker = 0: the cluster's size from messages only (no arena tracker).
        # ClusterEstimate is imported here: a robot with the arena tracker never loads it (about 3 KB of
        # a MicroPython heap, its .mpy loaded from the file system).
        self.est = None
        if not params.tracker:
            from firmware.cluster_estimate import ClusterEstimate

            self.est = ClusterEstimate(hal, params)
        if self.est is None:
            require_tracker(hal, self.NAME)
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.contour = Contour(hal, params)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params)
        self.state = _ORBIT
        self.side = 0  # on a detour: _EITHER or _INSIDE (the way round); 0 = none
        self.quiet = 0  # ticks since the last contact on this detour
        self.age = 0  # ticks on this detour
        self.bo_start = 0  # the tick my back-off began
        self.coin = 0  # 1: this back-off spell holds still (6c)
        self.coin_t = 0  # the tick the coin was last drawn
        self.detours = 0  # how many detours I started (for tests and traces)

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return self.contour.nbytes() + self.overlap.nbytes() + self.backoff.nbytes() + 10 * 4 + (
            0 if self.est is None else self.est.nbytes())

    def step(self):
        hal = self.hal
        contour = self.contour
        contour.read()
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        f_max = ov.f_max
        if f_max > GOOD_FRAC:  # ov.too_much() without a call: step() runs every tick
            bo = self.backoff
            if not bo.active:
                self.bo_start = hal.ticks()
            v = bo.speed(f_max)
            if self.detours and hal.ticks() - self.bo_start < BACKOFF_HOLD:
                off = contour.floor[0] - contour.tau
                if off > _BACKOFF_OFF or off < -_BACKOFF_OFF:
                    v = 0  # off my contour: the neighbour on it backs away (6b)
            if self.detours:  # 6c: a coin per spell, so that two robots reversing in step part
                now = hal.ticks()
                if now - self.coin_t >= BACKOFF_COIN:
                    self.coin_t = now
                    self.coin = hal.rand() >> 15
                if self.coin:
                    v = 0
            hal.drive(v, self._turn(v < 0))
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
        hal.drive(v, self._turn(0))
        hal.led(LED_RED)
        self.state = _ORBIT

    def _start(self, contact):
        """A contact that is no robot: a detour starts, passing the obstacle on either side."""
        self.side = _EITHER
        self.quiet = 0
        self.age = 0
        self.detours += 1

    def _edge(self, contact):
        """The detour's turn rate: hard away from a contact (right for both, or for any once the
        outside is a wall's), else the orbit rules, which steer back to my contour and so along the
        obstacle's edge; ends the detour when no contact came for _DETOUR_QUIET ticks on or inside
        the band where a new contact starts one again."""
        contour = self.contour
        self.age += 1
        a = contour.floor[0]
        tau = contour.tau
        if a + DETOUR_WALL < tau:  # between the obstacle and a wall: the way round is inside
            self.side = _INSIDE
        if contact:
            self.quiet = 0
            if self.side == _INSIDE or contact & OBSTACLE_LEFT:
                return contour.w_max
            return -contour.w_max
        self.quiet += 1
        if (self.quiet >= _DETOUR_QUIET and a + DETOUR_ENTER >= tau) or self.age >= DETOUR_MAX:
            self.side = 0
        return self._turn(0)

    def _turn(self, reversing):
        """The orbit rules' turn rate; once I have met an obstacle with rule 6a: facing the light
        or with it on my left-front (A >= C, B <= A fails or A reads most), turn left."""
        contour = self.contour
        if not self.detours:  # never met an obstacle: the paper's rules, bit for bit
            return contour.turn(reversing)
        f = contour.floor
        a = f[0]
        c = f[2]
        if self.hal.obstacle() & OBSTACLE_LEFT:
            return contour.w_max
        if c >= a and a >= f[1]:  # the orbit's heading: keep the contour
            w = contour.w_gentle if a < contour.tau else -contour.w_gentle
            return -w if reversing else w
        if a >= c:
            return -contour.w_max
        return contour.w_max
