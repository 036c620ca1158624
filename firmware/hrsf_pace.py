"""HRSF pace learner: orbit the light as hrsf-hardcoded does; a Q-table sets my cluster's pace.

Designed from what the reproduction showed (issue 14): hrsf-rl sees overlaps only in thirds and
cannot back off, so it ends bunched; the hard-coded twin spaces well (the back-off reflex, and
Eq. 3 giving every member of a cluster one speed, so two clusters that touch stop closing at d
just under 2 r_c) but is slow: Eq. 3's speeds differ by V_MAX / TR between sizes (0.25 mm a
tick at 8 robots), so a small cluster catches a big one a quarter millimetre a tick. This
learner keeps the twin's motion and spacing and learns what Eq. 3 fixes: my cluster's pace.

- base, as hrsf-hardcoded: descend the gradient and follow the contour (`firmware.orbit.Contour`);
  any overlap over 2% -> the back-off reflex (Eq. 1, `firmware.backoff`, along the orbit; green);
  no decision is taken then, one follows it;
- states, from n = cluster_size() against TR (every member of a cluster sees the same n at the
  same tick, so a frozen greedy table moves a cluster as one; the buckets scale with TR, so a
  table trained at 8 robots reads 16 or 32): 0 n = 1, 1 n <= TR/4, 2 n <= TR/2, 3 n <= 3 TR/4,
  4 n < TR, 5 n = TR (at 8 robots: 1, 2, 3-4, 5-6, 7, 8); plus 6 for "stale" (states 6..11,
  names ending in "+"): my size bucket has not changed for _STALE ticks (1,200, a lone robot's lap
  at full speed), so a table can tell "others are still coming to me" from "nobody comes" and
  leave a hold that became a deadlock (two clusters that both hold never meet);
- actions: 0 pace: Eq. 3's speed V_MAX (1 - n/TR) (the twin's; red), 1 full: V_MAX (purple),
  2 hold: stop (yellow). A reverse action (V_MAX / 2 back along the orbit) was tried and dropped:
  no hand-set table gained from it and trained tables that used it did worse (README);
- decision epochs: a state change (a join, a split, turning stale: every member decides at the
  same tick), the end of a back-off, and the ticks that are multiples of `decision_ticks` (a
  grid on the shared clock rather than "since my last decision", so members stay in step);
- reward (Q10; Eq. 2 is still what `simhost.training` reports): `pace_reward`, Eq. 2's size term
  n/TR - 1 per `decision_ticks` of the epoch's length (what an episode sums is the time my cluster
  was short of the whole swarm, weighted by how short), less 1/4 per decision_ticks for holding
  still while the swarm is not whole (without it every table trained learned to hold in small
  clusters, which pays while lone robots still come and deadlocks once none is left), less 1/4
  for a back-off in the epoch. Eq. 2's coverage term is left out: once the reflex keeps the
  spacing it is about n/TR again; what is left to learn is how soon clusters meet;
- discount per epoch length (semi-Markov Q-learning): gamma per decision_ticks, linear in between,
  so that splitting and rejoining often (short epochs) does not discount future costs away;
- exploration is the cluster's: with probability epsilon (`explore_hash` of the tick, n and the
  tracker's coverage of my cluster, values every member shares) the whole cluster tries one
  action; a robot exploring on its own would tear its cluster and teach the table that any
  change of pace is bad. The table's own epsilon-greedy draw is off (`QTable.eps16 = 0`).

What it reached, every attempt, and the ablations: README, "hrsf-pace" (on held-out seeds it ends
as one cluster more often than the twin, but is not faster).

`state` (traces, the wire): 0 pace, 1 full, 2 hold, 3 back-off. With params.tracker = 0, n and
the coverage come from messages (`firmware.coverage_estimate`, as hrsf-rl's).
Integers only, no allocation in step(). Imports only array, hal and firmware.
"""

from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC
from firmware.learner import Learner
from firmware.orbit import Contour
from firmware.overlap import Overlap
from hal.compat import const
from hal.contract import COVERAGE_ONE, require_tracker
from hal.palette import LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW

_PACE = const(0)
_FULL = const(1)
_HOLD = const(2)
_BACKOFF = const(3)
#: Q10: what a back-off in a decision epoch costs.
_BUNCHED = const(256)
#: Q10 per decision_ticks: what holding still costs while the swarm is not whole.
_IDLE = const(256)
#: A cluster whose size has not changed for this many ticks is stale: about the time a lone robot
#: at full speed takes to go round the orbit (2,360 mm at 2 mm a tick in the paper's arena).
_STALE = const(1200)


def size_state(n, tr):
    """The state (0..5) from my cluster's size n and the swarm's size TR."""
    if n >= tr:
        return 5
    if n <= 1:
        return 0
    if 4 * n <= tr:
        return 1
    if 2 * n <= tr:
        return 2
    if 4 * n <= 3 * tr:
        return 3
    return 4


