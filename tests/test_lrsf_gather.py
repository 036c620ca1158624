"""lrsf-gather-rl (firmware/lrsf_gather.py): its states, reward, moves, restless bit and back-off
reflex with a scripted HAL, and its committed table against the all-zero one on held-out seeds."""

from __future__ import annotations

from array import array
from pathlib import Path

import pytest

from firmware.lrsf_gather import LrsfGather, gather_reward, gather_state
from firmware.params import Params
from hal.palette import LED_CYAN, LED_RED, LED_YELLOW
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tests.scripted import ScriptedHal, scripted_params

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "tables" / "lrsf-gather-rl" / "lrsf-gather-rl.qt"
TO_Q1, WAIT = 0, 1


def params(**kw) -> Params:
    # deterministic choices; frozen: the scripted best action stays best
    return scripted_params(**{"eps16": 0, "learn": 0, **kw})


@pytest.mark.parametrize("n, size", [(1, 0), (2, 1), (3, 2), (4, 2), (5, 3), (7, 3), (8, 4), (9, 4)])
def test_states_from_size_quadrant_and_restless(n, size):
    for q, in_q1 in ((1, 1), (2, 0), (3, 0), (4, 0)):
        for restless in (0, 1):
            s = gather_state(n, 8, q, restless)
            assert s == (size * 2 + in_q1) * 2 + restless
            name = LrsfGather.RL_STATES[s]
            assert name.startswith(("alone", "n=2", "n<=TR/2", "n<TR", "n=TR")[size])
            assert ("Q1" in name) == bool(in_q1) and name.endswith("restless") == bool(restless)


def test_table_is_20_by_2_int16_and_the_controller_under_1_kib():
    ctrl = LrsfGather(ScriptedHal(), params())
    q = ctrl.learner.q
    assert (q.states, q.actions) == (len(LrsfGather.RL_STATES), len(LrsfGather.RL_ACTIONS)) == (20, 2)
    assert q.nbytes() == 80 <= 128 and ctrl.nbytes() < 1024
    assert len(set(LrsfGather.RL_STATES)) == 20


def test_reward_pays_size_q1_the_whole_swarm_held_and_charges_a_stalled_wait():
    assert gather_reward(1, 8, 3, 0, 0) == 128 - 1024
    assert gather_reward(1, 8, 1, 0, 0) == 128 - 1024 + 256  # in Q1, where the field says to gather
    assert gather_reward(4, 8, 2, 1, 0) == 512 - 1024
    assert gather_reward(4, 8, 2, 1, 1) == 512 - 1024 - 512  # waiting restless: the cluster does not grow
    assert gather_reward(4, 8, 2, 0, 1) == 512 - 1024  # leaving (restless, moving) is not charged
    assert gather_reward(8, 8, 4, 1, 1) == 1024  # the whole swarm, held: the most it pays
    assert gather_reward(8, 8, 1, 0, 0) == 0  # the whole swarm still moving: not yet the task's cluster


def choose(ctrl: LrsfGather, state: int, action: int) -> None:
    vals = ctrl.learner.q.values
    vals[2 * state:2 * state + 2] = array("h", [0, 0])
    vals[2 * state + action] = 100


def test_to_q1_heads_for_q1_from_anywhere_and_wait_stops():
    hal = ScriptedHal()
    ctrl = LrsfGather(hal, params())
    hal.floor_values = [895] * 3  # Q4: the hard-coded walk would go to Q3 first
    hal.pose_values = [200, 700, 0]
    choose(ctrl, gather_state(1, 8, 4, 0), TO_Q1)
    ctrl.step()
    nav = ctrl.nav
    assert nav.dest == 1 and nav.tx < 450 and nav.ty < 450 and hal.last_led == LED_RED and ctrl.state == 0
    hal.cluster = 3
    choose(ctrl, gather_state(3, 8, 4, 0), WAIT)
    hal.tick = 1
    ctrl.step()  # a state change: a decision
    assert hal.last_drive == (0, 0) and hal.last_led == LED_YELLOW and ctrl.state == 2


def test_restless_after_a_quarter_wait_without_growth_and_on_the_way_out():
    hal = ScriptedHal()
    p = params()
    ctrl = LrsfGather(hal, p)
    hal.floor_values = [100] * 3  # Q1
    hal.cluster = 3
    hal.neighbor_dists = [146]
    calm, restless = gather_state(3, 8, 1, 0), gather_state(3, 8, 1, 1)
    choose(ctrl, calm, WAIT)
    choose(ctrl, restless, TO_Q1)
    quarter = p.wait_ticks // 4
    ctrl.step()
    assert ctrl.learner.s == calm and ctrl.state == 2
    hal.tick = quarter - 10
    hal.cluster = 4  # the cluster grew: the count starts again
    ctrl.step()
    hal.tick = quarter + 10
    hal.cluster = 3
    ctrl.step()
    assert ctrl.learner.s == calm and ctrl.state == 2
    hal.tick = 2 * quarter + 10  # a quarter wait since the last change: restless, the table says leave
    ctrl.step()
    assert ctrl.learner.s == restless and ctrl.state == 0 and ctrl.nav.dest == 1
    hal.tick += p.leave_ticks - 1  # still leaving: the bit stays set, no stop in the state it left
    ctrl.step()
    assert ctrl.learner.s == restless and ctrl.state == 0
    hal.tick += 1
    ctrl.step()  # the way out is over: calm again, the table says wait
    assert ctrl.learner.s == calm and ctrl.state == 2


def test_backs_off_without_deciding_then_decides_with_a_new_target():
    hal = ScriptedHal()
    ctrl = LrsfGather(hal, params())
    hal.floor_values = [600] * 3  # Q3
    ctrl.step()
    due = ctrl.learner.next_decision
    hal.tick = 5
    hal.neighbor_dists = [80]
    ctrl.step()
    assert hal.last_drive[0] < 0 and hal.last_led == LED_CYAN and ctrl.state == 1
    assert ctrl.learner.next_decision == due and ctrl.nav.dest == 0
    hal.tick = 6
    hal.neighbor_dists = [146]
    ctrl.step()
    assert ctrl.learner.next_decision == 6 + 60 and ctrl.nav.dest in (1, 0) and ctrl.state in (0, 2)


def run_seeds(stores: bytes | None, seeds: range, ticks: int) -> tuple[int, int]:
    """(trials ending as one cluster, summed time to a stable cluster, ticks for a trial that never got there)."""
    ones, total = 0, 0
    for seed in seeds:
        sc = Scenario(controller="lrsf-gather-rl", seed=seed, ticks=ticks, frozen=True, greedy=True)
        s = Simulation(sc, stores=stores).run(record_every=10).summary()
        ones += s["final"]["clusters"] == 1
        total += ticks if s["time_to_stable_cluster"] is None else s["time_to_stable_cluster"]
    return ones, total


@pytest.mark.slow
def test_the_committed_table_beats_the_zero_table_on_held_out_seeds():
    seeds = range(200, 204)  # held out: training used 1000 and up; the test seeds 100-129 are never run here
    ones, total = run_seeds(TABLE.read_bytes(), seeds, 3000)
    zero_ones, zero_total = run_seeds(None, seeds, 3000)
    assert ones == len(seeds) and zero_ones < ones and total < zero_total
