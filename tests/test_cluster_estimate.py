"""firmware.cluster_estimate on a hand-wired radio (a chain of robots, links cut and lossy), and
the tracker-free hard-coded controllers (params tracker = 0) in the simulator."""

from __future__ import annotations

import random

import pytest

from firmware import CONTROLLERS
from firmware.cluster_estimate import MAX_ROBOTS, ClusterEstimate, popcount8
from firmware.params import Params
from hal.contract import MSG_MAX
from hal.errors import CapabilityError
from simhost.scenario import Scenario
from simhost.sim import Simulation


class Net:
    """Robots 0..n-1 whose links are the pairs in `links`; a message sent at tick t is read at t + 1."""

    def __init__(self, n, links, loss=0.0, seed=0):
        self.n = n
        self.links = set(links)
        self.loss = loss
        self.rng = random.Random(seed)
        self.inbox = [[] for _ in range(n)]
        self.outbox = []

    def near(self, a, b):
        return (min(a, b), max(a, b)) in self.links

    def tick(self, robots):
        for est in robots:
            est.hal.cur = None
            est.step()
        inbox = [[] for _ in range(self.n)]
        for src, msg in self.outbox:
            for dst in range(self.n):
                if dst != src and self.near(src, dst) and self.rng.random() >= self.loss:
                    inbox[dst].append((src, msg))
        self.inbox = inbox
        self.outbox = []


class NetHal:
    has_radio = True

    def __init__(self, net, me):
        self.net = net
        self.me = me
        self.cur = None

    def radio_id(self):
        return self.me

    def send(self, buf, n):
        assert n == 1 + (self.net.n + 7) // 8  # the epoch and a bitset of TR bits, no more
        self.net.outbox.append((self.me, bytes(buf[:n])))
        return 1

    def recv(self, buf):
        box = self.net.inbox[self.me]
        if not box:
            self.cur = None
            return 0
        self.cur, msg = box.pop(0)
        buf[: len(msg)] = msg
        return len(msg)

    def recv_from(self):
        return -1 if self.cur is None else self.cur


def chain(n, loss=0.0, seed=0, epoch_ticks=0):
    net = Net(n, [(i, i + 1) for i in range(n - 1)], loss, seed)
    params = Params()
    params.tr = n
    robots = [ClusterEstimate(NetHal(net, k), params, epoch_ticks) for k in range(n)]
    return net, robots


def test_popcount8():
    assert [popcount8(b) for b in (0, 1, 3, 0x80, 0xFF, 0xA5)] == [0, 1, 2, 1, 8, 4]


def test_size_propagates_along_a_chain_in_diameter_ticks():
    net, robots = chain(8)
    # end robots are 7 hops apart: my count at the end of tick t covers robots up to t - 1 hops away
    for t in range(1, 9):
        net.tick(robots)
        assert robots[0].n == min(8, t), t
        assert robots[3].n == min(8, 1 + min(3, t - 1) + min(4, t - 1)), t
    for _ in range(200):  # and it stays right across many epoch turn-overs
        net.tick(robots)
        assert [r.n for r in robots] == [8] * 8
    assert robots[0].turnovers >= 200 // robots[0].w


def test_a_robot_that_leaves_drops_out_within_two_epochs():
    net, robots = chain(8)
    for _ in range(100):
        net.tick(robots)
    net.links.discard((6, 7))  # robot 7 drives away
    w = robots[0].w
    gone = None
    for t in range(1, 3 * w + 10):
        net.tick(robots)
        if all(r.n == 7 for r in robots[:7]) and gone is None:
            gone = t
        if gone is not None:
            assert all(r.n == 7 for r in robots[:7]) and robots[7].n == 1
    assert gone is not None and w <= gone <= 2 * w + 8, gone


def test_two_halves_count_themselves_and_merge_again():
    net, robots = chain(8)
    for _ in range(100):
        net.tick(robots)
    net.links.discard((3, 4))
    for _ in range(3 * robots[0].w):
        net.tick(robots)
    assert [r.n for r in robots] == [4] * 8
    net.links.add((3, 4))
    for _ in range(8):
        net.tick(robots)
    assert [r.n for r in robots] == [8] * 8


