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
   A new target is drawn when the current one is reached or when a contact sensor trips near a
   wall (within r_c / 2 of one, by the pose).
4. a contact sensor that trips away from the walls is an obstacle (no neighbour can be touching:
   it would be nearer than 141 mm, overlap more than 2% and start the back-off of rule 1), and a
   new random target would point through it again. So keep the target and sidestep: head for a
   waypoint 80 mm beside me, at a right angle to the line to the target (to the right for a left
   contact, to the left for a right contact, a random side for both), for up to 90 ticks or until
   it is reached, then head for the target again; every new contact on the way sidesteps anew.
   Without it LRSF is stuck behind a wall between two quadrants (scenarios/obstacles/
   walls-off-orbit.toml: 2 of 10 trials ended as one cluster, 10 of 10 with it). With no
   obstacle in the arena the rule never fires, so the paper's set-up runs as before.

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
from hal.contract import OBSTACLE_LEFT, OBSTACLE_RIGHT, require_pose, require_tracker
from hal.palette import LED_CYAN, LED_YELLOW

_NAVIGATE = const(0)
_BACKOFF = const(1)
_WAITING = const(2)
#: A sidestep's waypoint: this far beside me, given up after this many ticks.
_SIDESTEP_MM = const(80)
_DETOUR_TICKS = const(90)


class LrsfHardcoded:
    """Walk the quadrants down to Q1; back off from overlaps; wait in Q1 for the swarm."""

    NAME = "lrsf-hardcoded"
    FIELD = "quadrants"
    STATE_NAMES = ("navigate", "backoff", "waiting")
    QUADRANT_LEDS = QUADRANT_LEDS

    def __init__(self, hal, params):
        require_pose(hal, self.NAME)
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
        self.wait_ticks = params.wait_ticks
        self.leave_ticks = params.leave_ticks
        self.floor = zeros("H", 3)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params, wiggle=1)
        self.nav = Navigator(hal, params)
        self.wait_start = 0
        self.leave = 0
        self.state = _NAVIGATE
        self.arena_w_mm = params.arena_w_mm
        self.arena_h_mm = params.arena_h_mm
        self.detour = 0  # ticks left on a waypoint beside an obstacle; 0 = heading for the target
        self.gx = 0  # the real target while on a detour
        self.gy = 0
        self.sidesteps = 0  # how many times an obstacle made me sidestep (for tests and traces)

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers and counters)."""
        return 6 + self.overlap.nbytes() + self.backoff.nbytes() + self.nav.nbytes() + 11 * 4 + (
            0 if self.est is None else self.est.nbytes())

    def step(self):
        hal = self.hal
        hal.floor(self.floor)
        q = quadrant_of(self.floor[0])
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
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
        if nav.dest == 0:  # no target, or a back-off or the wait dropped it (and any detour)
            self.detour = 0
            nav.pick(q - 1 if q > 1 else 1)
        elif nav.reached():
            if self.detour > 0:
                self._resume()
            else:
                nav.pick(q - 1 if q > 1 else 1)
        else:
            contact = hal.obstacle()
            if contact:
                if self._off_walls():
                    self._sidestep(contact)
                else:
                    self.detour = 0
                    nav.pick(q - 1 if q > 1 else 1)
            elif self.detour > 0:
                self.detour -= 1
                if self.detour == 0:
                    self._resume()
        nav.steer(self.v_max)
        hal.led(self.QUADRANT_LEDS[nav.dest - 1])

    def _off_walls(self):
        """1 when my pose keeps r_c / 2 from every wall: a contact here is an obstacle.

        In the navigate branch no neighbour is nearer than 141 mm (it would overlap more than 2%
        and the back-off would run instead), so a contact is a wall or an obstacle; walls keep
        the paper's rule (a new target), which leaves the obstacle-free runs as they were."""
        pose = self.nav.pose
        m = self.nav.params.r_c_mm // 2  # the navigator's targets keep r_c / 2 from the walls too
        return 1 if m <= pose[0] <= self.arena_w_mm - m and m <= pose[1] <= self.arena_h_mm - m else 0

    def _sidestep(self, contact):
        """Obstacle ahead: keep the target, go first to a waypoint beside the way to it.

        Left contact (bit 0) -> the waypoint lies to the right of the line to the target, right
        contact -> to the left, both -> a random side; SIDESTEP_MM from where I stand."""
        nav = self.nav
        if self.detour == 0:
            self.gx = nav.tx
            self.gy = nav.ty
        dx = self.gx - nav.pose[0]
        dy = self.gy - nav.pose[1]
        if contact == OBSTACLE_LEFT | OBSTACLE_RIGHT:
            contact = OBSTACLE_LEFT if self.hal.rand() & 1 else OBSTACLE_RIGHT
        if contact == OBSTACLE_LEFT:  # obstacle on my left: go right (clockwise on screen, y down)
            px = -dy
            py = dx
        else:
            px = dy
            py = -dx
        ax = px if px >= 0 else -px
        ay = py if py >= 0 else -py
        norm = (ax if ax > ay else ay) + ((ay if ax > ay else ax) >> 1)  # ~|p|, no sqrt
        if norm == 0:
            norm = 1
        x = nav.pose[0] + px * _SIDESTEP_MM // norm
        y = nav.pose[1] + py * _SIDESTEP_MM // norm
        m = nav.params.r_c_mm // 2  # the navigator's margin
        nav.tx = m if x < m else (self.arena_w_mm - m if x > self.arena_w_mm - m else x)
        nav.ty = m if y < m else (self.arena_h_mm - m if y > self.arena_h_mm - m else y)
        self.detour = _DETOUR_TICKS
        self.sidesteps += 1

    def _resume(self):
        """The detour is over: head for the real target again."""
        self.detour = 0
        self.nav.tx = self.gx
        self.nav.ty = self.gy
