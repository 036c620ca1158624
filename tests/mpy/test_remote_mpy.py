"""hal.ports.remote on real MicroPython: the robot-side loop of `lcn bridge` runs heap-locked with a
scripted board and a loopback link whose other end is a scripted brain (hal.framing both ways).

What it shows: every tick's readings reach the brain as catalog frames (the brain checks each
value against the board's script), DRIVE(t) reaches the motors, the loop holds at tick 0 until
the brain's first answer, a DRIVE for an old tick is counted late and dropped, a tick without
an answer (the brain skips it, or a reading out of range kept a frame back) stops the motors,
garbage on the line is refused; the board's radio: what it heard reaches the brain as MSG_FROM +
MSG_RX before each SYNC, the brain's MSG_TX reaches radio_send with its DRIVE (not with a late
one); all inside micropython.heap_lock(), the same as in CPython."""

from __future__ import annotations

import pytest

from tests.mpy.test_wire_mpy import run_in_cpython
from tools.mprun import ROOT, run_script

pytestmark = pytest.mark.mpy

TICKS = 8
SKIP = 3  # the brain does not answer this tick
BAD = 5  # the board reports floor A = 1024 (out of range) at this tick: FLOOR is not sent

SCRIPT = r'''
import micropython
from hal import wire
from hal.compat import zeros
from hal.framing import MAX_WIRE, FrameDecoder, encode_frame
from hal.ports.remote import MS_MASK, Board, RemoteLoop, SerialLink

TICKS = %(ticks)d
SKIP = %(skip)d
BAD = %(bad)d
NODE = 5


class ScriptedBoard(Board):
    """Readings are functions of the tick; motors and LED are logged per tick; from tick 1 the
    radio hears one message a tick (from radio id 3, 100 + t mm away)."""

    has_radio = True

    def __init__(self):
        self.heard = 0  # the tick whose message radio_recv has served
        self.sent = 0
        self.sent_wrong = 0
        self.t = 0
        self.clock = 0
        self.v = zeros("h", TICKS)
        self.w = zeros("h", TICKS)
        self.led = zeros("B", TICKS)
        self.stops = 0

    def read_floor(self, b):
        t = self.t
        b[0] = 1024 if t == BAD else 100 + t
        b[1] = 200 + t
        b[2] = 1023 - t
        return 3

    def read_contacts(self):
        return self.t & 3

    def read_pose(self, b):
        t = self.t
        b[0] = 400 + t
        b[1] = 450 - t
        b[2] = (t * 1000) %% 6283
        return 3

    def read_cluster(self, b):
        b[0] = 1 + self.t %% 3
        b[1] = 10 * self.t
        return 2

    def read_neighbors(self, b):
        n = self.t %% 4
        for i in range(n):
            b[i] = 100 + 10 * i + self.t
        return n

    def radio_recv(self, buf, meta):
        t = self.t
        if t == 0 or self.heard == t:
            return 0
        self.heard = t
        buf[0] = t
        buf[1] = 0xA0
        buf[2] = 0xA1
        meta[0] = 3
        meta[1] = 100 + t
        return 3

    def radio_send(self, buf, n):
        if n != 2 or buf[0] != self.t or buf[1] != 0x5A:
            self.sent_wrong += 1
        self.sent += 1
        return 1

    def set_motors(self, v, w):
        t = self.t
        if t < TICKS:
            self.v[t] = v
            self.w[t] = w
        if v == 0 and w == 0:
            self.stops += 1

    def set_led(self, color):
        if self.t < TICKS:
            self.led[self.t] = color

    def ms(self):
        self.clock += 1
        return self.clock & MS_MASK

    def wait_tick(self):
        self.t += 1


class Brain:
    """The far end of the line: decodes the robot's frames, checks every value against the
    board's script, answers DRIVE(t) (not the first round of tick 0, not SKIP), and puts a late
    DRIVE and some garbage on the line now and then."""

    def __init__(self):
        self.dec = FrameDecoder()
        self.v = [0] * 8
        self.buf = bytearray(8)
        self.out = bytearray(MAX_WIRE)
        self.q = bytearray(512)
        self.head = 0
        self.tail = 0
        self.syncs = 0
        self.checked = 0
        self.wrong = 0
        self.have = 0
        self.nb_seen = 0
        self.radio_in = 0
        self.from_ok = 0
        self.mb = bytearray(8)
        self.sink = self.frame

    def expect(self, k, want):
        if self.v[k] != want:
            self.wrong += 1
        self.checked += 1

    def frame(self, can_id, data, n):
        v = self.v
        m = wire.classify(can_id, data, n)
        if m < 0 or wire.decode(m, data, n, v) < 0:
            self.wrong += 1
            return
        if m == wire.M_SYNC:
            if can_id != wire.SYNC + NODE:
                self.wrong += 1  # a robot's SYNC carries its node id (lcn bridge --robot-ids)
            self.answer(v[0])
            return
        if can_id - wire.function_of(can_id) != NODE:
            self.wrong += 1
            return
        t = self.syncs_tick()
        if m == wire.M_MSG_FROM:
            self.from_ok = 1 if v[0] == 3 and v[1] == 100 + t else 0
            return
        if m == wire.M_MSG_RX:
            if not self.from_ok or n != 3 or data[0] != t or data[1] != 0xA0 or data[2] != 0xA1:
                self.wrong += 1
            self.from_ok = 0
            self.radio_in += 1
            return
        self.expect(0, t & 255)
        if m == wire.M_FLOOR:
            self.expect(1, 100 + t)
            self.expect(2, 200 + t)
            self.expect(3, 1023 - t)
            self.expect(4, t & 3)
            self.have |= 1
        elif m == wire.M_POSE:
            self.expect(1, 400 + t)
            self.expect(2, 450 - t)
            self.expect(3, (t * 1000) %% 6283)
            self.have |= 2
        elif m == wire.M_TRACK:
            self.expect(1, 1 + t %% 3)
            self.expect(2, 10 * t)
            self.have |= 4
        elif m == wire.M_NEIGHBORS:
            count = t %% 4
            self.expect(1, count)
            first = v[2]
            self.expect(3, 100 + 10 * first + t if first < count else 0)
            self.expect(4, 100 + 10 * (first + 1) + t if first + 1 < count else 0)
            self.nb_seen += 1
            self.have |= 8

    def syncs_tick(self):
        return self.next_tick

    def answer(self, t):
        self.syncs += 1
        complete = self.have == 15
        self.have = 0
        if t == 0 and self.syncs == 1:
            return  # the brain is not up yet: the robot holds
        if t == SKIP or not complete:
            self.next_tick = t + 1
            return
        if t == 2:
            self.message(0xEE, 0xEE)  # a message of the late answer below: never sent by the radio
            self.drive(1, 1, 0, 1)  # late: DRIVE for tick 1 again
            self.put(0x55)  # garbage, then a delimiter: one refused frame
            self.put(0x13)
            self.put(0)
        self.message(t & 255, 0x5A)
        self.drive(10 * t - 20, -7 * t, t %% 7, t)
        self.next_tick = t + 1

    def message(self, a, b):
        mb = self.mb
        mb[0] = a
        mb[1] = b
        m = encode_frame(wire.can_id(wire.MSG_TX, NODE), mb, 2, self.out)
        for i in range(m):
            self.put(self.out[i])

    def drive(self, v, w, led, t):
        x = self.v
        x[0] = v
        x[1] = w
        x[2] = led
        x[3] = t & 255
        x[4] = t & 0xFFFF
        n = wire.encode(wire.M_DRIVE, x, self.buf)
        m = encode_frame(wire.can_id(wire.DRIVE, NODE), self.buf, n, self.out)
        for i in range(m):
            self.put(self.out[i])

    def put(self, b):
        self.q[self.tail] = b
        self.tail = (self.tail + 1) %% len(self.q)


class Loopback:
    """The robot's stream: write() goes to the brain, readinto() gives what the brain sent, 3 bytes at most."""

    def __init__(self, brain):
        self.brain = brain

    def write(self, buf, n):
        b = self.brain
        b.dec.feed(buf, n, b.sink)

    def readinto(self, buf):
        b = self.brain
        k = 0
        while b.head != b.tail and k < 3 and k < len(buf):
            buf[k] = b.q[b.head]
            b.head = (b.head + 1) %% len(b.q)
            k += 1
        return k


def main():
    board = ScriptedBoard()
    brain = Brain()
    brain.next_tick = 0
    link = SerialLink(Loopback(brain), rx_size=16)
    loop = RemoteLoop(board, link, NODE, deadline_ms=20, hold_ms=10, neighbor_capacity=8)
    ok = False
    micropython.heap_lock()
    try:
        loop.run(TICKS)
        ok = True
    except MemoryError:
        pass
    micropython.heap_unlock()
    print("LOCKED", "ok" if ok else "MemoryError")
    print("TICKS", loop.tick, loop.answered, loop.missed, loop.late, loop.repeats, loop.bad_readings)
    print("BRAIN", brain.syncs, brain.checked, brain.wrong, brain.nb_seen, brain.dec.frames)
    print("REFUSED", link.refused(), link.decoder.frames)
    print("RADIO", board.sent, board.sent_wrong, loop.radio_sent, loop.radio_forwarded, brain.radio_in)
    for t in range(TICKS):
        print("T", t, board.v[t], board.w[t], board.led[t])


main()
print("DONE")
'''


