"""The HAL's messages in process (hal.contract's radio, simhost.radio, SimHal): who hears a message
and when, a full inbox, loss and latency, and the recording and CPython replay of a talking swarm."""

from __future__ import annotations

import math
from array import array

import numpy as np
import pytest

from hal.contract import INBOX_SIZE, MSG_MAX, OUTBOX_SIZE, Hal, require_radio
from hal.errors import CapabilityError
from hal.replay import EV_DRIVE, EV_RECV, EV_SEND, EV_TICK, VERSION, Recording, ReplayHal
from simhost.field import Field
from simhost.radio import Radio
from simhost.recording import check_stream, iter_events
from simhost.scenario import Scenario
from simhost.sensors import SensorModel
from simhost.sim import Simulation
from simhost.simhal import SimClock, SimHal
from tests.mpy.radio_chat import RadioChat

R_C = 75


def world(xy, radio=None, seed=0):
    """Robots at `xy` (mm) in a 900 x 900 arena: their frame, radio and HALs."""
    xy = np.array(xy, dtype=np.float64)
    n = len(xy)
    model = SensorModel(Field.uniform(900, 900, 0.5), 900, 900, 10, R_C, n)
    frame = model.frame(xy, np.zeros(n))
    radio = radio or Radio(n, seed)
    clock = SimClock()
    hals = [SimHal(k, clock, [0] * n, [0] * n, [0] * n, 90, 9000, seed, radio=radio) for k in range(n)]
    for h in hals:
        h.frame = frame
    return frame, radio, hals


def inbox(hal):
    """Every message in `hal`'s inbox: (sender, distance, bytes), oldest first."""
    buf = bytearray(MSG_MAX)
    out = []
    while True:
        n = hal.recv(buf)
        if not n:
            assert (hal.recv_from(), hal.recv_distance()) == (-1, -1)
            return out
        out.append((hal.recv_from(), hal.recv_distance(), bytes(buf[:n])))


def test_a_message_reaches_the_robots_in_range_at_the_next_tick_only():
    # 0 and 1 are 100.7 mm apart (< 2 r_c = 150), 2 is 160 mm from 1 and 260.1 from 0.
    frame, radio, hals = world([(100, 100), (200, 112), (360, 112)])
    assert hals[0].send(b"hello", 5) == 1
    radio.collect(frame, tick=0)
    assert [inbox(h) for h in hals] == [[], [], []]  # not before the next tick
    radio.deliver(1)
    assert inbox(hals[1]) == [(0, math.floor(math.hypot(100, 12)), b"hello")]
    assert inbox(hals[2]) == [] and inbox(hals[0]) == []  # out of range; never to itself
    assert inbox(hals[1]) == []  # taken once


def test_distance_is_what_sensor_e_reads_and_senders_come_in_id_order():
    frame, radio, hals = world([(300, 300), (400, 300), (300, 390), (250, 250)])
    for k in (3, 1, 2):
        hals[k].send(bytes([k]), 1)
    radio.collect(frame, 0)
    radio.deliver(1)
    got = inbox(hals[0])
    assert [s for s, _, _ in got] == [1, 2, 3]
    nb = array("H", bytes(8))
    n = hals[0].neighbors(nb)
    assert n == 3 and sorted(d for _, d, _ in got) == sorted(nb[:n].tolist())


