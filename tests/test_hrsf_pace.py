"""hrsf-pace (firmware/hrsf_pace.py): its states, reward, cluster-wide exploration and reflex with a
scripted HAL, and its trained table against the zero table on held-out seeds."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware.hrsf_pace import HrsfPace, explore_hash, pace_reward, size_state
from hal.palette import LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW
from simhost.qtfile import encode_blob
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tests.scripted import ScriptedHal, scripted_params as params

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "tables" / "hrsf-pace" / "hrsf-pace.qt"
PACE, FULL, HOLD = range(3)




def policy_blob(actions: list[int]) -> bytes:
    """A table whose greedy action in state s is actions[s], stale or not (1.0 there, 0 elsewhere)."""
    values = []
    for a in actions + actions:
        values += [1024 if k == a else 0 for k in range(3)]
    return encode_blob("hrsf-pace", 12, 3, values)


@pytest.mark.parametrize("tr, sizes", [
    (8, {1: 0, 2: 1, 3: 2, 4: 2, 5: 3, 6: 3, 7: 4, 8: 5}),
    (32, {1: 0, 2: 1, 8: 1, 9: 2, 16: 2, 17: 3, 24: 3, 25: 4, 31: 4, 32: 5}),
])
def test_states_are_cluster_size_buckets_that_scale_with_the_swarm(tr, sizes):
    assert {n: size_state(n, tr) for n in sizes} == sizes


def test_reward_is_eq2s_size_term_per_epoch_and_charges_holding_and_a_back_off():
    assert pace_reward(60, 60, 1, 8, 0, 0) == -896  # alone for one epoch: 1/8 - 1
    assert pace_reward(30, 60, 4, 8, 0, 0) == -256  # half an epoch at half the swarm
    assert pace_reward(30, 60, 4, 8, 0, 1) == -256 - 128  # ... holding still: 1/4 per epoch more
    assert pace_reward(60, 60, 8, 8, 0, 1) == 0  # whole: time and holding are free
    assert pace_reward(60, 60, 8, 8, 1, 0) == -256  # ... but bunching is not
    assert pace_reward(6000, 60, 1, 8, 1, 0) == -4 * 896 - 256  # a long back-off: capped at 4 epochs


def test_explore_hash_is_16_bits_and_differs_between_clusters():
    hs = {explore_hash(t, n, c) for t in range(0, 6000, 60) for n in (1, 4) for c in (128, 500)}
    assert all(0 <= h < 65536 for h in hs)
    assert len(hs) > 350  # 400 inputs: nearly all distinct
    assert explore_hash(600, 3, 300) == explore_hash(600, 3, 300)


def boot(blob: bytes = b"", **kw) -> tuple[ScriptedHal, HrsfPace]:
    hal = ScriptedHal()
    hal.store = bytearray(blob)
    hal.floor_values = [400, 300, 500]  # on the contour, the light on the right: keep it
    return hal, HrsfPace(hal, params(**kw))


@pytest.mark.parametrize("cluster, want_v, led", [(1, 60, LED_PURPLE), (2, 45, LED_RED), (4, 30, LED_RED),
                                                 (5, 0, LED_YELLOW), (8, 0, LED_RED)])
def test_each_action_drives_its_speed(cluster, want_v, led):
    hal, c = boot(policy_blob([FULL, PACE, PACE, HOLD, HOLD, PACE]), learn=0, greedy=1)
    assert c.learner.load_error == 0
    hal.cluster = cluster
    c.step()
    assert hal.last_drive[0] == want_v and hal.leds[-1] == led


def test_an_overlap_over_2_percent_backs_off_and_decides_after():
    hal, c = boot(policy_blob([FULL] * 6), learn=0, greedy=1)
    c.step()
    assert c.state == FULL
    hal.neighbor_dists = [100]  # well inside 2%
    hal.tick = 1
    c.step()
    assert hal.last_drive[0] < 0 and hal.leds[-1] == LED_GREEN and c.state == 3
    hal.neighbor_dists = [145]
    hal.tick = 2
    c.step()
    assert c.state == FULL and c.backoff.active == 0  # decided, and the back-off is over


def test_members_of_one_cluster_explore_alike_and_the_table_does_not_explore_on_its_own():
    robots = []
    for seed in range(8):
        hal, c = boot(eps16=65535)  # always explore
        hal.rand_default = 1000 + 7919 * seed  # each robot its own draws
        hal.cluster, hal.coverage = 4, 500
        robots.append((hal, c))
        assert c.learner.q.eps16 == 0
    for t in (0, 60, 120, 180):
        acts = set()
        for hal, c in robots:
            hal.tick = t
            c.step()
            acts.add(c.state)
        assert len(acts) == 1  # the same exploring action in every member
    hal, c = boot(eps16=65535, learn=0, greedy=1)
    assert c.eps16 == 0  # a frozen greedy robot never explores


def test_a_cluster_whose_size_stays_put_turns_stale():
    hal, c = boot(policy_blob([HOLD] * 6), learn=0, greedy=1)
    hal.cluster = 2
    c.step()
    assert c.learner.s == 1
    hal.tick = 1199
    c.step()
    assert c.learner.s == 1
    hal.tick = 1200
    c.step()
    assert c.learner.s == 7 and HrsfPace.RL_STATES[7] == "n<=TR/4+"  # stale
    hal.tick, hal.cluster = 1201, 3  # a join: fresh again
    c.step()
    assert c.learner.s == 2


def test_the_discount_follows_the_epochs_length():
    hal, c = boot(eps16=0)
    c.step()  # first decision at tick 0: the next is due at 60
    hal.tick, hal.cluster = 30, 2  # a join half-way: gamma for half an epoch
    c.step()
    assert c.learner.q.gamma == 256 - (256 - 230) // 2


def run(seeds, store: bytes) -> list:
    out = []
    for s in seeds:
        sc = Scenario().with_overrides(controller="hrsf-pace", seed=s, ticks=10_000, frozen=True, greedy=True)
        out.append(Simulation(sc, stores=store).run(record_every=50).summary()["time_to_stable_cluster"])
    return out


@pytest.mark.slow
def test_the_trained_table_forms_one_cluster_where_the_zero_table_does_not():
    seeds = range(230, 233)  # validation seeds: not training (>= 1000), selection (200-219) nor test seeds
    trained = run(seeds, TABLE.read_bytes())
    zero = run(seeds, b"")
    assert all(t is not None for t in trained), trained
    assert sum(t is not None for t in zero) < sum(t is not None for t in trained), zero
