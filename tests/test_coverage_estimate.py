"""firmware.coverage_estimate against the exact union (a ring, a chain, random clusters) on a
hand-wired radio of fixed discs, and the tracker-free learners (params tracker = 0) in the simulator."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from firmware.cluster_estimate import MAX_ROBOTS, ClusterEstimate
from firmware.coverage_estimate import EVERY, UNKNOWN, CoverageEstimate
from firmware.overlap import Overlap
from firmware.params import Params
from firmware.reward import estimate_coverage_q10
from hal.contract import MSG_MAX
from simhost.metrics import union_area_per_disc
from simhost.qtfile import BLOB_OK, decode_blob
from simhost.scenario import Scenario
from simhost.sim import Simulation
from simhost.spatial import close_pairs
from tests.test_cluster_estimate import NetHal
from tools.coverage_table import table_blob

R = 75


class Discs:
    """Robots at fixed centres; a message reaches the robots closer than 2 r_c at t + 1."""

    def __init__(self, xy, loss=0.0, seed=0):
        self.xy = np.asarray(xy, dtype=float)
        self.n = len(self.xy)
        self.loss = loss
        self.rng = random.Random(seed)
        d = np.hypot(*(self.xy[:, None, :] - self.xy[None, :, :]).transpose(2, 0, 1))
        self.d = d
        self.inbox = [[] for _ in range(self.n)]
        self.outbox = []
        params = Params()
        params.tr = self.n
        params.r_c_mm = R
        self.robots = []
        for k in range(self.n):
            hal = DiscHal(self, k)
            ov = Overlap(hal, params)
            est = ClusterEstimate(hal, params, payload=CoverageEstimate(hal, params, ov))
            self.robots.append((ov, est))

    def near(self, a):
        return [b for b in np.argsort(self.d[a], kind="stable") if b != a and self.d[a, b] < 2 * R]

    def tick(self):
        for ov, est in self.robots:
            ov.read()
            est.step()
        inbox = [[] for _ in range(self.n)]
        for src, msg in self.outbox:
            for dst in self.near(src):
                if self.rng.random() >= self.loss:
                    inbox[dst].append((src, msg))
        self.inbox = inbox
        self.outbox = []

    def run(self, ticks):
        for _ in range(ticks):
            self.tick()
        return [est.payload.coverage_q10(est.cur, est.prev) for _, est in self.robots]

    def exact_q10(self):
        i, j, d = close_pairs(self.xy, 2 * R)
        return union_area_per_disc(self.xy, R, i, j, d).sum() / (self.n * math.pi * R * R) * 1024

    def pairwise_q10(self):
        """The sum of the shares the robots send (inclusion-exclusion to the pairs), in floats from
        the whole mm sensor E reads."""
        x = np.minimum(np.floor(self.d) / (2 * R), 1)
        f = np.where(self.d < 2 * R, 2 / math.pi * (np.arccos(x) - x * np.sqrt(1 - x * x)), 0)
        np.fill_diagonal(f, 0)
        return np.maximum(0, 1 - f.sum(axis=1) / 2).sum() / self.n * 1024


class DiscHal(NetHal):
    """test_cluster_estimate's radio, with sensor E read from the discs and a learner's message."""

    def neighbors(self, buf):
        near = self.net.near(self.me)[: len(buf)]
        for m, b in enumerate(near):
            buf[m] = int(self.net.d[self.me, b])  # floored whole mm, as sensor E
        return len(near)

    def send(self, buf, n):
        assert n <= MSG_MAX
        self.net.outbox.append((self.me, bytes(buf[:n])))
        return 1


def ring(n, spacing):
    radius = spacing / (2 * math.sin(math.pi / n))
    a = np.arange(n) * 2 * math.pi / n
    return np.stack([450 + radius * np.cos(a), 450 + radius * np.sin(a)], axis=1)


def chain(n, spacing):
    return np.stack([100 + spacing * np.arange(n), np.full(n, 450.0)], axis=1)


def random_cluster(n, lo, hi, seed):
    """n discs grown one at a time lo..hi mm from a random earlier one, none closer than lo to any."""
    rng = random.Random(seed)
    xy = [(450.0, 450.0)]
    while len(xy) < n:
        px, py = rng.choice(xy)
        a, d = rng.uniform(0, 2 * math.pi), rng.uniform(lo, hi)
        p = (px + d * math.cos(a), py + d * math.sin(a))
        if all(math.hypot(p[0] - x, p[1] - y) >= lo for x, y in xy):
            xy.append(p)
    return np.array(xy)


# Rounding: each share byte is within 1/510 of a disc (0.25 Q10 over 8 robots each), the lens
# table and sensor E's whole mm add about as much, and Q10 is floored: 4 Q10 is a few of each.
TOL = 4


@pytest.mark.parametrize("spacing", [100.0, 130.0, 145.0])
def test_every_robot_of_a_ring_gets_the_exact_union(spacing):
    net = Discs(ring(8, spacing))
    est = net.run(60)
    exact = net.exact_q10()
    assert all(abs(e - exact) <= TOL for e in est), (est, exact)


def test_a_chain_gets_the_exact_union_where_the_local_estimate_misses_by_a_lens():
    net = Discs(chain(8, 100.0))
    est = net.run(80)
    exact = net.exact_q10()
    assert all(abs(e - exact) <= TOL for e in est), (est, exact)
    # n times my own share, at an end (one lens) and in the middle (two): both far off.
    local = [estimate_coverage_q10(8, ov.dist, ov.n, R, 8) for ov, _ in net.robots]
    assert local[0] - exact > 60 and exact - local[3] > 20, (local, exact)


@pytest.mark.parametrize("seed", range(4))
def test_a_random_good_cluster_gets_the_exact_union(seed):
    # discs at least 1.869 r_c apart (overlaps <= 2%) never share a point three at a time
    net = Discs(random_cluster(8, 141, 149, seed))
    est = net.run(100)
    assert all(e == est[0] for e in est)  # one union, one number at every member
    assert abs(est[0] - net.exact_q10()) <= TOL, (est[0], net.exact_q10())


@pytest.mark.parametrize("seed", range(4))
def test_a_bunched_random_cluster_is_low_by_its_triple_overlaps_only(seed):
    net = Discs(random_cluster(8, 40, 120, seed))
    est = net.run(100)
    exact = net.exact_q10()
    assert all(e == est[0] for e in est)
    assert abs(est[0] - net.pairwise_q10()) <= TOL  # what the shares say, summed
    assert est[0] <= exact + TOL  # inclusion-exclusion to the pairs never exceeds the union


def test_shares_spread_one_hop_a_tick_then_one_relay_per_hop():
    net = Discs(chain(8, 140.0))
    end = net.robots[0][1].payload
    for t in range(1, 8):
        net.tick()
        known = sum(a < UNKNOWN for a in end.age)
        assert known <= t  # the far end is 7 hops away: never faster than one hop a tick
    # each robot relays one of its n - 1 members a payload (every EVERY ticks): EVERY (1 + 6 * 7)
    # ticks at the worst
    for _ in range(EVERY * (1 + 6 * 7) - 7):
        net.tick()
    assert all(a < UNKNOWN for a in end.age), list(end.age)


def test_every_other_message_carries_the_payload_and_both_lengths_count_as_members():
    net = Discs(chain(3, 140.0))
    ov, est = net.robots[1]
    lengths = []
    for _ in range(4 * EVERY):
        net.tick()
        lengths += [len(m) for src, m in net.inbox[0]]  # robot 0 hears robot 1 only
    assert EVERY > 1 and est.msg_len == 6 and est.base_len == 2
    assert lengths == ([6] + [2] * (EVERY - 1)) * 4  # the first message carries one
    # membership comes from both lengths: the ends count each other through the middle at once
    assert [e.n for _, e in net.robots] == [3, 3, 3]

@pytest.mark.parametrize("length, counted", [(2, True), (6, True), (4, False), (3, False)])
def test_a_learner_counts_members_from_both_its_lengths_only(length, counted):
    net = Discs(chain(3, 140.0))  # robot 0 hears robot 1 only
    ov, est = net.robots[0]
    msg = bytes([est.epoch, 0b111, 128, 2, 128, 1])[:length]  # robot 1 says: all three of us
    net.inbox[0] = [(1, msg)]
    ov.read()
    assert est.step() == (3 if counted else 1), msg


def test_thirty_percent_loss_slows_it_but_it_gets_there():
    net = Discs(ring(8, 130.0), loss=0.3, seed=4)
    est = net.run(200)
    assert all(abs(e - net.exact_q10()) <= TOL for e in est), est


def test_a_relayed_entry_for_no_robot_or_a_stale_one_is_ignored():
    net = Discs(chain(2, 140.0))
    net.run(5)
    ov, est = net.robots[0]
    cov = est.payload
    before = bytes(cov.val), bytes(cov.age)
    o = cov.off
    for entry in ((9, 7, 0), (0, 7, 0), (1, 7, UNKNOWN)):  # no robot 9; myself; older than all
        msg = bytearray(est.msg_len)
        msg[0] = est.epoch
        msg[o] = cov.val[1]
        msg[o + 1: o + 4] = bytes(entry)
        cov.heard(msg, 1)
    assert cov.val[1] == before[0][1] and cov.val[0] == before[0][0]


@pytest.mark.parametrize("tr", range(1, MAX_ROBOTS + 1))
def test_a_learners_message_fits_one_can_payload_at_every_tr(tr):
    params = Params()
    params.tr = tr
    net = Discs(np.zeros((0, 2)))
    hal = DiscHal(net, 0)
    ov = Overlap(hal, params)
    cov = CoverageEstimate(hal, params, ov)
    est = ClusterEstimate(hal, params, payload=cov)
    assert est.msg_len <= MSG_MAX
    want = 4 if tr <= 24 else (1 if tr <= 48 else 0)  # share + one relay; share only; nothing
    assert cov.size == want and est.msg_len == 1 + (tr + 7) // 8 + want


def test_boot_refuses_a_radio_id_outside_the_table():
    params = Params()
    params.tr = 2
    hal = DiscHal(Discs(np.zeros((0, 2))), 2)
    with pytest.raises(ValueError, match="radio ids below TR"):
        CoverageEstimate(hal, params, Overlap(hal, params))


# ---- the learners in the simulator ----

LEARNERS = ["hrsf-rl", "lrsf-rl"]


def blob(name):
    return table_blob(name)  # the committed table, trained with the tracker


@pytest.mark.parametrize("name", LEARNERS)
def test_the_tracker_free_learner_never_asks_the_tracker(name, monkeypatch):
    from simhost.simhal import SimHal

    def oracle(self):
        raise AssertionError("the tracker was asked with tracker = 0")

    monkeypatch.setattr(SimHal, "cluster_size", oracle)
    monkeypatch.setattr(SimHal, "cluster_coverage", oracle)
    sc = Scenario(controller=name, ticks=300, seed=1, params=(("tracker", 0),))
    sim = Simulation(sc, stores=blob(name))
    s = sim.run(record_every=50).summary()
    assert not s.get("faults"), s.get("faults")
    assert s["radio"]["delivered"] > 0
    assert all(c.learner.a >= 0 for c in sim.controllers)  # every robot decided, with a reward
    assert any(c.est.payload.coverage_q10(c.est.cur, c.est.prev) > 1024 // 8 for c in sim.controllers)


@pytest.mark.parametrize("name", LEARNERS)
def test_a_table_trained_with_the_tracker_boots_the_tracker_free_learner(name):
    sc = Scenario(controller=name, ticks=1, seed=0, frozen=True, params=(("tracker", 0),))
    c = Simulation(sc, stores=blob(name)).controllers[0]
    table = decode_blob(blob(name), name)
    assert c.learner.load_error == BLOB_OK and tuple(c.learner.q.values) == tuple(table.values)


@pytest.mark.parametrize("name", LEARNERS)
def test_the_learners_reward_takes_the_coverage_from_messages(name):
    sc = Scenario(controller=name, ticks=200, seed=2, params=(("tracker", 0),))
    sim = Simulation(sc, stores=blob(name))
    sim.run(record_every=50)
    for c in sim.controllers:
        est = c.est
        assert c.learner.coverage(est.n, c.overlap) == est.payload.coverage_q10(est.cur, est.prev)
    # coverage_estimate = 1 still means the local estimate, with n from messages
    sc = Scenario(controller=name, ticks=200, seed=2, params=(("tracker", 0), ("coverage_estimate", 1)))
    sim = Simulation(sc, stores=blob(name))
    sim.run(record_every=50)
    c = sim.controllers[0]
    ov = c.overlap
    assert c.learner.coverage(c.est.n, ov) == estimate_coverage_q10(c.est.n, ov.dist, ov.n, ov.r_c, 8)


@pytest.mark.parametrize("name", LEARNERS)
def test_the_tracker_free_learner_counts_the_estimators_state(name):
    with_tracker = Simulation(Scenario(controller=name, ticks=1, seed=1)).controllers[0]
    without = Simulation(Scenario(controller=name, ticks=1, seed=1, params=(("tracker", 0),))).controllers[0]
    assert with_tracker.est is None and without.est is not None
    assert without.nbytes() == with_tracker.nbytes() + without.est.nbytes()
    assert without.est.nbytes() >= without.est.payload.nbytes() + 2 * without.est.set_bytes + 2 * MSG_MAX


@pytest.mark.parametrize("name", ["hrsf-hardcoded", "lrsf-hardcoded"])
def test_the_hard_coded_messages_carry_no_payload(name):
    c = Simulation(Scenario(controller=name, ticks=1, seed=1, params=(("tracker", 0),))).controllers[0]
    assert c.est.payload is None and c.est.msg_len == 2  # the epoch and 8 bits, as before


def test_the_coverage_table_runs_and_refuses_bad_options(capsys):
    from tools import coverage_table

    assert coverage_table.main(["--seeds", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
    assert coverage_table.main(["--seeds", "1", "--ticks", "20", "--part", "errors"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ") and "rl |" in ln]
    assert len(rows) == 6 and all("| 160 |" in r for r in rows)  # 8 robots x 20 ticks each