def test_lost_messages_slow_it_but_never_overcount():
    net, robots = chain(8, loss=0.3, seed=5)
    counts = []
    for _ in range(600):
        net.tick(robots)
        counts += [r.n for r in robots]
    assert max(counts) == 8  # a bitset holds only robots that really sent: never more than 8
    late = counts[-8 * 400:]
    assert sum(c == 8 for c in late) / len(late) > 0.9  # and 30% loss still finds the whole chain


def test_far_apart_epochs_still_merge():
    # two clusters whose epochs differ by exactly 128 (mod 256): the lower sender id wins
    net, robots = chain(2)
    robots[0].epoch = 0
    robots[1].epoch = 128
    for _ in range(4):
        net.tick(robots)
    assert robots[0].epoch == robots[1].epoch and [r.n for r in robots] == [2, 2]


@pytest.mark.parametrize("tr, length", [(1, 2), (8, 2), (9, 3), (40, 6), (MAX_ROBOTS, MSG_MAX)])
def test_a_message_is_the_epoch_and_tr_bits(tr, length):
    net = Net(tr, [])
    params = Params()
    params.tr = tr
    est = ClusterEstimate(NetHal(net, tr - 1), params)
    est.step()
    (sender, msg), = net.outbox
    assert (sender, len(msg)) == (tr - 1, length)
    assert msg[-1] == 1 << ((tr - 1) & 7)  # my own bit, in the last byte


def test_a_message_of_another_length_is_not_counted():
    net, robots = chain(2)
    net.tick(robots)
    net.inbox[0].append((1, bytes([robots[0].epoch, 0xFF, 0xFF])))  # 3 bytes: not this swarm's (TR = 2)
    net.tick(robots)
    assert [r.n for r in robots] == [2, 2]


def test_boot_refuses_a_swarm_too_big_for_one_message():
    net = Net(1, [])
    params = Params()
    params.tr = MAX_ROBOTS + 1
    with pytest.raises(ValueError, match="at most 56 robots"):
        ClusterEstimate(NetHal(net, 0), params)


def test_boot_refuses_a_hal_without_radio():
    class NoRadio:
        has_radio = False

    with pytest.raises(CapabilityError, match="radio"):
        ClusterEstimate(NoRadio(), Params())


@pytest.mark.parametrize("name", ["hrsf-hardcoded", "lrsf-hardcoded"])
def test_the_tracker_free_variant_never_asks_the_tracker(name, monkeypatch):
    from simhost.simhal import SimHal

    def oracle(self):
        raise AssertionError("cluster_size() called with tracker = 0")

    monkeypatch.setattr(SimHal, "cluster_size", oracle)
    sc = Scenario(controller=name, ticks=300, seed=1, params=(("tracker", 0),))
    res = Simulation(sc).run(record_every=50)
    assert not res.summary().get("faults"), res.summary().get("faults")
    assert res.summary()["radio"]["delivered"] > 0


@pytest.mark.parametrize("name", ["hrsf-hardcoded", "lrsf-hardcoded"])
def test_the_tracker_variant_sends_nothing(name):
    sc = Scenario(controller=name, ticks=100, seed=1)
    assert Simulation(sc).run(record_every=50).summary().get("radio", {}).get("delivered", 0) == 0


def test_tracker_param_is_left_out_of_a_scenario_that_does_not_set_it():
    assert "tracker" not in Scenario().to_toml()
    assert "tracker = 0" in Scenario(params=(("tracker", 0),)).to_toml()
    assert CONTROLLERS["hrsf-hardcoded"] and Params().tracker == 1


@pytest.mark.parametrize("name", ["hrsf-hardcoded", "lrsf-hardcoded"])
def test_the_tracker_free_variant_counts_the_estimators_state(name):
    """nbytes() (lcn run --verbose, lcn export's RAM figure) includes the estimator's buffers."""
    with_tracker = Simulation(Scenario(controller=name, ticks=1, seed=1)).controllers[0]
    without = Simulation(Scenario(controller=name, ticks=1, seed=1, params=(("tracker", 0),))).controllers[0]
    assert without.est is not None and with_tracker.est is None
    assert without.nbytes() == with_tracker.nbytes() + without.est.nbytes()
