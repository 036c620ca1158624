"""Recorded HAL traffic, and a HAL that replays it: one firmware, checked call for call on any host.

A recording (written by `lcn run --record-io FILE`, see simhost/recording.py) holds, for every
robot, every HAL reading the simulator served and every actuator call the firmware made, tick by
tick, as little-endian int32 words (`array('i')`), which MicroPython reads with `readinto`:

    header   magic 0x524E434C ("LCNR"), version 2, robots N, ticks T,
             name length L, then L words (one ASCII byte each: the controller's name),
             P, then P words: the Params values in firmware.params.Params.FIELDS order,
             N words: each robot's stream offset (in words from the file's start),
             N words: each robot's stream length (words)
    stream   events, each a code and its values:
             TICK t | FLOOR a b c | OBSTACLE bits | NEIGHBORS n d1..dn | CLUSTER_SIZE n |
             COVERAGE c | POSE x y h | TICKS t | RAND r | STORE_READ n b1..bn |
             DRIVE v w | LED c | STORE_WRITE n b1..bn |
             SEND n b1..bn | RECV 0 | RECV n sender distance b1..bn | RECV_OVERFLOW c | RADIO_ID k
             (bytes one per word, so no word leaves 31 bits). Events before the first TICK are
             the controller's construction (its boot-time store_read, say).

Messages (hal.contract's radio) are traffic like the rest: what `recv()` returned, with its
sender and distance, and `recv_overflow()`, `radio_id()` are readings, served back; each
`send()` is an actuator call, compared byte for byte. `recv_from()` and `recv_distance()` are
served from the last RECV event, so they add no event. `send()`'s 1 or 0 is the contract's
(OUTBOX_SIZE a step), counted again here, so it is not recorded either.

Versions: 2 added the message events and nothing else, so this reader also reads version 1 (a
recording of firmware that never used the radio, as before); a version-1 reader refuses a
version-2 file ("unsupported recording version").

`ReplayHal` serves the readings back in order and compares each actuator call with the recorded
one. It never raises and never allocates inside a call (it runs under `heap_lock()`): on the
first divergence it sets `mismatch` (1), `mismatch_code` (the event it expected),
`mismatch_tick` and `mismatch_call`, and from then on serves zeros. `calls` counts the actuator
calls compared. `begin_tick()` consumes the TICK event that starts each step.

MicroPython-compatible: imports only array and hal.
"""


from hal.base import Hal
from hal.compat import const, zeros
from hal.contract import OUTBOX_SIZE

MAGIC = const(0x524E434C)
VERSION = const(2)
#: The oldest version this reader reads (version 2 only added events).
VERSION_MIN = const(1)
#: Bounds a header is checked against (with the file's length) before anything is allocated.
NAME_WORDS_MAX = const(64)
PARAMS_MAX = const(1024)

EV_TICK = const(1)
EV_FLOOR = const(2)
EV_OBSTACLE = const(3)
EV_NEIGHBORS = const(4)
EV_CLUSTER_SIZE = const(5)
EV_COVERAGE = const(6)
EV_POSE = const(7)
EV_TICKS = const(8)
EV_RAND = const(9)
EV_STORE_READ = const(10)
EV_DRIVE = const(11)
EV_LED = const(12)
EV_STORE_WRITE = const(13)
EV_SEND = const(14)
EV_RECV = const(15)
EV_RECV_OVERFLOW = const(16)
EV_RADIO_ID = const(17)
#: Names of the event codes, for messages (index = code).
EVENT_NAMES = ("?", "tick", "floor", "obstacle", "neighbors", "cluster_size", "cluster_coverage", "pose",
               "ticks", "rand", "store_read", "drive", "led", "store_write", "send", "recv", "recv_overflow",
               "radio_id")


