"""Radio messages over the links: a talking swarm (tests/mpy/radio_chat.py) gives the in-process
trajectory over the virtual CAN bus (messages read off the bus and named by MSG_DELIVER, or relayed
as MSG_FROM + MSG_RX where they do not fit one) and over a pty pair (relayed), with loss and
latency too; the radio's frames are counted apart in the link summary against the bus budget; a
malformed radio frame is dropped and counted; the tracker-free controllers meet the budget."""

from __future__ import annotations

import pytest

import firmware
from hal import wire
from hal.contract import INBOX_SIZE, MSG_MAX
from hal.link import EV_BAD, EV_NONE, LinkHal
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tests.mpy.radio_chat import RadioChat
from tests.test_hil import run_plant
from tests.test_serial import run_over_pty

pytestmark = pytest.mark.hil


class Chat(RadioChat):
    FIELD = "cone"
    STATE_NAMES = ()


@pytest.fixture
def chat(monkeypatch):
    """radio-chat as a controller name, for the plant's nodes (they build controllers by name)."""
    monkeypatch.setitem(firmware.CONTROLLERS, Chat.NAME, Chat)


def crowd(**kw):
    """Eight robots close enough that each hears most others: full inboxes, overflow."""
    base = dict(controller=Chat.NAME, robots=8, ticks=60, seed=4, arena_width_mm=260, arena_height_mm=260)
    base.update(kw)
    return Scenario(**base)


def in_process(sc, stores=None):
    sim = Simulation(sc, stores=stores)
    return sim, sim.run(record_every=50)  # as tests.test_hil.run_plant records


@pytest.mark.parametrize("radio", [{}, pytest.param({"radio_loss": 0.1}, id="loss0.1"),
                                   pytest.param({"radio_loss": 0.1, "radio_latency_ticks": 1}, id="loss0.1-latency1")])
def test_virtual_bus_carries_the_messages_with_the_in_process_trace(chat, radio):
    sc = crowd(**radio)
    sim, expected = in_process(sc)
    plant, got = run_plant(sc)
    assert got.trace_sha256 == expected.trace_sha256
    assert (got.led == expected.led).all() and (got.state == expected.state).all()
    link = plant.link_summary(got.wall_s)
    assert link["malformed_frames"] == 0 and link["missed_deadlines"] == 0
    r = link["radio"]
    sent, delivered = sim.radio.sent, sim.radio.delivered + sim.radio.dropped
    assert r["messages_sent"] == sent and r["deliveries"] == delivered
    msgs = link["bus"]["messages"]
    assert msgs["MSG_TX"]["frames"] == sent
    # every delivery named in a MSG_DELIVER or relayed as a MSG_FROM + MSG_RX pair, but those of the
    # run's last sense (no tick follows); with latency they are all relayed; the crowd's receivers
    # hear more than a MSG_DELIVER holds (7) in some ticks, fewer in others: both paths
    last = sum(len(b[0]) for b in plant._due)
    direct, relayed = r["deliveries_direct"], r["deliveries_relayed"]
    assert direct + relayed == delivered - last
    assert msgs["MSG_FROM"]["frames"] == msgs["MSG_RX"]["frames"] == relayed > 0
    delivers = msgs.get("MSG_DELIVER", {"frames": 0})["frames"]
    if sc.radio_latency_ticks:
        assert direct == delivers == 0 and r["path"].startswith("relayed")
    else:
        assert direct > delivers > 0 and r["path"].startswith("off the bus")
    assert r["frames"] == sent + 2 * relayed + delivers and 0 < r["added_load"] and r["budget"] == 0.25
    assert r["bits"] + r["other_bits"] == link["bus"]["bits"]
    # each node's controller heard, folded and was refused what the in-process one was; their
    # inboxes overflowed (the simulator's count also has the last batch, which no step reads)
    nodes = plant.local.nodes
    for k, live in enumerate(sim.controllers):
        ctrl = nodes[k + 1].controller
        assert (ctrl.heard, ctrl.mix, ctrl.refused) == (live.heard, live.mix, live.refused), k
    assert 0 < link["node_side"]["inbox_overflow"] <= sum(sim.radio.overflow)
    # a TRACK_DELIVER (a receiver of 1..2 messages) is counted as a radio frame by the node, not by
    # the plant: it stands in for a TRACK, which the other traffic keeps
    assert link["node_side"]["radio_frames"] == 2 * relayed + delivers + r["track_delivers"]
    if sc.radio_latency_ticks:
        assert r["track_delivers"] == 0
    elif sc.radio_loss:
        assert r["track_delivers"] > 0  # (without loss the crowd's receivers all hear 3 or more)
    assert msgs.get("TRACK_DELIVER", {"frames": 0})["frames"] == r["track_delivers"]
    if radio:
        assert sim.radio.lost > 0


