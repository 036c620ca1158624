"""The closed loop: determinism, recording, and a firmware fault that stops one robot only."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np

from hal.palette import LED_FAULT, LED_RED
from simhost.metrics import METRIC_COLUMNS, frame_metrics
from simhost.scenario import Scenario
from simhost.sim import FAULT_STATE, Simulation
from simhost.spatial import BRUTE_FORCE_MAX, close_pairs


def run(**kw):
    sc = Scenario(**{"ticks": 120, **kw})
    return Simulation(sc).run(record_every=10)


def test_same_seed_same_trace_other_seed_other_trace():
    a, b, c = run(seed=5), run(seed=5), run(seed=6)
    assert a.trace_sha256 == b.trace_sha256
    assert np.array_equal(a.x, b.x) and np.array_equal(a.led, b.led)
    assert c.trace_sha256 != a.trace_sha256


def test_trace_hash_is_the_same_in_another_process():
    code = (
        "from simhost.scenario import Scenario; from simhost.sim import Simulation;"
        "print(Simulation(Scenario(ticks=120, seed=5, controller='lrsf-hardcoded')).run().trace_sha256)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == run(seed=5, controller="lrsf-hardcoded").trace_sha256


def test_records_every_k_ticks_and_the_last_tick():
    r = run(ticks=95)
    assert list(r.tick) == list(range(0, 100, 10)[:10]) + [95]
    assert r.x.shape == (11, 8) and r.state.shape == (11, 8) and r.led.dtype == np.uint8
    assert len(r.metrics[0]) == len(METRIC_COLUMNS)
    # The recorded metrics are those of the recorded positions.
    m = frame_metrics(np.stack([r.x[-1], r.y[-1]], axis=1), 75.0)
    assert r.metrics[-1][1:] == tuple(m[c] for c in METRIC_COLUMNS[1:])


def test_robots_stay_inside_the_arena():
    r = run(ticks=600, seed=2)
    assert r.x.min() >= 9.0 and r.x.max() <= 891.0
    assert r.y.min() >= 9.0 and r.y.max() <= 891.0


class Faulty:
    """Robot 2 divides by zero at tick 7; the others drive in a circle in red."""

    NAME = "faulty"
    FIELD = "cone"
    STATE_NAMES = ("ok",)

    def __init__(self, hal, params):
        self.hal = hal
        self.state = 0

    def step(self):
        if self.hal.index == 2 and self.hal.ticks() == 7:
            return 1 // 0
        self.hal.drive(30, 100)
        self.hal.led(LED_RED)


def test_a_firmware_exception_stops_that_robot_only():
    sim = Simulation(Scenario(ticks=40, seed=1), controller_cls=Faulty)
    start = sim.world.xy.copy()
    r = sim.run(record_every=10)
    assert len(r.faults) == 1
    f = r.faults[0]
    assert (f.robot, f.tick) == (2, 7) and "ZeroDivisionError" in f.error and "test_sim.py" in f.where
    assert "robot 2 faulted at tick 7" in f.line()
    assert r.led[-1, 2] == LED_FAULT and r.state[-1, 2] == FAULT_STATE
    assert all(r.led[-1, k] == LED_RED for k in range(8) if k != 2)
    # The faulted robot halts (within the one tick of actuation latency); the others move on.
    assert np.hypot(*(sim.world.xy[2] - start[2])) < 30 * 9 / 30 + 1
    assert all(np.hypot(*(sim.world.xy[k] - start[k])) > 20 for k in range(8) if k != 2)
    assert r.summary()["faults"][0]["robot"] == 2


class TwoFaulty(Faulty):
    """Robots 2 and 5 raise at tick 7, robot 7 (the last) at tick 9."""

    def step(self):
        k, t = self.hal.index, self.hal.ticks()
        if (k in (2, 5) and t == 7) or (k == 7 and t == 9):
            raise RuntimeError(f"robot {k} gives up")
        self.hal.drive(30, 100)
        self.hal.led(LED_RED)


def test_faults_in_one_tick_stop_each_robot_and_the_loop_goes_on():
    r = Simulation(Scenario(ticks=20, seed=1), controller_cls=TwoFaulty).run(record_every=10)
    assert [(f.robot, f.tick) for f in r.faults] == [(2, 7), (5, 7), (7, 9)]
    assert all("RuntimeError" in f.error and "test_sim.py" in f.where for f in r.faults)
    assert [k for k in range(8) if r.state[-1, k] == FAULT_STATE] == [2, 5, 7]
    assert all(r.led[-1, k] == LED_RED for k in (0, 1, 3, 4, 6))


def test_brute_force_and_tree_neighbour_search_agree():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 900, size=(BRUTE_FORCE_MAX, 2))
    small = close_pairs(xy, 150.0)
    big = close_pairs(np.vstack([xy, [[5000.0, 5000.0]]]), 150.0)  # one more point: the k-d tree
    for a, b in zip(small, big):
        assert np.array_equal(a, b)


def test_a_scaled_arena_of_512_robots_is_repeatable_and_matches_a_fresh_search():
    """The paper's density at 512 robots (a 7.2 m arena): the numpy frame, the Verlet list of
    the neighbour search and the batch I/O of a large world, checked against a fresh search."""
    side = 900.0 * math.sqrt(512 / 8)
    sc = Scenario().with_overrides(robots=512, ticks=40, seed=3, arena_width_mm=side, arena_height_mm=side)
    sim = Simulation(sc)
    for _ in range(sc.ticks):
        frame = sim.sense()
        want = close_pairs(sim.world.xy, 2.0 * sc.coverage_radius_mm)
        for a, b in zip(want, frame.pairs):
            assert np.array_equal(a, b)
        sim.think()
        sim.act()
    nl = sim.sensors._neighbour_list
    assert 1 <= nl.searches < sc.ticks  # the candidates were reused between searches
    xy = sim.world.xy
    r = sc.robot_radius_mm
    assert xy.min() > r - 1.0 and xy.max() < side - r + 1.0
    again = Simulation(sc).run(record_every=10)
    assert again.trace_sha256 == Simulation(sc).run(record_every=10).trace_sha256
    assert again.x.shape == (5, 512) and again.metrics[-1][METRIC_COLUMNS.index("tick")] == 40


class _FaultsAt:
    """Robots 0, 3 and the last one raise at tick 4; robot 5 at tick 9."""

    def __init__(self, hal, params):
        self.hal = hal
        self.state = 0
        self.last = params.tr - 1

    def step(self):
        k, t = self.hal.index, self.hal.ticks()
        if (k in (0, 3, self.last) and t == 4) or (k == 5 and t == 9):
            raise RuntimeError(f"robot {k}")
        self.hal.drive(30, 0)
        self.hal.led(LED_RED)


def test_several_faults_in_one_tick_stop_exactly_those_robots():
    sim = Simulation(Scenario(ticks=20, seed=2), controller_cls=_FaultsAt)
    r = sim.run(record_every=5)
    assert [(f.robot, f.tick, f.error) for f in r.faults] == [
        (0, 4, "RuntimeError: robot 0"), (3, 4, "RuntimeError: robot 3"), (7, 4, "RuntimeError: robot 7"),
        (5, 9, "RuntimeError: robot 5")]
    assert [int(s) for s in r.state[-1]] == [FAULT_STATE if k in (0, 3, 5, 7) else 0 for k in range(8)]
    assert [int(c) for c in r.led[-1]] == [LED_FAULT if k in (0, 3, 5, 7) else LED_RED for k in range(8)]


def test_a_numpy_frame_swarm_shares_the_headings_cos_and_sin_and_keeps_its_trace():
    # 64 robots: the numpy frame, whose centre floor sensor and World.step take the same
    # cos/sin (World.heading_trig); the trace and metrics must be those of each computing its own.
    from tools.bench import scaled_scenario

    sc = scaled_scenario(64, 60)
    shared = Simulation(sc)
    own = Simulation(sc)
    own._share_trig = False
    assert shared._share_trig
    a, b = shared.run(record_every=10), own.run(record_every=10)
    assert a.trace_sha256 == b.trace_sha256 and a.metrics == b.metrics
    # A frame's cos/sin go to the step of that tick only: a world refreshed since computes its own.
    w = shared.world
    real_step = w.step
    given = []
    w.step = lambda v, om, trig=None: (given.append(trig is not None), real_step(v, om, trig))
    shared.sense()
    shared.act()
    shared.sense()
    w.refresh()
    shared.act()
    assert given == [True, False]