def test_a_whole_swarm_hears_exactly_its_neighbours_of_the_send_tick():
    """Every robot sends every tick; each message arrives at t + 1 at exactly the robots within
    2 r_c at t, with the distance of tick t's positions."""
    heard: list[list[tuple[int, int, int, int]]] = []

    class Talker:
        def __init__(self, hal, params):
            self.hal, self.buf = hal, bytearray(MSG_MAX)
            heard.append([])
            self.log = heard[-1]

        def step(self):
            t = self.hal.ticks()
            self.hal.send(bytes([self.hal.radio_id(), t & 255]), 2)
            while self.hal.recv(self.buf):
                self.log.append((t, self.hal.recv_from(), self.hal.recv_distance(), self.buf[1]))
            self.hal.drive(40, 300)
            self.hal.led(0)

    sc = Scenario(robots=12, ticks=60, seed=3, arena_width_mm=450, arena_height_mm=450)
    sim = Simulation(sc, controller_cls=Talker)
    positions = []
    for _ in range(sc.ticks):
        positions.append(sim.world.xy.copy())
        sim.step()
    expect: list[set] = [set() for _ in range(sc.robots)]
    for t, xy in enumerate(positions[:-1]):
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        for a in range(sc.robots):
            for b in range(sc.robots):
                if a != b and d[a, b] < 2 * R_C:
                    expect[b].add((t + 1, a, math.floor(d[a, b]), t & 255))
    assert sum(map(len, expect)) > 200
    for k in range(sc.robots):
        assert sim.hals[k].recv_overflow() == 0  # (so nothing was dropped: every arrival is above)
        assert sorted(heard[k]) == sorted(expect[k]) and len(set(heard[k])) == len(heard[k])


def test_a_full_inbox_keeps_the_oldest_and_counts_the_rest():
    # Robot 0 in the middle of five senders, each sending OUTBOX_SIZE (2) messages: 10 arrivals.
    ring = [(300 + 60 * math.cos(a), 300 + 60 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 6)[:-1]]
    frame, radio, hals = world([(300, 300)] + ring)
    for k in range(1, 6):
        assert hals[k].send(bytes([k, 1]), 2) == 1
        assert hals[k].send(bytes([k, 2]), 2) == 1
        assert hals[k].send(bytes([k, 3]), 2) == 0  # beyond OUTBOX_SIZE: not sent
    assert OUTBOX_SIZE == 2 and INBOX_SIZE == 8
    radio.collect(frame, 0)
    radio.deliver(1)
    assert hals[0].recv_overflow() == 2
    # Another tick unread: every arrival is dropped, what the inbox holds stays.
    hals[5].send(b"late", 4)
    radio.collect(frame, 1)
    radio.deliver(2)
    assert hals[0].recv_overflow() == 3
    got = inbox(hals[0])
    assert [p for _, _, p in got] == [bytes([k, m]) for k in range(1, 5) for m in (1, 2)]
    assert radio.sent == 11 and radio.dropped == sum(h.recv_overflow() for h in hals)


def test_loss_is_seeded_and_binomial():
    def run(seed, loss=0.3, ticks=2000):
        frame, radio, hals = world([(100, 100), (150, 100)], Radio(2, seed, loss))
        got = []
        for t in range(ticks):
            hals[0].send(bytes([t & 255]), 1)
            hals[0].send(bytes([t & 255, 1]), 2)
            radio.collect(frame, t)
            radio.deliver(t + 1)
            got.append(len(inbox(hals[1])))
        return radio, got

    radio, got = run(5)
    trials = 2 * 2000
    mean, sd = trials * 0.7, math.sqrt(trials * 0.3 * 0.7)
    assert abs(sum(got) - mean) < 5 * sd  # 5 sd: a false failure once in millions of seeds
    assert radio.lost + radio.delivered == trials and radio.lost == trials - sum(got)
    assert run(5)[1] == got  # same seed, same deliveries
    assert run(6)[1] != got
    assert sum(run(5, loss=1.0, ticks=50)[1]) == 0


def test_latency_delays_delivery_by_whole_ticks():
    frame, radio, hals = world([(100, 100), (150, 100)], Radio(2, 0, latency_ticks=3))
    hals[0].send(b"x", 1)
    radio.collect(frame, 10)
    for t in (11, 12, 13):
        radio.deliver(t)
        assert inbox(hals[1]) == []
    radio.deliver(14)
    assert [p for _, _, p in inbox(hals[1])] == [b"x"]