class ReplayHal(Hal):
    """Serves one robot's recorded stream (an array('i')) to its firmware."""

    has_pose = True
    has_tracker = True
    has_radio = True

    def __init__(self, words, start=0, length=-1):
        self.w = words
        self.p = start
        self.end = len(words) if length < 0 else start + length
        self.tick = -1
        self.calls = 0
        self.mismatch = 0
        self.mismatch_code = 0
        self.mismatch_tick = 0
        self.mismatch_call = 0
        self.sent = 0  # send() calls in this step (OUTBOX_SIZE are sent)
        self.rx_from = -1
        self.rx_dist = -1

    def _take(self, code):
        """Consume the next event if it is `code`; else record the divergence. 1 when taken."""
        if self.mismatch:
            return 0
        if self.p < self.end and self.w[self.p] == code:
            self.p += 1
            return 1
        self.mismatch = 1
        self.mismatch_code = code
        self.mismatch_tick = self.tick
        self.mismatch_call = self.calls
        return 0

    def _diverged(self, code):
        self.mismatch = 1
        self.mismatch_code = code
        self.mismatch_tick = self.tick
        self.mismatch_call = self.calls

    def begin_tick(self):
        """Start the next recorded step: its tick, or -1 at the end of the stream."""
        if self.mismatch or self.p >= self.end or self.w[self.p] != EV_TICK:
            return -1
        self.tick = self.w[self.p + 1]
        self.p += 2
        self.sent = 0
        return self.tick

    def done(self):
        """1 when every recorded event has been consumed (and nothing diverged)."""
        return 1 if (not self.mismatch and self.p == self.end) else 0

    # -- readings ----------------------------------------------------------------------

    def _three(self, code, buf3):
        if not self._take(code):
            buf3[0] = 0
            buf3[1] = 0
            buf3[2] = 0
            return 3
        w = self.w
        p = self.p
        buf3[0] = w[p]
        buf3[1] = w[p + 1]
        buf3[2] = w[p + 2]
        self.p = p + 3
        return 3

    def floor(self, buf3):
        return self._three(EV_FLOOR, buf3)

    def _one(self, code):
        if not self._take(code):
            return 0
        v = self.w[self.p]
        self.p += 1
        return v

    def obstacle(self):
        return self._one(EV_OBSTACLE)

    def neighbors(self, buf):
        if not self._take(EV_NEIGHBORS):
            return 0
        w = self.w
        n = w[self.p]
        self.p += 1
        if n > len(buf):
            self._diverged(EV_NEIGHBORS)
            return 0
        for k in range(n):
            buf[k] = w[self.p + k]
        self.p += n
        return n

    def cluster_size(self):
        return self._one(EV_CLUSTER_SIZE)

    def cluster_coverage(self):
        return self._one(EV_COVERAGE)

    def pose(self, buf3):
        return self._three(EV_POSE, buf3)

    def ticks(self):
        return self._one(EV_TICKS)

    def rand(self):
        return self._one(EV_RAND)

    def store_read(self, buf):
        if not self._take(EV_STORE_READ):
            return 0
        w = self.w
        n = w[self.p]
        self.p += 1
        m = n if n < len(buf) else len(buf)
        for k in range(m):
            buf[k] = w[self.p + k]
        self.p += n
        return m

    def recv(self, buf):
        self.rx_from = -1
        self.rx_dist = -1
        if not self._take(EV_RECV):
            return 0
        w = self.w
        p = self.p
        n = w[p]
        if n == 0:
            self.p = p + 1
            return 0
        self.rx_from = w[p + 1]
        self.rx_dist = w[p + 2]
        p += 3
        m = n if n < len(buf) else len(buf)
        for k in range(m):
            buf[k] = w[p + k]
        self.p = p + n
        return n

    def recv_from(self):
        return self.rx_from

    def recv_distance(self):
        return self.rx_dist

    def recv_overflow(self):
        return self._one(EV_RECV_OVERFLOW)

    def radio_id(self):
        return self._one(EV_RADIO_ID)

    # -- actuator calls, compared ------------------------------------------------------

    def drive(self, v, w):
        if self._take(EV_DRIVE):
            if self.w[self.p] != v or self.w[self.p + 1] != w:
                self._diverged(EV_DRIVE)
            self.p += 2
        self.calls += 1

    def led(self, color):
        if self._take(EV_LED):
            if self.w[self.p] != color:
                self._diverged(EV_LED)
            self.p += 1
        self.calls += 1

    def send(self, buf, n):
        if self._take(EV_SEND):
            w = self.w
            p = self.p
            if w[p] != n:
                self._diverged(EV_SEND)
            else:
                for k in range(n):
                    if w[p + 1 + k] != buf[k]:
                        self._diverged(EV_SEND)
                        break
            self.p = p + 1 + w[p]
        self.calls += 1
        self.sent += 1
        return 1 if self.sent <= OUTBOX_SIZE else 0

    def store_write(self, buf):
        if self._take(EV_STORE_WRITE):
            w = self.w
            n = w[self.p]
            if n != len(buf):
                self._diverged(EV_STORE_WRITE)
            else:
                for k in range(n):
                    if w[self.p + 1 + k] != buf[k]:
                        self._diverged(EV_STORE_WRITE)
                        break
            self.p += 1 + n
        self.calls += 1
        return len(buf)