def pace_reward(ticks, dt, n, tr, backoff, hold):
    """The learner's reward (Q10) for the epoch that just ended, `ticks` long: Eq. 2's size term
    n/TR - 1 per `dt` ticks (so its sum over an episode is the time my cluster was short of the
    whole swarm, weighted by how short), less 1/4 per dt for holding still while short of it
    (`hold`: that was the epoch's action), less 1/4 if I backed off in it; the epoch counts at
    most 4 dt. (Parameter names are a board's qstrs too: these reuse names it already has.)"""
    if ticks > 4 * dt:
        ticks = 4 * dt
    r = -(ticks * COVERAGE_ONE // dt) * (tr - n) // tr
    if hold and n < tr:
        r -= ticks * _IDLE // dt
    if backoff:
        r -= _BUNCHED
    return r


def explore_hash(t, n, c):
    """16 bits that every member of a cluster computes alike at a decision epoch: from the tick,
    my cluster's size and the tracker's coverage of it (one value per cluster). Three xorshift16
    rounds; every intermediate stays under 2**24 (a 32-bit board's small ints)."""
    h = ((t & 0xFFFF) ^ ((n & 0xFF) << 8) ^ (c & 0xFFFF) ^ 0x5A5A) | 1
    for _ in range(3):
        h ^= (h << 7) & 0xFFFF
        h ^= h >> 9
        h ^= (h << 8) & 0xFFFF
    return h


class HrsfPace:
    """Orbit the central light with the twin's back-off; a per-robot Q-table sets the pace."""

    NAME = "hrsf-pace"
    FIELD = "cone"
    STATE_NAMES = ("pace", "full", "hold", "backoff")
    # The stale states' names ("...+") are made at import, not written out: each string literal is a
    # name in a board's qstr pool, and six more crossed the pool's growth step (2.3 KB of heap).
    RL_STATES = tuple(x + s for s in ("", "+") for x in ("alone", "n<=TR/4", "n<=TR/2", "n<=3TR/4", "n<TR", "n=TR"))
    RL_ACTIONS = ("pace", "full", "hold")
    LEDS = (LED_RED, LED_PURPLE, LED_YELLOW)

    def __init__(self, hal, params):
        # 12 attributes at most: a 13th grows a MicroPython instance's table from 12 to 17 slots.
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.contour = Contour(hal, params)
        self.overlap = Overlap(hal, params)
        self.backoff = Backoff(hal, params)
        # params.tracker = 0: n and the coverage from messages only (imported only then, as hrsf-rl's).
        self.est = None
        if not params.tracker:
            from firmware.coverage_estimate import radio_estimate

            self.est = radio_estimate(hal, params, self.overlap)
        if self.est is None:
            require_tracker(hal, self.NAME)
        learner = Learner(hal, params, self.NAME, 12, 3, self.est)
        self.learner = learner
        # Exploration is the cluster's, not the robot's (explore_hash): the table never explores
        # on its own rand() draws.
        self.eps16 = learner.q.eps16 if learner.q.learn and not learner.q.greedy else 0
        learner.q.eps16 = 0
        self.t0 = 0  # the tick my cluster's size bucket last changed (Backoff's name: no new qstr)
        self.state = _PACE

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers, table, counters)."""
        return (self.contour.nbytes() + self.overlap.nbytes() + self.backoff.nbytes()
                + self.learner.nbytes() + 4 * 4 + (0 if self.est is None else self.est.nbytes()))

    def step(self):
        hal = self.hal
        contour = self.contour
        contour.read()
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        f_max = ov.f_max
        if f_max > GOOD_FRAC:  # the reflex: no decision while it runs
            v = self.backoff.speed(f_max)
            hal.drive(v, contour.turn(v < 0))
            hal.led(LED_GREEN)
            self.state = _BACKOFF
            return
        learner = self.learner
        s = size_state(n, self.tr)
        now = hal.ticks()
        if s != learner.s % 6:
            self.t0 = now
        elif now - self.t0 >= _STALE:
            s += 6
        # Epochs on the clock's grid, so that every member of a cluster decides at the same ticks.
        on_grid = now % learner.params.decision_ticks == 0
        if self.state == _BACKOFF or learner.a < 0 or s != learner.s or on_grid:
            p = learner.params
            dt = p.decision_ticks
            # The last epoch began at learner.next_decision - dt (the learner keeps no other clock).
            elapsed = now - learner.next_decision + dt
            # Discount by the epoch's length (semi-Markov Q-learning): gamma per dt ticks, linear
            # in between. With gamma per decision, a policy that splits and joins clusters often
            # (many short epochs) would see its future costs discounted more, and look better.
            g = 256 - (256 - p.gamma_256) * elapsed // dt
            learner.q.gamma = g if g > 0 else 0
            # A back-off ends in a decision, so one still active backed off in this epoch.
            bo = self.backoff
            a = learner.decide(s, n, ov, pace_reward(elapsed, dt, n, self.tr, bo.active, learner.a == _HOLD))
            if bo.active:
                bo.stop()
            if self.eps16 and self.state != _BACKOFF:
                h = explore_hash(now, n, learner.coverage(n, ov))
                if h < self.eps16:
                    a = (explore_hash(h, now, n) * 3) >> 16  # one of the 3 actions, the cluster's alike
                    learner.a = a
            self.state = a
        act = self.state
        v = self.v_max * (self.tr - n) // self.tr  # Eq. 3
        if act == _FULL:
            v = self.v_max
        elif act == _HOLD:
            v = 0
        # At n = TR Eq. 3's speed is 0: the robot halts instead of spinning on the spot.
        hal.drive(v, contour.turn(0) if v else 0)
        hal.led(self.LEDS[act])