def test_pty_pair_carries_the_messages_with_the_in_process_trace(chat):
    sc = crowd(radio_loss=0.1, radio_latency_ticks=1, ticks=40)
    _, expected = in_process(sc)
    rig, got = run_over_pty(sc, deadline_s=10.0)
    assert got.trace_sha256 == expected.trace_sha256
    link = rig.plant.link_summary(got.wall_s)
    assert link["malformed_frames"] == 0 and link["radio"]["frames"] > 0
    last = sum(len(b[0]) for b in rig.plant._due)
    assert link["bus"]["messages"]["MSG_RX"]["frames"] == link["radio"]["deliveries"] - last
    assert "MSG_DELIVER" not in link["bus"]["messages"]  # a serial line is point to point: relayed


def test_pty_pair_relays_at_latency_0_too(chat):
    sc = crowd(ticks=20)
    _, expected = in_process(sc)
    rig, got = run_over_pty(sc, deadline_s=10.0)
    assert got.trace_sha256 == expected.trace_sha256
    r = rig.plant.link_summary(got.wall_s)["radio"]
    assert r["deliveries_relayed"] > 0 and r["deliveries_direct"] == 0


def test_a_silent_swarm_sends_no_radio_frame():
    sc = Scenario(robots=4, ticks=20)
    plant, got = run_plant(sc)
    assert got.trace_sha256 == Simulation(sc).run(record_every=50).trace_sha256
    r = plant.link_summary(got.wall_s)["radio"]
    assert r["frames"] == r["bits"] == r["added_load"] == 0


def test_link_hal_inbox_orders_overflows_and_refuses_a_message_without_its_sender():
    hal = LinkHal(3)
    assert hal.has_radio and hal.radio_id() == 2
    frm, rx = wire.can_id(wire.MSG_FROM, 3), wire.can_id(wire.MSG_RX, 3)
    for k in range(INBOX_SIZE + 2):
        assert hal.feed(frm, bytes([k, 10 + k, 0]), 3) == EV_NONE
        assert hal.feed(rx, bytes([k] * (1 + k % MSG_MAX)), 1 + k % MSG_MAX) == EV_NONE
    assert hal.recv_overflow() == 2
    # a MSG_RX with no MSG_FROM before it: one malformed frame, not a message
    assert hal.feed(rx, b"\x01", 1) == EV_BAD and hal.bad_frames == 1 and hal.last_error == wire.ERR_MUX
    assert hal.feed(rx, b"", 0) == EV_BAD and hal.last_error == wire.ERR_LENGTH  # a message of no bytes
    buf = bytearray(MSG_MAX)
    for k in range(INBOX_SIZE):
        n = hal.recv(buf)
        assert (n, hal.recv_from(), hal.recv_distance(), bytes(buf[:n])) == (1 + k % 8, k, 10 + k, bytes([k] * n))
    assert hal.recv(buf) == 0 and (hal.recv_from(), hal.recv_distance()) == (-1, -1)
    # another node's deliveries are not ours
    assert hal.feed(wire.can_id(wire.MSG_FROM, 4), bytes(3), 3) == EV_NONE
    assert hal.feed(wire.can_id(wire.MSG_RX, 4), b"\x07", 1) == EV_NONE and hal.recv(buf) == 0
    # the outbox: OUTBOX_SIZE messages a step, a wrong length is a firmware bug
    assert hal.send(b"abc", 3) == 1 and hal.send(b"de", 2) == 1 and hal.send(b"f", 1) == 0
    assert hal.outbox_frame(0, buf) == 3 and bytes(buf[:3]) == b"abc"
    with pytest.raises(ValueError):
        hal.send(buf, 9)
    with pytest.raises(ValueError):
        hal.recv(bytearray(4))