class Recording:
    """A recording's header, read from an open binary file; streams are loaded one robot at a time.

    Every count in the header is checked against the file's length before a buffer is sized
    from it, so a damaged or truncated file is a ValueError that says so, never a huge allocation
    or a stream cut short (which would replay as a divergence). Reading allocates (buffers
    sized from the header): do it before any heap_lock().
    """

    def __init__(self, f):
        self.f = f
        size = f.seek(0, 2)  # the new position: CPython and MicroPython streams both return it
        f.seek(0)
        if size % 4:
            raise ValueError("damaged recording: %d bytes is not a whole number of int32 words (truncated?)" % size)
        words = size // 4
        if words < 6:
            raise ValueError("damaged recording: %d bytes, shorter than any header (truncated?)" % size)
        head = zeros("i", 5)
        f.readinto(head)
        if head[0] != MAGIC:
            raise ValueError("not an lcn-swarm recording (bad magic)")
        if head[1] < VERSION_MIN or head[1] > VERSION:
            raise ValueError("unsupported recording version %d (this reader reads %d..%d)"
                             % (head[1], VERSION_MIN, VERSION))
        self.version = head[1]
        self.robots = head[2]
        self.ticks = head[3]
        n_name = head[4]
        if self.robots < 0 or self.ticks < 0:
            raise ValueError("damaged recording: header says %d robots x %d ticks" % (self.robots, self.ticks))
        if n_name < 1 or n_name > NAME_WORDS_MAX:
            raise ValueError("damaged recording: controller name of %d characters (1..%d)" % (n_name, NAME_WORDS_MAX))
        if 6 + n_name > words:
            raise ValueError("damaged recording: its controller name does not fit in the file's %d words (truncated?)"
                             % words)
        name = zeros("i", n_name)
        f.readinto(name)
        for c in name:
            if c < 0x20 or c > 0x7E:
                raise ValueError("damaged recording: the controller name is not printable ASCII")
        self.controller = "".join([chr(c) for c in name])
        count = zeros("i", 1)
        f.readinto(count)
        used = 6 + n_name
        if count[0] < 0 or count[0] > PARAMS_MAX:
            raise ValueError("damaged recording: %d parameters (0..%d)" % (count[0], PARAMS_MAX))
        if used + count[0] > words:
            raise ValueError("damaged recording: its %d parameters do not fit in the file's %d words (truncated?)"
                             % (count[0], words))
        self.params = zeros("i", count[0])
        f.readinto(self.params)
        used += count[0]
        if self.robots > (words - used) // 2:
            raise ValueError("damaged recording: %d robots' stream tables do not fit in its %d words (truncated?)"
                             % (self.robots, words))
        self.offsets = zeros("i", self.robots)
        f.readinto(self.offsets)
        self.lengths = zeros("i", self.robots)
        f.readinto(self.lengths)
        used += 2 * self.robots
        for k in range(self.robots):
            o = self.offsets[k]
            n = self.lengths[k]
            if o < used or n < 0 or o + n > words:
                raise ValueError("damaged recording: robot %d's stream (words %d..%d) lies outside the file's "
                                 "%d words (truncated?)" % (k, o, o + n, words))

    def apply_params(self, params, fields):
        """Set `params`' attributes named by `fields` (Params.FIELDS) from the header."""
        if len(self.params) < len(fields):
            raise ValueError("recording holds %d parameters, this firmware needs %d" % (len(self.params), len(fields)))
        for k in range(len(fields)):
            setattr(params, fields[k], self.params[k])
        return params

    def stream(self, robot):
        """Robot `robot`'s events as an array('i')."""
        words = zeros("i", self.lengths[robot])
        self.f.seek(4 * self.offsets[robot])
        if self.f.readinto(words) != 4 * len(words):
            raise ValueError("damaged recording: robot %d's stream ends early (truncated?)" % robot)
        return words
