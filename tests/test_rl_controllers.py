"""The RL controllers' states, actions, decision epochs and reward, with a scripted HAL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from array import array

from firmware import CONTROLLERS
from firmware.geometry import FRAC_ONE, lens_frac
from firmware.hrsf_rl import HrsfRl, overlap_state
from firmware.lrsf_rl import LrsfRl, size_state
from firmware.params import Params
from firmware.reward import estimate_coverage_q10, reward_q10
from hal.palette import LED_CYAN, LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW
from simhost.metrics import union_area_per_disc
from simhost.spatial import close_pairs
from tests.scripted import ScriptedHal, scripted_params


def params(**kw) -> Params:
    return scripted_params(**{"eps16": 0, **kw})  # deterministic choices unless a test asks for exploration


def test_reward_is_eq2_in_q10():
    assert reward_q10(8, 1024, 8) == 1024  # whole swarm, perfect coverage: +1
    assert reward_q10(1, 128, 8) == 128 + 128 - 1024  # alone: about -0.75 for TR = 8
    assert reward_q10(4, 500, 8) == 512 + 500 - 1024


def test_memory_tables_are_64_and_24_bytes_and_state_under_1_kib():
    lrsf = LrsfRl(ScriptedHal(), params())
    hrsf = HrsfRl(ScriptedHal(), params())
    assert lrsf.learner.q.nbytes() == 64 and hrsf.learner.q.nbytes() == 24
    assert lrsf.nbytes() < 1024 and hrsf.nbytes() < 1024
    for cls in CONTROLLERS.values():
        assert cls(ScriptedHal(), params()).nbytes() < 1024


def test_discount_default_is_the_papers():
    assert Params().gamma_256 == round(0.9 * 256)


@pytest.mark.parametrize("n,f,want", [(0, 0, 0), (1, 12000, 1), (2, 10923, 2), (1, 5462, 2), (1, 5461, 3), (3, 0, 3)])
def test_hrsf_rl_states_from_the_largest_overlap(n, f, want):
    assert overlap_state(n, f) == want


@pytest.mark.parametrize("n,want", [(1, 0), (2, 1), (5, 1), (6, 2), (7, 2), (8, 3)])
def test_lrsf_rl_states_from_the_cluster_size(n, want):
    assert size_state(n, 8) == want


def test_hrsf_rl_actions_speeds_and_leds():
    hal = ScriptedHal()
    ctrl = HrsfRl(hal, params(learn=0))
    hal.floor_values = [450, 400, 500]
    hal.cluster = 2
    for action, v, led in ((0, 45, LED_RED), (1, 45 + 9, LED_PURPLE), (2, 0, LED_YELLOW)):
        ctrl.learner.q.values[0:3] = array("h", [0, 0, 0])
        ctrl.learner.q.values[action] = 100  # state 0 (alone): this action is best
        ctrl.learner.next_decision = 0
        ctrl.step()
        assert ctrl.state == action and hal.last_drive[0] == v and hal.last_led == led
    hal.cluster = 8
    ctrl.learner.q.values[0:3] = array("h", [100, 0, 0])
    ctrl.learner.next_decision = 0
    ctrl.step()
    assert hal.last_drive == (0, 0)  # Eq. 3 is 0 at n = TR: halt, do not spin


def test_hrsf_rl_decides_on_state_change_and_every_decision_ticks_and_learns():
    hal = ScriptedHal()
    ctrl = HrsfRl(hal, params(decision_ticks=60, alpha_256=128))
    learner = ctrl.learner
    ctrl.step()
    assert learner.s == 0 and learner.next_decision == 60
    hal.tick = 10
    ctrl.step()
    assert learner.next_decision == 60  # no epoch: same state, not due
    hal.neighbor_dists = [30]  # f = 0.75 > 2/3: a new state -> an epoch
    hal.cluster = 2
    hal.coverage = 200
    ctrl.step()
    assert learner.s == 1 and learner.next_decision == 70
    r = reward_q10(2, 200, 8)
    first_action = learner.q.values  # the update landed on (state 0, the action taken there):
    # alpha = 128/256 towards r (gamma * max Q(s') is 0: the table was all zeros)
    assert [v for v in first_action[0:3] if v] == [(128 * r + 128) >> 8]
    hal.tick = 70
    ctrl.step()
    assert learner.next_decision == 130


def test_lrsf_rl_actions():
    hal = ScriptedHal()
    ctrl = LrsfRl(hal, params(learn=0))  # frozen: the scripted best action stays best
    hal.floor_values = [895] * 3  # Q4
    q = ctrl.learner.q
    for action, dest in ((0, 3), (1, 1), (2, 2), (3, 3), (4, 4)):
        q.values[0:8] = array("h", [0] * 8)
        q.values[action] = 100
        ctrl.learner.next_decision = 0
        ctrl.step()
        assert ctrl.nav.dest == dest and hal.last_led == LrsfRl.QUADRANT_LEDS[dest - 1]
    speed = ctrl.speed
    q.values[0:8] = array("h", [0, 0, 0, 0, 0, 100, 0, 0])
    for _ in range(10):
        ctrl.learner.next_decision = 0
        ctrl.step()
    assert speed < ctrl.speed == 90  # 1.5 V_MAX at most
    q.values[0:8] = array("h", [0, 0, 0, 0, 0, 0, 100, 0])
    for _ in range(20):
        ctrl.learner.next_decision = 0
        ctrl.step()
    assert ctrl.speed == 9  # 0.3 mm per tick at least
    q.values[0:8] = array("h", [0, 0, 0, 0, 0, 0, 0, 100])
    ctrl.learner.next_decision = 0
    ctrl.step()
    assert hal.last_drive == (0, 0) and hal.last_led == LED_YELLOW and ctrl.state == 2


def test_lrsf_rl_backs_off_without_deciding_then_decides():
    hal = ScriptedHal()
    ctrl = LrsfRl(hal, params())
    hal.floor_values = [384] * 3
    ctrl.step()
    due = ctrl.learner.next_decision
    hal.tick = 5
    hal.neighbor_dists = [80]
    ctrl.step()
    assert hal.last_drive[0] < 0 and hal.last_led == LED_CYAN and ctrl.state == 1
    assert ctrl.learner.next_decision == due
    hal.tick = 6
    hal.neighbor_dists = [146]
    ctrl.step()
    assert ctrl.learner.next_decision == 6 + 60  # the back-off's end is an epoch
    assert hal.last_led in (LED_RED, LED_GREEN, LED_PURPLE, LrsfRl.QUADRANT_LEDS[3])


def exact_coverage_q10(xy, r, tr) -> list[int]:
    i, j, d = close_pairs(xy, 2 * r)
    union = union_area_per_disc(xy, r, i, j, d).sum()
    return union / (tr * math.pi * r * r) * 1024


@pytest.mark.parametrize("spacing", [100.0, 130.0, 145.0])
def test_coverage_estimate_is_exact_for_a_ring_and_close_for_a_chain(spacing):
    r, n = 75, 8
    # A ring whose neighbours sit `spacing` apart (no three discs share a point).
    radius = spacing / (2 * math.sin(math.pi / n))
    ang = np.arange(n) * 2 * math.pi / n
    ring = np.stack([450 + radius * np.cos(ang), 450 + radius * np.sin(ang)], axis=1)
    dist = array("H", [int(spacing), int(spacing)])
    est = estimate_coverage_q10(n, dist, 2, r, n)
    assert abs(est - exact_coverage_q10(ring, r, n)) <= 6  # the lens table and mm rounding
    # A chain: the middle robot's estimate is within the ends' difference (one lens per chain).
    chain = np.stack([100 + spacing * np.arange(n), np.full(n, 450.0)], axis=1)
    exact = exact_coverage_q10(chain, r, n)
    lens_q10 = lens_frac(int(spacing), r) * 1024 // FRAC_ONE // n
    assert abs(est - exact) <= lens_q10 + 6