def test_plant_drops_a_malformed_radio_frame_in_one_line(caplog):
    from tests.test_hil import virtual_pair
    from simhost.plant import BusPlant
    sc = Scenario(robots=2, ticks=3)
    a, b = virtual_pair()
    plant = BusPlant(sc, a, local_transport=b)
    try:
        with caplog.at_level("WARNING", logger="lcn.plant"):
            plant._received((wire.can_id(wire.MSG_TX, 1), b""))  # a message of no bytes
            plant._received((wire.MSG_TX, b"\x01"))  # from node 0
        assert plant.malformed == 2 and plant.nodes[0].malformed == 1
        lines = [r.getMessage() for r in caplog.records]
        assert len(lines) == 2 and "0x401 [0 bytes]" in lines[0] and "wrong length" in lines[0]
        assert "0x400" in lines[1] and "unknown id" in lines[1]
        assert plant._msgs[0] == []  # nothing queued for the radio
    finally:
        plant.close()


def test_the_link_line_says_the_radio_share(chat):
    from tools.run import link_line
    plant, got = run_plant(crowd(ticks=10))
    line = link_line(plant.link_summary(got.wall_s))
    r = plant.link_summary(got.wall_s)["radio"]
    assert (f"radio frames {r['frames']:,} ({r['messages_sent']:,} messages sent, read off the bus) = "
            f"+{100 * r['added_load']:.1f}% on the other frames' bits (") in line
    verdict = "within" if r["added_load"] <= 0.25 else "OVER"
    assert f"({verdict} the 25% budget)" in line
    silent, res = run_plant(Scenario(robots=2, ticks=5))
    assert "radio" not in link_line(silent.link_summary(res.wall_s))


class TalkingHrsf(firmware.CONTROLLERS["hrsf-hardcoded"]):
    """hrsf-hardcoded that also sends one 8-byte message a tick and empties its inbox: the bus budget."""

    NAME = "talking-hrsf"

    def __init__(self, hal, params):
        super().__init__(hal, params)
        self.tx = bytearray(MSG_MAX)
        self.rx = bytearray(MSG_MAX)

    def step(self):
        super().step()
        hal = self.hal
        while hal.recv(self.rx):
            pass
        self.tx[0] = hal.ticks() & 255
        hal.send(self.tx, MSG_MAX)


@pytest.mark.slow
def test_bus_budget_of_one_message_a_robot_a_tick(monkeypatch, capsys):
    """The README's bus budget: `pytest tests/test_hil_radio.py -k budget -s` prints it."""
    from tests.test_hil import scenario
    monkeypatch.setitem(firmware.CONTROLLERS, TalkingHrsf.NAME, TalkingHrsf)
    sc = scenario(TalkingHrsf.NAME, 0, ticks=400)
    plant, got = run_plant(sc)
    assert got.trace_sha256 == Simulation(sc).run(record_every=50).trace_sha256
    link = plant.link_summary(got.wall_s)
    r, per = link["radio"], link["bus"]["messages"]
    tx = per["MSG_TX"]["bits"] / r["other_bits"]
    with capsys.disabled():
        print(f"\n{sc.robots} robots, {sc.ticks} ticks: other traffic {r['other_bits'] / sc.robots / sc.ticks:.0f} bits a "
              f"robot a tick; MSG_TX +{100 * tx:.1f}%, all radio frames +{100 * r['added_load']:.1f}% "
              f"({r['deliveries'] / r['messages_sent']:.2f} receivers a message); bus load {100 * link['bus']['load']:.1f}%")
    assert per["MSG_TX"]["frames"] == r["messages_sent"] == sc.robots * sc.ticks
    assert 0.2 < tx < 0.25 and r["added_load"] > tx  # the relayed deliveries come on top


