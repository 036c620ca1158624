"""LRSF gathering learner (issue 14): the hard-coded LRSF moves; a Q-table chooses when to wait and when to go.

Why (issue 14's diagnosis of `lrsf_rl`): its state, my cluster's size alone, cannot tell a robot
that sits well in the whole swarm from one that should move, nor where it is; its reward (Eq. 2)
pays size far more than spacing and nothing for holding still; it must also learn how to move.
Here the moves are `lrsf_hardcoded`'s, and the table decides only WHEN, from what the robot reads:

- state (20), index (size * 2 + in_q1) * 2 + restless:
  size, from my cluster's n (tracker, or with params.tracker = 0 `firmware.cluster_estimate`):
  0 alone, 1 n = 2, 2 3 <= n <= TR/2, 3 n < TR, 4 n = TR (the whole swarm);
  in_q1: the floor says Q1 (the field's lowest quadrant, where the hard-coded robots stop);
  restless: I have waited `wait_ticks / 4` (150) without my cluster changing size (a change
  restarts the count), or I gave such a wait up less than `leave_ticks` (150) ago. The hard-coded
  rule gives up every wait after `wait_ticks` (600), even in a big cluster, which it then breaks;
  here the table decides per size and place whether a stalled wait goes on. The bit stays set on
  the way out, so a frozen table that chose to leave does not stop again at once in the state it
  left (the hard-coded `leave_ticks`).
- actions (2): 0 to-Q1, the hard-coded navigation with Q1 as its destination from anywhere
  (random spots in Q1, as the hard-coded walk's last leg and its search inside Q1; the walk
  Q4 -> Q3 -> Q2 -> Q1 goes round by way of two quadrants from Q4, which borders Q1); 1 wait
  (stop, yellow). A new target is drawn when one is reached, when the robot starts to move, and
  after a back-off (the way to the old one ran into a neighbour). Measured with hand-made tables
  (20 held-out seeds): the walk instead of to-Q1 was slower (2,450 against 1,474 ticks to a stable
  cluster, one policy); the first trained tables with walk as a third action were worse (README).
- the back-off reflex (Eq. 1, `firmware.backoff`, with the slight turn) stays as in the hard-coded
  controller: while some overlap exceeds 2% the robot backs off and takes no decision, so every
  decision is taken with every overlap <= 2%: spacing is the reflex's job, the table's is when.
- decision epochs: a state change, the end of a back-off, and every `decision_ticks` (60).
- reward (Q10, `gather_reward`), of the state reached and the action that reached it:
  n/TR - 1 (-7/8 alone), + 1/4 in Q1 (where the field says to gather: a cluster elsewhere is
  one the others, searching Q1, may never find), - 1/2 while waiting restless (a cluster that
  stopped growing); in the whole swarm + 1 if I waited there and 0 if I moved (a swarm still
  moving is not yet the stable cluster the task asks for). Eq. 2, the paper's, is what the host
  reports beside it (simhost.training's mean_reward). Tried and dropped (README): + 1/2 for
  the whole swarm whether held or not (the tables learned to keep moving in it), a stall charge
  of 1/4 (they waited on in stalled clusters), of 3/4 or 1 (they kept moving rather than wait).
A table of 20 x 2 int16 = 80 bytes.

The table matters: one that waits alone strands the robot until restless, one that moves in the
whole swarm breaks it, one that waits in a stalled small cluster keeps two clusters apart; the
all-zero table (ties at random at every epoch) and random tables are measured against the trained
one (README, "The controllers").

LEDs: red heading for Q1 (the hard-coded colour of that destination), yellow waiting, cyan backing off.
`state`: 0 navigate, 1 back-off, 2 wait.

Integers only, no allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC
from firmware.learner import Learner
from firmware.navigate import Navigator, quadrant_of
from firmware.overlap import Overlap
from hal.compat import const, zeros
from hal.contract import COVERAGE_ONE, require_pose, require_tracker
from hal.palette import LED_CYAN, LED_RED, LED_YELLOW

_MOVING = const(0)
_BACKOFF = const(1)
_WAITING = const(2)

_TO_Q1 = const(0)
_STOP = const(1)


def gather_state(n, tr, q, restless):
    """The state index (0..19) from my cluster's size n, the swarm's TR, my quadrant q and the
    restless bit (0 or 1)."""
    if n >= tr:
        z = 4
    elif n <= 1:
        z = 0
    elif n == 2:
        z = 1
    elif 2 * n <= tr:
        z = 2
    else:
        z = 3
    return ((z * 2 + (1 if q == 1 else 0)) << 1) + restless


def gather_reward(n, tr, q, waiting, restless):
    """The reward (Q10) of the state reached, with my cluster's size n and my quadrant q: n/TR - 1,
    + 1/4 in Q1 (where the field says to gather); in the whole swarm 1 if I waited there (0 if I
    moved: a swarm still moving is not yet the task's cluster); - 1/2 for waiting restless."""
    if n >= tr:
        return COVERAGE_ONE if waiting else 0
    r = n * COVERAGE_ONE // tr - COVERAGE_ONE + (COVERAGE_ONE >> 2 if q == 1 else 0)
    return r - (COVERAGE_ONE >> 1) if waiting and restless else r


class LrsfGather:
    """The hard-coded LRSF navigation to Q1, its back-off and its wait; a Q-table picks go or wait."""

    NAME = "lrsf-gather-rl"
    FIELD = "quadrants"
    STATE_NAMES = ("navigate", "backoff", "wait")
    # RL_STATES (20 names, index gather_state's) is set in firmware/__init__.py, where the hosts take
    # their controllers from: a board never imports that file, and 20 strings would be 900 B of its heap.
    RL_ACTIONS = ("to-Q1", "wait")

    def __init__(self, hal, params):
        require_pose(hal, self.NAME)
        # 12 attributes at most (a 13th grows a MicroPython instance's table from 12 to 17 slots);
        # TR and the waits are read from the learner's `params` when needed.
        self.hal = hal
        self.floor = zeros("H", 3)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params, wiggle=1)
        self.nav = Navigator(hal, params)
        # params.tracker = 0: n from messages only (imported here: a robot with the tracker never loads it).
        self.est = None
        if not params.tracker:
            from firmware.cluster_estimate import ClusterEstimate

            self.est = ClusterEstimate(hal, params)
        if self.est is None:
            require_tracker(hal, self.NAME)
        self.learner = Learner(hal, params, self.NAME, 20, 2, None)
        self.action = -1
        self.state = _MOVING
        # Attribute names the bundle already has (Backoff's t0, Overlap's n, ...): a new name is one
        # more string in a board's pool, and this bundle sits at its 300th.
        self.t0 = 0  # the tick my wait began or my cluster's size last changed
        self.n = 0  # my cluster's size at the last step
        self.timer = 0  # restless while moving until this tick (a wait given up)

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers, table, counters)."""
        return (6 + self.overlap.nbytes() + self.backoff.nbytes() + self.nav.nbytes()
                + self.learner.nbytes() + 7 * 4 + (0 if self.est is None else self.est.nbytes()))

    def step(self):
        hal = self.hal
        hal.floor(self.floor)
        q = quadrant_of(self.floor[0])
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        now = hal.ticks()
        if n != self.n:
            self.n = n
            self.t0 = now
        nav = self.nav
        if ov.f_max > GOOD_FRAC:  # ov.too_much() without a call: step() runs every tick
            hal.drive(self.backoff.speed(ov.f_max), self.backoff.w)
            hal.led(LED_CYAN)
            self.state = _BACKOFF
            nav.dest = 0
            return
        if self.backoff.active:  # most ticks: no back-off to end
            self.backoff.stop()
        learner = self.learner
        p = learner.params
        waiting = self.action == _STOP
        restless = 1 if ((waiting and now - self.t0 >= p.wait_ticks >> 2)
                         or (not waiting and now < self.timer)) else 0
        s = gather_state(n, learner.tr, q, restless)
        if self.state == _BACKOFF or learner.a < 0 or s != learner.s or learner.due():
            a = learner.decide(s, n, ov, gather_reward(n, learner.tr, q, waiting, restless))
            if a != self.action:
                if waiting and restless:
                    self.timer = now + p.leave_ticks  # a wait given up: restless on the way out
                if a == _STOP:
                    self.t0 = now
                nav.dest = 0
            self.action = a
        if self.action == _STOP:
            hal.drive(0, 0)
            hal.led(LED_YELLOW)
            self.state = _WAITING
            return
        nav.read_pose()
        if nav.dest == 0 or nav.reached():
            nav.pick(1)
        nav.steer(p.v_max_mm_s)
        hal.led(LED_RED)
        self.state = _MOVING
