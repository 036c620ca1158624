"""LRSF reinforcement learning (paper, section 2.1.2): learn where to go and how fast.

- states, from n = cluster_size(): 0 n = 1, 1 n < 2/3 TR, 2 2/3 TR <= n < TR, 3 n = TR;
- actions: 0 normal move (a random spot in the next lower quadrant, Q4 -> Q3 -> Q2 -> Q1, as the
  hard-coded controller), 1..4 go to a random spot in Q1..Q4, 5 speed up, 6 slow down (by 0.3 mm
  per tick, between 0.3 mm per tick and 1.5 V_MAX; the target is kept), 7 stop;
- decision epochs: a target reached, a state change, the end of a back-off, and at least every
  `decision_ticks` (60) ticks;
- reward: Eq. 2 (`firmware.reward`); with params.tracker = 0, n and the coverage come from
  messages only (`firmware.cluster_estimate`, `firmware.coverage_estimate`; the table is the same);
- the back-off reflex of Eq. 1 stays (as in `lrsf_hardcoded`, with the slight turn): while some
  overlap exceeds 2% the robot backs off and takes no decision; a new one follows.

LEDs: the destination quadrant's colour while moving (red, green, purple, blue for Q1..Q4),
yellow stopped, cyan backing off. `state`: 0 moving, 1 back-off, 2 stopped.

Integers only, no allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC
from firmware.learner import Learner
from firmware.navigate import QUADRANT_LEDS, Navigator, quadrant_of
from firmware.overlap import Overlap
from hal.compat import const, zeros
from hal.contract import require_pose, require_tracker
from hal.palette import LED_CYAN, LED_YELLOW

_MOVING = const(0)
_BACKOFF = const(1)
_STOPPED = const(2)

_NORMAL = const(0)
_SPEED_UP = const(5)
_SLOW_DOWN = const(6)
_STOP = const(7)


def size_state(n, tr):
    """The LRSF RL state (0..3) from my cluster's size n and the swarm's size TR."""
    if n >= tr:
        return 3
    if n <= 1:
        return 0
    if 3 * n < 2 * tr:
        return 1
    return 2


class LrsfRl:
    """Quadrant navigation whose destination and speed a per-robot Q-table chooses."""

    NAME = "lrsf-rl"
    FIELD = "quadrants"
    STATE_NAMES = ("moving", "backoff", "stopped")
    RL_STATES = ("alone", "n<2/3TR", "n<TR", "n=TR")
    RL_ACTIONS = ("normal", "go-Q1", "go-Q2", "go-Q3", "go-Q4", "speed-up", "slow-down", "stop")
    QUADRANT_LEDS = QUADRANT_LEDS

    def __init__(self, hal, params):
        require_pose(hal, self.NAME)
        self.hal = hal
        # 12 attributes at most (tr and params are the learner's; the speed steps and bounds derive from
        # params when an action needs them): a 13th grows the instance's table from 12 to 17 slots on
        # MicroPython (48 B of this 1 KiB budget), and each attribute name is a string in its RAM.
        self.speed = params.v_max_mm_s
        self.floor = zeros("H", 3)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params, wiggle=1)
        self.nav = Navigator(hal, params)
        # params.tracker = 0: n and the coverage from messages only (no arena tracker). The estimators
        # are imported here: a robot with the tracker never loads them (3.5 KB of lrsf-rl's MicroPython heap).
        self.est = None
        if not params.tracker:
            from firmware.coverage_estimate import radio_estimate  # one module name + one function: RAM

            self.est = radio_estimate(hal, params, self.overlap)
        if self.est is None:
            require_tracker(hal, self.NAME)
        self.learner = Learner(hal, params, self.NAME, 4, 8, self.est)
        self.action = _NORMAL
        self.state = _MOVING

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers, table, counters)."""
        return (6 + self.overlap.nbytes() + self.backoff.nbytes() + self.nav.nbytes()
                + self.learner.nbytes() + 6 * 4 + (0 if self.est is None else self.est.nbytes()))

    def act(self, a, q):
        """Carry out action a, chosen in quadrant q."""
        nav = self.nav
        self.action = a
        if a == _NORMAL:
            nav.pick(q - 1 if q > 1 else 1)
        elif a <= 4:
            nav.pick(a)
        elif a == _SPEED_UP:
            step = self.learner.params.speed_up_mm_s
            top = self.learner.params.v_max_mm_s * 3 // 2
            self.speed = self.speed + step if self.speed + step < top else top
        elif a == _SLOW_DOWN:
            step = self.learner.params.speed_up_mm_s
            v_low = step if step > 0 else 1
            self.speed = self.speed - step if self.speed - step > v_low else v_low
        if a != _STOP and nav.dest == 0:
            nav.pick(q - 1 if q > 1 else 1)

    def step(self):
        hal = self.hal
        hal.floor(self.floor)
        q = quadrant_of(self.floor[0])
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        if ov.f_max > GOOD_FRAC:  # ov.too_much() without a call: step() runs every tick
            hal.drive(self.backoff.speed(ov.f_max), self.backoff.w)
            hal.led(LED_CYAN)
            self.state = _BACKOFF
            return
        if self.backoff.active:  # most ticks: no back-off to end
            self.backoff.stop()
        nav = self.nav
        nav.read_pose()
        learner = self.learner
        s = size_state(n, learner.tr)
        moving = self.action != _STOP
        if (self.state == _BACKOFF or learner.a < 0 or s != learner.s or learner.due()
                or (moving and nav.reached())):
            self.act(learner.decide(s, n, ov), q)
        if self.action == _STOP:
            hal.drive(0, 0)
            hal.led(LED_YELLOW)
            self.state = _STOPPED
            return
        if nav.reached():
            # Reached, and the action kept its target (speed up / slow down): the normal next spot.
            nav.pick(q - 1 if q > 1 else 1)
        nav.steer(self.speed)
        hal.led(self.QUADRANT_LEDS[nav.dest - 1])
        self.state = _MOVING