def test_a_short_radio_frame_decodes_with_the_dbc():
    import cantools
    from tools.gen_dbc import OUTPUT
    db = cantools.database.load_file(str(OUTPUT), frame_id_mask=0x780)
    got = db.get_message_by_frame_id(wire.can_id(wire.MSG_TX, 3)).decode(b"\x01\x02\x03", allow_truncated=True)
    assert got == {"d0": 1, "d1": 2, "d2": 3}
    frm = db.get_message_by_frame_id(wire.can_id(wire.MSG_FROM, 3)).decode(bytes([5, 0x2C, 0x01]))
    assert frm == {"sender": 5, "dist": 300}
    dl = db.get_message_by_frame_id(wire.can_id(wire.MSG_DELIVER, 3)).decode(bytes([0b101, 4, 1, 0x81]),
                                                                              allow_truncated=True)
    assert dl == {"mask": 5, "who0": 4, "who1": 1, "who2": 0x81}


# -- messages read off the bus: MSG_DELIVER ------------------------------------------------------

def _frame(msg, values, node):
    buf = bytearray(8)
    n = wire.encode(msg, values, buf)
    return wire.can_id(wire.base_of(msg), node), bytes(buf[:n]), n


def _feed(hal, frame):
    cid, data, n = frame
    return hal.feed(cid, data, n)


def _tick(hal, t, near):
    """SYNC(t) and hal's NEIGHBORS set of tick t (the send tick's, which MSG_DELIVER ranks name)."""
    assert _feed(hal, _frame(wire.M_SYNC, [t], 0)) != EV_BAD
    count = len(near)
    for f in range(wire.neighbor_frames(count)):
        d0 = near[2 * f] if 2 * f < count else 0
        d1 = near[2 * f + 1] if 2 * f + 1 < count else 0
        assert _feed(hal, _frame(wire.M_NEIGHBORS, [t & 255, count, 2 * f, d0, d1], hal.node_id)) == EV_NONE


def _peer_step(hal, radio_id, t, *payloads):
    for p in payloads:
        assert hal.feed(wire.can_id(wire.MSG_TX, radio_id + 1), p, len(p)) == EV_NONE
    assert _feed(hal, _frame(wire.M_DRIVE, [0, 0, 0, 0, t & 0xFFFF], radio_id + 1)) == EV_NONE


def test_deliver_frame_names_each_message_by_its_senders_rank():
    from simhost.plant import deliver_frame
    near = [40, 55, 55, 70]
    got = [(0, 55, b"a", 0), (0, 55, b"b", 1), (2, 55, b"c", 0), (4, 40, b"d", 0)]
    # ranks: sender 4 at 40 mm is 0; senders 0 and 2 share 55 mm: ranks 1 and 2, in sender order
    assert deliver_frame(near, got) == bytes([0b111, 4, 0, 0 | wire.WHO_INDEX, 2])
    assert deliver_frame(near, [(3, 70, b"", 0)]) == bytes([0b1000, 3])
    assert deliver_frame(near, [(3, 71, b"", 0)]) is None  # not a distance of the set: relay it
    assert deliver_frame(near, [(k, 40, b"", 0) for k in range(8)]) is None  # more than 7 messages
    assert deliver_frame(list(range(10, 100, 10)), [(5, 90, b"", 0)]) is None  # rank 8: past the mask