def test_bad_calls_are_refused_and_a_radioless_hal_says_so():
    _, _, hals = world([(100, 100)])
    h = hals[0]
    for n in (0, MSG_MAX + 1, 2.0):
        with pytest.raises(ValueError, match="1..8"):
            h.send(bytearray(16), n)
    with pytest.raises(ValueError, match="holds only"):
        h.send(b"ab", 3)
    with pytest.raises(ValueError, match="bytearray"):
        h.recv(bytearray(4))
    assert h.radio_id() == 0 and h.recv_overflow() == 0 and (h.recv_from(), h.recv_distance()) == (-1, -1)
    bare = Hal()
    assert not bare.has_radio and h.has_radio
    with pytest.raises(CapabilityError, match="no radio"):
        bare.recv(bytearray(8))
    with pytest.raises(CapabilityError, match="radio-chat needs"):
        require_radio(bare, "radio-chat")


def test_a_run_without_messages_draws_nothing_and_reports_no_radio():
    sim = Simulation(Scenario(ticks=30, radio_loss=0.5))
    res = sim.run()
    assert "radio" not in res.summary()
    base = Simulation(Scenario(ticks=30)).run()
    assert res.trace_sha256 == base.trace_sha256


# -- recording and replay (CPython; tests/mpy replays the same under MicroPython) ----------------

CROWD = Scenario(robots=8, ticks=120, seed=4, arena_width_mm=260, arena_height_mm=260, radio_loss=0.1,
                 radio_latency_ticks=1)


def talking_recording(tmp_path, sc=CROWD):
    sim = Simulation(sc, controller_cls=RadioChat, record_io=True)
    res = sim.run(record_every=40)
    return sim, res, sim.save_recording(tmp_path / "chat.lcnr")


def replay(words):
    hal = ReplayHal(words)
    ctrl = RadioChat(hal, None)
    while hal.begin_tick() >= 0:
        ctrl.step()
    return hal, ctrl


def test_a_talking_swarm_replays_call_for_call(tmp_path):
    sim, res, path = talking_recording(tmp_path)
    radio = res.summary()["radio"]
    assert radio["delivered"] > 1000 and radio["lost"] > 0 and radio["dropped_inbox_full"] > 0
    with open(path, "rb") as f:
        rec = Recording(f)
        assert rec.version == VERSION == 2
        for k in range(rec.robots):
            check_stream(rec.stream(k), k, rec.ticks)  # lcn replay's check knows the message events
            hal, ctrl = replay(rec.stream(k))
            assert hal.done() and not hal.mismatch, (k, hal.mismatch_code, hal.mismatch_tick)
            live = sim.controllers[k]
            assert (ctrl.heard, ctrl.mix, ctrl.refused) == (live.heard, live.mix, live.refused)
            assert ctrl.refused == 24  # ticks 0, 5, ..., 115: the third send() of each refused


@pytest.mark.parametrize("code, expect", [(EV_RECV, EV_DRIVE), (EV_SEND, EV_SEND)])
def test_a_changed_message_diverges(tmp_path, code, expect):
    """A received byte changed steers drive() differently; a sent byte changed is a send() mismatch."""
    _, _, path = talking_recording(tmp_path)
    with open(path, "rb") as f:
        words = Recording(f).stream(2)
    tick = -1
    for p, c, values in iter_events(words):
        if c == EV_TICK:
            tick = values[0]
        elif c == code and tick >= 30 and values[0] > 0:
            words[p + 1 + values[0] + (2 if c == EV_RECV else 0)] ^= 1  # the message's last byte
            break
    hal, _ = replay(words)
    assert hal.mismatch == 1 and hal.mismatch_code == expect and hal.mismatch_tick == tick


def test_version_1_recordings_are_still_read_and_a_future_one_is_refused(tmp_path):
    path = tmp_path / "v.lcnr"
    sim = Simulation(Scenario(ticks=5), record_io=True)
    sim.run()
    sim.save_recording(path)
    data = bytearray(path.read_bytes())
    data[4:8] = (1).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with open(path, "rb") as f:
        assert Recording(f).version == 1
    data[4:8] = (3).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with open(path, "rb") as f, pytest.raises(ValueError, match="unsupported recording version 3"):
        Recording(f)
