"""A hardware-in-the-loop node under real MicroPython: `hal.node.Node` fed the very frames a CPython
node got in a plant run (configuration and Q-table transfers included), every frame after boot
handled inside micropython.heap_lock(), answers the same DRIVE frames byte for byte; a talking
controller (tests/mpy/radio_chat.py) sends the same MSG_TX frames too, its inbox fed by MSG_RX
(relayed) or by its peers' MSG_TX read off the bus and named by MSG_DELIVER or TRACK_DELIVER."""

from __future__ import annotations

import uuid

import pytest

import firmware
import simhost.node as host_node
from hal import wire
from simhost.scenario import Scenario
from tests.mpy.radio_chat import RadioChat
from simhost.plant import BusPlant
from simhost.scenario import load_scenario
from simhost.transport import FrameTransport, open_can
from tools.mprun import ROOT, run_script

pytestmark = pytest.mark.mpy

TICKS = 300
NODE = 1

SCRIPT = r"""
import micropython
from array import array
from firmware import CONTROLLERS
from firmware.params import Params
if NAME == 'radio-chat':
    from firmware.radio_chat import RadioChat
    CONTROLLERS[NAME] = RadioChat
from hal.link import HB_READY
from hal.node import Node

def unhex(s):
    b = bytearray(len(s) // 2)
    for k in range(len(b)):
        b[k] = int(s[2 * k:2 * k + 2], 16)
    return b

frames = []
with open('/frames.txt') as f:
    for line in f:
        cid, data = line.split()
        frames.append((int(cid, 16), unhex(data) if data != '-' else bytearray(0)))
with open('/rand.txt') as f:
    rnd = array('H', [int(x) for x in f.read().split()])

class Rand:
    def __init__(self, values):
        self.values = values
        self.pos = 0
    def next(self):
        v = self.values[self.pos]
        self.pos += 1
        return v

out = bytearray(10 * len(frames))
sent = array('i', [0])

def send(can_id, buf, n):
    p = sent[0]
    fn = can_id & 0x780
    if fn == 0x380 or fn == 0x400:
        out[p] = n | (0x80 if fn == 0x400 else 0)
        for k in range(n):
            out[p + 1 + k] = buf[k]
        sent[0] = p + 9

def boot(node):
    params = Params()
    node.config.apply_params(params, Params.FIELDS)
    node.hal._rand = Rand(rnd).next
    return CONTROLLERS[NAME](node.hal, params)

node = Node(1, NAME.encode(), send, boot, neighbor_capacity=255)
locked = 0
handled = 0
try:
    for cid, data in frames:
        if not locked and node.status == HB_READY:
            micropython.heap_lock()
            locked = 1
        node.handle(cid, data, len(data))
        handled += 1
    if locked:
        micropython.heap_unlock()
except MemoryError:
    micropython.heap_unlock()
    print('MEMERR frame=%d tick=%d' % (handled, node.hal.tick))
print('STEPS', node.steps, 'LOCKED', locked, 'BAD', node.hal.bad_frames)
digits = '0123456789abcdef'
for p in range(0, sent[0], 9):
    n = out[p] & 15
    print('MSG' if out[p] & 0x80 else 'DRIVE', ''.join([digits[b >> 4] + digits[b & 15] for b in out[p + 1:p + 1 + n]]))
"""


class Tap(FrameTransport):
    """The node side of the bus, keeping what node NODE received (its id or a broadcast) and sent."""

    def __init__(self, inner):
        self.inner, self.name = inner, inner.name
        self.received: list[tuple[int, bytes]] = []
        self.drives: list[bytes] = []
        self.sent: list[tuple[int, bytes]] = []  # DRIVE and MSG_TX, in order

    def send(self, can_id, data):
        if can_id == wire.can_id(wire.DRIVE, NODE):
            self.drives.append(data)
        if can_id in (wire.can_id(wire.DRIVE, NODE), wire.can_id(wire.MSG_TX, NODE)):
            self.sent.append((can_id & 0x780, data))
        self.inner.send(can_id, data)

    def recv(self, timeout):
        frame = self.inner.recv(timeout)
        if frame is not None and ((frame[0] & 0x7F) == NODE or (frame[0] & 0x780) in (wire.NMT, wire.SYNC)):
            self.received.append(frame)
        return frame

    def close(self):
        self.inner.close()