def test_link_hal_takes_the_payloads_off_the_bus_in_inbox_order():
    from simhost.plant import deliver_frame
    hal = LinkHal(3)
    near = [40, 55, 55]
    _tick(hal, 5, near)
    _peer_step(hal, 0, 5, b"ab", b"cd")  # radio id 0: two messages
    _peer_step(hal, 4, 5, b"xyz")
    _peer_step(hal, 1, 5)  # a step that sent nothing
    got = [(0, 55, b"ab", 0), (0, 55, b"cd", 1), (4, 40, b"xyz", 0)]
    data = deliver_frame(near, got)
    assert data == bytes([0b011, 4, 0, 0x80])
    cid = wire.can_id(wire.MSG_DELIVER, 3)
    assert hal.feed(cid, data, len(data)) == EV_NONE and hal.radio_frames == 1
    buf = bytearray(MSG_MAX)
    out = []
    while (n := hal.recv(buf)):
        out.append((hal.recv_from(), hal.recv_distance(), bytes(buf[:n])))
    assert out == [(0, 55, b"ab"), (0, 55, b"cd"), (4, 40, b"xyz")]
    # another node's MSG_DELIVER is not ours; our own MSG_TX echoed is not a peer's
    assert hal.feed(wire.can_id(wire.MSG_DELIVER, 4), data, len(data)) == EV_NONE and hal.recv(buf) == 0
    assert hal.feed(wire.can_id(wire.MSG_TX, 3), b"me", 2) == EV_NONE


@pytest.mark.parametrize("why, data, code", [
    ("a message its sender never sent (a step that sent nothing)", bytes([0b001, 1]), wire.ERR_MUX),
    ("a second message the sender never sent", bytes([0b010, 4, 4 | 0x80]), wire.ERR_MUX),
    ("a sender this node never heard", bytes([0b001, 6]), wire.ERR_MUX),
    ("a rank past the node's set", bytes([0b1000, 4]), wire.ERR_RANGE),
    ("a mask with more senders than who bytes", bytes([0b011, 4]), wire.ERR_RANGE),
    ("more senders than the mask names", bytes([0b001, 4, 0]), wire.ERR_RANGE),
    ("one sender's messages out of order", bytes([0b010, 0 | 0x80, 0]), wire.ERR_RANGE),
    ("the mask alone", bytes([0b001]), wire.ERR_LENGTH),
])
def test_a_msg_deliver_that_does_not_fit_what_the_node_heard_is_dropped_whole(why, data, code):
    hal = LinkHal(3)
    _tick(hal, 5, [40, 55, 55])
    _peer_step(hal, 0, 5, b"ab", b"cd")
    _peer_step(hal, 4, 5, b"xyz")
    _peer_step(hal, 1, 5)
    assert hal.feed(wire.can_id(wire.MSG_DELIVER, 3), data, len(data)) == EV_BAD, why
    assert hal.last_error == code and hal.bad_frames == 1 and hal.radio_frames == 0, why
    assert hal.recv(bytearray(MSG_MAX)) == 0, why  # nothing half-delivered


def _joint(t, cluster, coverage, tail):
    """A TRACK_DELIVER for node 3 at tick t: TRACK's values, then a MSG_DELIVER's mask and who bytes."""
    cid, track, _ = _frame(wire.M_TRACK, [t & 255, cluster, coverage], 3)
    data = track + tail
    return wire.can_id(wire.TRACK_DELIVER, 3), data, len(data)


def test_track_deliver_is_a_track_and_a_deliver_in_one_frame():
    from simhost.plant import deliver_frame
    hal = LinkHal(3)
    near = [40, 55, 55]
    _tick(hal, 5, near)
    _peer_step(hal, 0, 5, b"ab")
    _peer_step(hal, 4, 5, b"xyz")
    tail = deliver_frame(near, [(0, 55, b"ab", 0), (4, 40, b"xyz", 0)])
    assert _feed(hal, _joint(6, 3, 700, tail)) == EV_NONE and hal.radio_frames == 1 and hal.bad_frames == 0
    assert (hal.cluster_size(), hal.cluster_coverage(), hal.seq[2]) == (3, 700, 6)  # seq[2]: TRACK's
    buf = bytearray(MSG_MAX)
    out = []
    while (n := hal.recv(buf)):
        out.append((hal.recv_from(), hal.recv_distance(), bytes(buf[:n])))
    assert out == [(0, 55, b"ab"), (4, 40, b"xyz")]


