"""Radio messages over the links: a talking swarm (tests/mpy/radio_chat.py) gives the in-process
trajectory over the virtual CAN bus and over a pty pair, with loss and latency too; the radio's
frames are counted apart in the link summary; a malformed radio frame is dropped and counted."""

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


def in_process(sc):
    sim = Simulation(sc)
    return sim, sim.run(record_every=50)  # as tests.test_hil.run_plant records


@pytest.mark.parametrize("radio", [{}, pytest.param({"radio_loss": 0.1, "radio_latency_ticks": 1},
                                                    id="loss0.1-latency1")])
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
    # every delivery a MSG_FROM + MSG_RX pair, but those of the run's last sense (no tick follows)
    last = sum(len(b[0]) for b in plant._due)
    assert msgs["MSG_FROM"]["frames"] == msgs["MSG_RX"]["frames"] == delivered - last > 0
    assert r["frames"] == sent + 2 * (delivered - last) and 0 < r["added_load"]
    assert r["bits"] + r["other_bits"] == link["bus"]["bits"]
    # each node's controller heard, folded and was refused what the in-process one was; their
    # inboxes overflowed (the simulator's count also has the last batch, which no step reads)
    nodes = plant.local.nodes
    for k, live in enumerate(sim.controllers):
        ctrl = nodes[k + 1].controller
        assert (ctrl.heard, ctrl.mix, ctrl.refused) == (live.heard, live.mix, live.refused), k
    assert 0 < link["node_side"]["inbox_overflow"] <= sum(sim.radio.overflow)
    assert link["node_side"]["radio_frames"] == 2 * (delivered - last)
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
    assert f"radio frames {r['frames']:,} ({r['messages_sent']:,} messages sent) = +" in line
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


@pytest.mark.parametrize("name", ["hrsf-rl", "lrsf-rl"])
def test_the_tracker_free_learners_messages_give_the_in_process_trace_over_the_bus(name):
    """The learners' 6-byte messages (membership and coverage shares) over MSG_TX/MSG_RX."""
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
