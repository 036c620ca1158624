"""Boot parameters of every controller: `Params()` is the paper's set-up, all integers.

A host fills the fields it knows from its world (TR, r_c, the arena, the motors, tau_floor) and
may override the tunable ones from a scenario's ``[params]`` table. Speeds are per second, as
the HAL's `drive()` takes them (TICK_HZ = 30, so 2 mm per tick is 60 mm/s).

MicroPython-compatible: plain class, integer attributes, no imports but hal.
"""

from hal.contract import TICK_HZ


class Params:
    """Integer boot parameters. Attribute docs give unit and default."""

    #: Names a host derives from its world; a scenario's [params] table may not set them.
    DERIVED = ("tr", "r_c_mm", "v_max_mm_s", "w_max_mrad_s", "arena_w_mm", "arena_h_mm", "tau_floor",
               "alpha_256", "gamma_256", "eps16", "decision_ticks", "save_ticks", "learn", "greedy")
    #: Names a scenario's [params] table may set, with their allowed range (inclusive).
    TUNABLE = {
        "v_unit_mm_s": (1, 1000),
        "gentle_turn_permille": (0, 1000),
        "backoff_window_ticks": (1, 10000),
        "wait_ticks": (1, 1000000),
        "leave_ticks": (0, 1000000),
        "target_tol_mm": (1, 10000),
        "speed_up_mm_s": (0, 1000),
        "coverage_estimate": (0, 1),
        "tracker": (0, 1),
    }

    #: Every field, in a fixed order: a recording (hal.replay) stores the values in this order.
    FIELDS = ("tr", "r_c_mm", "v_max_mm_s", "w_max_mrad_s", "v_unit_mm_s", "gentle_turn_permille",
              "backoff_window_ticks", "wait_ticks", "leave_ticks", "target_tol_mm", "speed_up_mm_s",
              "coverage_estimate", "alpha_256", "gamma_256", "eps16", "decision_ticks", "save_ticks",
              "learn", "greedy", "arena_w_mm", "arena_h_mm", "tau_floor", "tracker")

    def __init__(self):
        #: TR, robots in the swarm.
        self.tr = 8
        #: Coverage (communication) radius r_c, mm.
        self.r_c_mm = 75
        #: Eq. 3's maximum forward speed, mm/s (2 mm per tick).
        self.v_max_mm_s = 2 * TICK_HZ
        #: Maximum turn rate, mrad/s (0.3 rad per tick).
        self.w_max_mrad_s = 300 * TICK_HZ
        #: Eq. 1's speed unit V_UNIT, mm/s (0.5 mm per tick): a back-off is
        #: (e^f_max + U(0,1)) * V_UNIT <= 3.72 * 15 = 56 mm/s, under V_MAX.
        self.v_unit_mm_s = TICK_HZ // 2
        #: Gentle turn of the orbit rules, per mille of the maximum turn rate (0.3).
        self.gentle_turn_permille = 300
        #: A back-off is judged over this many ticks; its direction flips if the overlap grew.
        self.backoff_window_ticks = 10
        #: LRSF: how long a stopped robot waits for the swarm before it moves on, ticks.
        self.wait_ticks = 600
        #: LRSF: after giving up a wait, the Q1 stop rule is ignored for this long, ticks.
        self.leave_ticks = 150
        #: LRSF: a navigation target counts as reached within this distance, mm.
        self.target_tol_mm = 20
        #: RL: the "speed up" action adds this to Eq. 3's speed, mm/s (0.3 mm per tick).
        self.speed_up_mm_s = 9
        #: RL: estimate my cluster's coverage from my own neighbours instead of asking the
        #: tracker (firmware.reward), 0 or 1.
        self.coverage_estimate = 0
        #: RL: learning rate alpha and discount gamma as numerator/256 (0.1 -> 26, 0.9 -> 230),
        #: exploration epsilon as numerator/65536 (0.1 -> 6554).
        self.alpha_256 = 26
        self.gamma_256 = 230
        self.eps16 = 6554
        #: RL: a decision epoch at least every this many ticks (besides state changes).
        self.decision_ticks = 60
        #: RL: write the Q-table to the store every this many ticks while learning (0 = never).
        self.save_ticks = 3000
        #: RL: 1 = learn online; 0 = frozen table. greedy = 1: never explore (epsilon = 0).
        self.learn = 1
        self.greedy = 0
        #: Arena size, mm (LRSF picks targets in quadrants of it).
        self.arena_w_mm = 900
        self.arena_h_mm = 900
        #: HRSF: the lowest contour a robot may follow (0..1023); the host sets it to the
        #: highest field reading within r_c of a wall, so that orbits keep r_c from walls.
        self.tau_floor = 0
        #: 1 = cluster_size() (and the learners' cluster_coverage()) from the arena tracker; 0 =
        #: estimate them from messages only (firmware.cluster_estimate, and for the learners
        #: firmware.coverage_estimate; needs a radio, never asks the tracker).
        self.tracker = 1