@pytest.mark.parametrize("why, tail, code", [
    ("a message its sender never sent", bytes([0b001, 1]), wire.ERR_MUX),
    ("a rank past the node's set", bytes([0b1000, 4]), wire.ERR_RANGE),
    ("a mask with more senders than who bytes", bytes([0b011, 4]), wire.ERR_RANGE),
    ("TRACK and the mask alone", bytes([0b001]), wire.ERR_LENGTH),
    ("TRACK alone at TRACK_DELIVER's id", b"", wire.ERR_LENGTH),
])
def test_a_bad_track_deliver_is_dropped_whole_its_track_too(why, tail, code):
    hal = LinkHal(3)
    _tick(hal, 5, [40, 55, 55])
    _peer_step(hal, 4, 5, b"xyz")
    _peer_step(hal, 1, 5)
    assert _feed(hal, _joint(6, 3, 700, tail)) == EV_BAD, why
    assert hal.last_error == code and hal.bad_frames == 1 and hal.radio_frames == 0, why
    assert hal.recv(bytearray(MSG_MAX)) == 0 and hal.seq[2] != 6 and hal.cluster_size() == 1, why


def test_track_deliver_after_the_next_neighbors_began_is_refused():
    hal = LinkHal(3)
    _tick(hal, 5, [40])
    _peer_step(hal, 0, 5, b"ab")
    assert _feed(hal, _frame(wire.M_NEIGHBORS, [6, 2, 0, 41, 42], 3)) == EV_NONE
    assert _feed(hal, _joint(6, 2, 10, bytes([0b1, 0]))) == EV_BAD and hal.last_error == wire.ERR_RANGE


def test_msg_deliver_refers_to_the_send_tick_only():
    hal = LinkHal(3)
    _tick(hal, 5, [40])
    _peer_step(hal, 0, 5, b"ab")
    ok = bytes([0b1, 0])
    # the next tick's NEIGHBORS began: the ranks would name the wrong distances
    assert _feed(hal, _frame(wire.M_NEIGHBORS, [6, 2, 0, 41, 42], 3)) == EV_NONE
    assert hal.feed(wire.can_id(wire.MSG_DELIVER, 3), ok, 2) == EV_BAD and hal.last_error == wire.ERR_RANGE
    # a peer's step whose DRIVE never came is forgotten when its next step's messages come
    _tick(hal, 6, [41])
    assert hal.feed(wire.can_id(wire.MSG_TX, 1), b"old", 3) == EV_NONE  # tick 6, its DRIVE lost
    _tick(hal, 7, [42])
    _peer_step(hal, 0, 7, b"new")
    _tick(hal, 7, [42])  # (the same SYNC again: the set stays)
    assert hal.feed(wire.can_id(wire.MSG_DELIVER, 3), ok, 2) == EV_NONE
    buf = bytearray(MSG_MAX)
    n = hal.recv(buf)
    assert bytes(buf[:n]) == b"new" and hal.recv_distance() == 42