class Chat(RadioChat):
    FIELD = "cone"
    STATE_NAMES = ()


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["hrsf-hardcoded", "lrsf-rl", "radio-chat", "radio-chat-direct"])
def test_a_node_under_micropython_answers_as_the_cpython_node(controller, tmp_path, monkeypatch):
    draws: list[int] = []
    handled: list[tuple[int, bytes]] = []  # every frame node NODE handled, its peers' radio frames too

    real_handle = host_node.NodeRunner.handle

    def recording_handle(self, can_id, data):
        if self.node_id == NODE:
            handled.append((can_id, data))
        real_handle(self, can_id, data)

    monkeypatch.setattr(host_node.NodeRunner, "handle", recording_handle)

    class RecordingRand(host_node.RandStream):
        def __init__(self, seed, index):
            super().__init__(seed, index)
            self.mine = index == NODE - 1

        def __call__(self):
            v = super().__call__()
            if self.mine:
                draws.append(v)
            return v

    monkeypatch.setattr(host_node, "RandStream", RecordingRand)
    files = {}
    talking = controller.startswith("radio-chat")
    if talking:  # a crowd, so that the node hears a lot, with loss (and latency: relayed)
        monkeypatch.setitem(firmware.CONTROLLERS, Chat.NAME, Chat)
        files["/firmware/radio_chat.py"] = ROOT / "tests/mpy/radio_chat.py"
        sc = Scenario(controller=Chat.NAME, robots=8, ticks=TICKS, seed=4, arena_width_mm=260,
                      arena_height_mm=260, radio_loss=0.1, radio_latency_ticks=0 if controller.endswith("direct") else 1)
    else:
        sc = load_scenario(None).with_overrides(controller=controller, ticks=TICKS)
    store = (ROOT / "tables/lrsf-rl/lrsf-rl.qt").read_bytes() if controller == "lrsf-rl" else None
    ch = f"mpy-{uuid.uuid4().hex}"
    tap = Tap(open_can("virtual", ch))
    plant = BusPlant(sc, open_can("virtual", ch), local_transport=tap, stores=store)
    try:
        plant.run(record_every=100)
    finally:
        plant.close()
    assert len(tap.drives) == TICKS
    assert [f for f in handled if (f[0] & 0x780) not in (wire.MSG_TX, wire.DRIVE)] == tap.received
    (tmp_path / "frames.txt").write_text("".join(f"{cid:x} {d.hex() or '-'}\n" for cid, d in handled))
    (tmp_path / "rand.txt").write_text(" ".join(map(str, draws)) + " 0")
    res = run_script(f"NAME = {'radio-chat' if talking else controller!r}\n" + SCRIPT,
                     files={"/frames.txt": tmp_path / "frames.txt", "/rand.txt": tmp_path / "rand.txt", **files})
    assert res.returncode == 0, res.stderr[-2000:]
    assert not res.lines("MEMERR"), res.lines("MEMERR")
    assert res.lines("STEPS") == [f"STEPS {TICKS} LOCKED 1 BAD 0"]
    got = [ln.split()[1] for ln in res.lines("DRIVE")]
    assert got == [d.hex() for d in tap.drives]
    sent = [ln.split() for ln in res.lines("MSG") + res.lines("DRIVE")]
    assert len(sent) == len(tap.sent)
    assert [ln for ln in res.stdout.splitlines() if ln.startswith(("MSG ", "DRIVE "))] == [
        ("MSG " if fn == wire.MSG_TX else "DRIVE ") + d.hex() for fn, d in tap.sent]
    if talking:
        assert sum(fn == wire.MSG_TX for fn, _ in tap.sent) > TICKS
        assert any(cid & 0x780 == wire.MSG_RX for cid, _ in tap.received)
        delivers = sum(cid & 0x780 == wire.MSG_DELIVER for cid, _ in tap.received)
        assert (delivers > 0) == controller.endswith("direct")
        joint = sum(cid & 0x780 == wire.TRACK_DELIVER for cid, _ in tap.received)  # 1..2 messages: with TRACK
        assert (joint > 0) == controller.endswith("direct")
