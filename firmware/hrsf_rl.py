"""HRSF reinforcement learning (paper, section 2.2.2): orbit the light; learn when to hurry or stop.

The robot orbits exactly as `hrsf_hardcoded` does (`firmware.orbit.Contour`, Eq. 3's
speed v = V_MAX (1 - n/TR)), but what it does with that speed is learned:

- states, from my largest overlap f_max (sensor E and the lens table):
  0 no neighbour, 1 f_max > 2/3, 2 1/3 < f_max <= 2/3, 3 f_max <= 1/3;
- actions: 0 keep Eq. 3's speed (red), 1 that speed + 0.3 mm per tick (purple), 2 stop (yellow),
  the paper's Fig. 8 colours;
- decision epochs: when the state changes, and at least every `decision_ticks` (60) ticks;
- reward: Eq. 2 (`firmware.reward`), from cluster_size() and the tracker's cluster_coverage(),
  or with params.tracker = 0 from messages only (`firmware.cluster_estimate` for n,
  `firmware.coverage_estimate` for the coverage; the table's shape and name are the same, so a
  table trained with the tracker boots the tracker-free variant).

There is no hard-coded back-off here: the paper's HRSF RL has none, and overlaps are what the
learner must fix (the states see overlaps only in thirds, so a learned policy fixes big overlaps
and tolerates small ones; ARCHITECTURE.md's prototype ended bunched, overlaps 0.4-0.8).
`state` (traces, the wire) is the action being carried out: 0 keep, 1 speed up, 2 stop.

Integers only, no allocation in step(). Imports only array, hal and firmware.
"""

from firmware.learner import Learner
from firmware.orbit import Contour
from firmware.overlap import Overlap
from hal.compat import const
from hal.contract import require_tracker
from hal.palette import LED_PURPLE, LED_RED, LED_YELLOW

_KEEP = const(0)
_SPEED_UP = const(1)
_STOP = const(2)
_TWO_THIRDS = const(10923)  # Q14
_ONE_THIRD = const(5461)


def overlap_state(n_neighbors, f_max):
    """The HRSF RL state (0..3) from neighbour count and largest overlap (Q14)."""
    if n_neighbors == 0:
        return 0
    if f_max > _TWO_THIRDS:
        return 1
    if f_max > _ONE_THIRD:
        return 2
    return 3


class HrsfRl:
    """Orbit the central light; a per-robot Q-table picks keep / speed up / stop."""

    NAME = "hrsf-rl"
    FIELD = "cone"
    STATE_NAMES = ("keep", "speed-up", "stop")
    RL_STATES = ("alone", "overlap>2/3", "overlap>1/3", "overlap<=1/3")
    RL_ACTIONS = ("keep", "speed-up", "stop")
    LEDS = (LED_RED, LED_PURPLE, LED_YELLOW)

    def __init__(self, hal, params):
        self.hal = hal
        self.tr = params.tr
        self.v_max = params.v_max_mm_s
        self.speed_up = params.speed_up_mm_s
        self.contour = Contour(hal, params)
        self.overlap = Overlap(hal, params)
        # params.tracker = 0: n and the coverage from messages only (no arena tracker). The estimators
        # are imported here: a robot with the tracker never loads them (3.5 KB of lrsf-rl's MicroPython heap).
        self.est = None
        if not params.tracker:
            from firmware.coverage_estimate import radio_estimate  # one module name + one function: RAM

            self.est = radio_estimate(hal, params, self.overlap)
        if self.est is None:
            require_tracker(hal, self.NAME)
        self.learner = Learner(hal, params, self.NAME, 4, 3, self.est)
        self.state = _KEEP

    def nbytes(self):
        """Bytes of state this controller keeps between ticks (buffers, table, counters)."""
        return self.contour.nbytes() + self.overlap.nbytes() + self.learner.nbytes() + 6 * 4 + (
            0 if self.est is None else self.est.nbytes())

    def step(self):
        hal = self.hal
        self.contour.read()
        ov = self.overlap
        ov.read()
        n = hal.cluster_size() if self.est is None else self.est.step()
        s = overlap_state(ov.n, ov.f_max)
        learner = self.learner
        if s != learner.s or learner.due():
            self.state = learner.decide(s, n, ov)
        act = self.state
        if act == _STOP:
            hal.drive(0, 0)
        else:
            v = self.v_max * (self.tr - n) // self.tr
            if act == _SPEED_UP:
                v += self.speed_up
            # At n = TR Eq. 3's speed is 0: the robot halts instead of spinning on the spot.
            hal.drive(v, self.contour.turn(0) if v else 0)
        hal.led(self.LEDS[act])