def test_radio_direct_is_refused_where_the_nodes_cannot_read_the_messages(chat):
    from hal.errors import InitError
    from simhost.plant import BusPlant
    from tests.test_hil import virtual_pair
    a, b = virtual_pair()
    try:
        with pytest.raises(InitError, match="radio_direct needs a CAN bus without injected faults and radio latency 0"):
            BusPlant(crowd(radio_latency_ticks=1), a, local_transport=b, radio_direct=True)
    finally:
        a.close()
        b.close()


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["hrsf-hardcoded", "lrsf-hardcoded", "hrsf-rl", "lrsf-rl"])
def test_tracker_free_controllers_stay_within_the_bus_budget(controller, capsys):
    """The issue's target at 8 robots: `pytest tests/test_hil_radio.py -k budget -s` prints it.
    The learners boot from their committed tables (every second message 6 bytes: membership and
    coverage)."""
    from tests.test_hil import scenario, stores_for
    sc = scenario(controller, 0, ticks=3000).with_overrides(params=(("tracker", 0),))
    stores = stores_for(controller)
    plant, got = run_plant(sc, stores)
    assert got.trace_sha256 == Simulation(sc, stores=stores).run(record_every=50).trace_sha256
    link = plant.link_summary(got.wall_s)
    r, per = link["radio"], link["bus"]["messages"]
    # every robot has one TRACK a tick, on its own or in a TRACK_DELIVER (whose TRACK part is the
    # other traffic's, so the budget's denominator is a silent run's)
    assert per["TRACK"]["frames"] + per["TRACK_DELIVER"]["frames"] == sc.robots * sc.ticks
    assert r["track_delivers"] == per["TRACK_DELIVER"]["frames"] > 0
    assert r["bits"] + r["other_bits"] == link["bus"]["bits"]
    with capsys.disabled():
        print(f"\n{controller} tracker = 0, {sc.robots} robots, {sc.ticks} ticks: other traffic "
              f"{r['other_bits'] / sc.robots / sc.ticks:.0f} bits a robot a tick; MSG_TX "
              f"+{100 * per['MSG_TX']['bits'] / r['other_bits']:.1f}%, all radio frames +{100 * r['added_load']:.1f}% "
              f"({r['deliveries'] / r['messages_sent']:.2f} receivers a message; budget {100 * r['budget']:.0f}%)")
    assert r["deliveries_relayed"] == 0 and "MSG_RX" not in per
    assert r["added_load"] <= r["budget"]


@pytest.mark.parametrize("name", ["hrsf-rl", "lrsf-rl"])
def test_the_tracker_free_learners_messages_give_the_in_process_trace_over_the_bus(name):
    """The learners' messages (membership; every second one with coverage shares too: 2 and 6 bytes)
    over MSG_TX/MSG_RX."""
    from tools.coverage_table import table_blob

    sc = Scenario(controller=name, ticks=120, seed=1, radio_loss=0.1, params=(("tracker", 0),))
    sim = Simulation(sc, stores=table_blob(name))
    expected = sim.run(record_every=50)
    plant, got = run_plant(sc, stores=table_blob(name))
    assert got.trace_sha256 == expected.trace_sha256
    link = plant.link_summary(got.wall_s)
    assert link["malformed_frames"] == 0 and link["radio"]["messages_sent"] == sc.robots * sc.ticks
    nodes = plant.local.nodes
    for k, live in enumerate(sim.controllers):
        node = nodes[k + 1].controller
        assert node.est.msg_len == 6 and bytes(node.est.payload.val) == bytes(live.est.payload.val), k
        assert bytes(node.est.payload.age) == bytes(live.est.payload.age), k


@pytest.mark.slow
def test_the_tracker_free_learners_messages_give_the_in_process_trace_over_a_pty():
    """Both lengths of a learner's message relayed over a serial line (MSG_FROM + MSG_RX)."""
    from tools.coverage_table import table_blob

    sc = Scenario(controller="lrsf-rl", ticks=40, seed=2, params=(("tracker", 0),))
    _, expected = in_process(sc, table_blob("lrsf-rl"))
    rig, got = run_over_pty(sc, stores=table_blob("lrsf-rl"), deadline_s=10.0)
    assert got.trace_sha256 == expected.trace_sha256
    link = rig.plant.link_summary(got.wall_s)
    assert link["malformed_frames"] == 0 and link["radio"]["deliveries_relayed"] > 0