def script() -> str:
    return SCRIPT % {"ticks": TICKS, "skip": SKIP, "bad": BAD}


def check(lines: list[str]) -> None:
    assert lines[0] == "LOCKED ok", lines[:3]
    assert lines[-1] == "DONE"
    ticks = [int(x) for x in lines[1].split()[1:]]
    tick, answered, missed, late, repeats, bad = ticks
    assert tick == TICKS
    assert missed == 2 and answered == TICKS - 2  # SKIP unanswered, BAD incomplete at the brain
    assert late == 1 and repeats == 1 and bad == 1
    syncs, checked, wrong, nb_seen, frames = (int(x) for x in lines[2].split()[1:])
    assert wrong == 0 and checked > 100
    assert syncs == TICKS + 1  # tick 0 twice (the hold)
    assert nb_seen == sum(max(1, (t % 4 + 1) // 2) for t in range(TICKS)) + 1  # (tick 0 twice)
    refused, got = (int(x) for x in lines[3].split()[1:])
    assert refused == 1 and got == 2 * (answered + late)  # each answer (the late one too): a MSG_TX and the DRIVE
    sent, sent_wrong, loop_sent, forwarded, brain_in = (int(x) for x in lines[4].split()[1:])
    assert sent == loop_sent == answered and sent_wrong == 0  # the late DRIVE's message not among them
    assert forwarded == brain_in == TICKS - 1  # one a tick from tick 1, answered or not
    for line in lines[5:5 + TICKS]:
        t, v, w, led = (int(x) for x in line.split()[1:])
        if t in (SKIP, BAD):
            assert (v, w) == (0, 0)  # the watchdog
        else:
            assert (v, w, led) == (10 * t - 20, -7 * t, t % 7)


def test_remote_loop_under_micropython_heap_locked_equals_cpython():
    code = script()
    files = {f"/hal/ports/{name}": ROOT / "hal" / "ports" / name for name in ("__init__.py", "remote.py")}
    res = run_script(code, files=files, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    mp = res.stdout.splitlines()
    check(mp)
    assert mp == run_in_cpython(code)


# FollowLoop (a physical robot of a mixed run): a scripted link hands it one event per poll, the
# frames a CAN port would hear (its own DRIVE and everyone else's traffic, or nothing).
# (kind, tick16, v, w, led): kind 0 its DRIVE, 1 another robot's DRIVE, 2 a POSE reading, 3 the
# broadcast SYNC, 4 a malformed DRIVE (5 bytes), 5 silence.
FOLLOW_EVENTS = [
    (2, 0, 0, 0, 0), (1, 0, 99, 99, 3), (0, 0, 10, -5, 1),  # step 1: tick 0 (the rest ignored)
    (0, 0, 11, 11, 1), (0, 1, 20, -6, 2),  # tick 0 again ignored; step 2: tick 1
    (0, 0, 12, 12, 1), (0, 2, 30, -7, 3),  # tick 0 late (counted); step 3: tick 2
    (3, 4, 0, 0, 0), (4, 3, 13, 13, 1), (0, 3, 40, -8, 4),  # SYNC, a malformed DRIVE; step 4: tick 3
    (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0),
    (0, 0, 50, -9, 5),  # step 5 the watchdog; step 6: tick 0 taken (the plant restarted)
    (0, 1, 60, -10, 6),  # step 7: tick 1
    (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0), (5, 0, 0, 0, 0),
    (0, 65535, 70, -11, 7), (0, 65534, 14, 14, 1), (0, 0, 80, -12, 0),  # step 8 watchdog; 9: 65535; late; 10: 0
]
FOLLOW_STEPS = 10
FOLLOW_MOTORS = [(10, -5, 1), (20, -6, 2), (30, -7, 3), (40, -8, 4), (0, 0, 4), (50, -9, 5), (60, -10, 6),
                 (0, 0, 6), (70, -11, 7), (80, -12, 0)]  # (v, w, the LED then) per step

FOLLOW_SCRIPT = r'''
import micropython
from hal import wire
from hal.compat import zeros
from hal.ports.remote import MS_MASK, Board, FollowLoop

NODE = 3
EVENTS = %(events)r
STEPS = %(steps)d


class LogBoard(Board):
    def __init__(self):
        self.calls = 0
        self.clock = 0
        self.led = 0
        self.v = zeros("h", STEPS + 1)
        self.w = zeros("h", STEPS + 1)
        self.leds = zeros("B", STEPS + 1)

    def set_motors(self, v, w):
        c = self.calls
        if c <= STEPS:
            self.v[c] = v
            self.w[c] = w
            self.leds[c] = self.led
        self.calls = c + 1

    def set_led(self, color):
        self.led = color
        c = self.calls - 1
        if 0 <= c <= STEPS:
            self.leds[c] = color

    def ms(self):
        self.clock += 1
        return self.clock & MS_MASK


class EventLink:
    """One event a poll, as a CAN port hears the bus; every frame built into buffers of its own."""

    def __init__(self):
        n = len(EVENTS)
        self.kind = zeros("B", n)
        self.tick = zeros("H", n)
        self.ev = zeros("h", 3 * n)
        for i in range(n):
            e = EVENTS[i]
            self.kind[i] = e[0]
            self.tick[i] = e[1]
            self.ev[3 * i] = e[2]
            self.ev[3 * i + 1] = e[3]
            self.ev[3 * i + 2] = e[4]
        self.i = 0
        self.x = [0] * 8
        self.buf = bytearray(8)
        self.sent = 0

    def send(self, can_id, buf, n):
        self.sent += 1  # a following robot never sends

    def poll(self, sink):
        i = self.i
        if i >= len(self.kind):
            return 0
        self.i = i + 1
        k = self.kind[i]
        if k == 5:
            return 0
        x = self.x
        buf = self.buf
        if k == 2:
            x[0] = 0
            x[1] = 500
            x[2] = 400
            x[3] = 1000
            n = wire.encode(wire.M_POSE, x, buf)
            sink(wire.can_id(wire.POSE, NODE), buf, n)
            return 1
        if k == 3:
            x[0] = self.tick[i]
            n = wire.encode(wire.M_SYNC, x, buf)
            sink(wire.SYNC, buf, n)
            return 1
        x[0] = self.ev[3 * i]
        x[1] = self.ev[3 * i + 1]
        x[2] = self.ev[3 * i + 2]
        x[3] = 0
        x[4] = self.tick[i]
        n = wire.encode(wire.M_DRIVE, x, buf)
        if k == 4:
            n = 5
        sink(wire.can_id(wire.DRIVE, NODE + 1 if k == 1 else NODE), buf, n)
        return 1


def main():
    board = LogBoard()
    link = EventLink()
    loop = FollowLoop(board, link, NODE, deadline_ms=5)
    ok = False
    micropython.heap_lock()
    try:
        loop.run(STEPS)
        ok = True
    except MemoryError:
        pass
    micropython.heap_unlock()
    print("LOCKED", "ok" if ok else "MemoryError")
    print("COUNTS", loop.answered, loop.missed, loop.late, link.sent, board.calls, link.i)
    for c in range(STEPS):
        print("M", board.v[c], board.w[c], board.leds[c])


main()
print("DONE")
'''


def follow_script() -> str:
    return FOLLOW_SCRIPT % {"events": FOLLOW_EVENTS, "steps": FOLLOW_STEPS}


def test_follow_loop_under_micropython_heap_locked_equals_cpython():
    """A physical robot of a mixed run: its own DRIVEs reach the motors in order, everything else
    on the bus is ignored, a repeat and an older tick are dropped (late), silence stops the motors
    (the watchdog) and the next DRIVE of any tick drives again (a restarted plant; tick16 wraps),
    and it sends nothing; heap-locked, the same as in CPython."""
    code = follow_script()
    files = {f"/hal/ports/{name}": ROOT / "hal" / "ports" / name for name in ("__init__.py", "remote.py")}
    res = run_script(code, files=files, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    mp = res.stdout.splitlines()
    assert mp[0] == "LOCKED ok" and mp[-1] == "DONE", mp[:3]
    answered, missed, late, sent, calls, used = (int(x) for x in mp[1].split()[1:])
    assert (answered, missed, late, sent, calls) == (8, 2, 2, 0, FOLLOW_STEPS)
    assert used == len(FOLLOW_EVENTS)
    motors = [tuple(int(x) for x in line.split()[1:]) for line in mp[2:2 + FOLLOW_STEPS]]
    assert motors == FOLLOW_MOTORS
    assert mp == run_in_cpython(code)
