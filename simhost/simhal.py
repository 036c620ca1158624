"""`SimHal`: the HAL contract served by the simulator to one robot's firmware.

Readings come from the tick's `SensorFrame` (computed for all robots at once); commands go into
the simulator's command lists, which the world applies after every robot has stepped. The
simulator has an arena tracker, so `has_pose` and `has_tracker` are true, and a radio
(`simhost.radio.Radio`, shared by every robot of one simulation), so `has_radio` is true.

Checks a real board would not make, so that firmware bugs surface in simulation: `drive` and
`led` refuse non-integers (a float in firmware is a bug on a board without an FPU), `led`
refuses the host-reserved fault colour, `store_write` refuses more than the store's capacity,
`send` refuses a length outside 1..MSG_MAX (or beyond the buffer), `recv` a buffer shorter than
MSG_MAX.

`rand()`: each robot owns a PCG64 stream seeded from SeedSequence(trial seed, spawn key
(1, robot id)), whose numbers are those of `Generator.integers(0, 65536, dtype=uint32)` on it
(`RandStream`); blocks of 32 values, doubling to 1,024 (the block size does not change the
sequence). Same seed and id -> the same numbers in every process.

Compiled too: `make compiled` (tools/compiled.py) compiles this module with the firmware, so
that compiled firmware calls native methods (simhost/firmware_path.py loads the build). Hence the
`Any` on the frame's lists and rows below: mypyc would otherwise unbox every reading into a C
integer and box it again for the caller (a new int object for each value above 256), where a
reading only passes through here (floor() took 145 ns compiled with its readings typed as ints,
112 as they are); interpreted, the annotations cost nothing. A HAL call from compiled code,
interpreted -> compiled SimHal (ns, best of 3 interleaved runs of 7 x 200,000 calls, 64 robots):
floor 136 -> 112, neighbors (3 distances) 329 -> 157, cluster_size 43 -> 31, obstacle 44 -> 32,
drive 123 -> 31, led 62 -> 41, ticks 33 -> 19, rand 186 -> 96.

Must not import tools or firmware.
"""

from __future__ import annotations

import sys
from array import array
from typing import Any

import numpy as np

from hal.contract import MSG_MAX, Hal
from hal.palette import LED_COUNT, LED_FAULT
from simhost.radio import Radio
from simhost.sensors import SensorFrame

#: rand()'s first block and its largest: a robot that draws a few numbers in a short run (a
#: 512-robot swarm draws some six each in 400 ticks) pays for a small block, one that draws
#: thousands for few large ones.
_RAND_FIRST, _RAND_BLOCK = 32, 1024
_LITTLE_ENDIAN = sys.byteorder == "little"
STORE_CAPACITY = 4096  # bytes of non-volatile storage per simulated robot


def robot_rng(seed: int, robot_id: int) -> np.random.Generator:
    """The generator behind robot `robot_id`'s rand() in a trial with `seed`."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(1, robot_id))))


def _raw_block(bits: Any, count: int) -> memoryview:
    """The next `count` (even) values of `Generator.integers(0, 65536, dtype=np.uint32)` over
    the bit generator `bits`, as a memoryview of format "H", from its raw 64-bit outputs.

    What numpy does for that call: each value takes one 32-bit draw, the low half of a 64-bit
    output, then its high half (PCG64's next_uint32); a range of 2**16 never rejects in
    Lemire's method, so the value is the draw's top 16 bits: on a little-endian machine the
    odd 16-bit words of the outputs, viewed without a copy. Raw outputs skip the Generator's
    per-call cost (0.8 against 7.4 us for a block of 32 and of 1,024 from the Generator; CPU
    time, best of 5 x 5,000); `RAW_RAND` checks the equality at import. The bit generator must
    never have handed out half of an output (nothing but this draws from it)."""
    raw = bits.random_raw(count // 2)
    if _LITTLE_ENDIAN:
        return memoryview(raw).cast("B").cast("H")[1::2]
    out = np.empty(count, dtype=np.uint16)
    np.right_shift(raw, 16, out=out[0::2], casting="unsafe")  # the low half's top 16 bits
    np.right_shift(raw, 48, out=out[1::2], casting="unsafe")  # the high half's
    block = array("H")
    block.frombytes(out.tobytes())
    return memoryview(block)


def _raw_rand_matches() -> bool:
    """Whether `_raw_block` gives `Generator.integers`' numbers (probed on one stream, in the
    block sizes RandStream uses)."""
    want = robot_rng(12345, 7).integers(0, 65536, size=2 * _RAND_FIRST + 4 * _RAND_FIRST, dtype=np.uint32)
    bits = robot_rng(12345, 7).bit_generator
    got = _raw_block(bits, 2 * _RAND_FIRST).tolist() + _raw_block(bits, 4 * _RAND_FIRST).tolist()
    return got == want.tolist()


#: numpy draws rand()'s numbers as `_raw_block` does; else RandStream calls Generator.integers.
RAW_RAND = _raw_rand_matches()


class RandStream:
    """rand() of robot `index` in a trial with `seed`: uniform 0..65535, the numbers of
    `robot_rng(seed, index).integers(0, 65536, dtype=np.uint32)`, drawn in blocks of 32 doubling
    up to _RAND_BLOCK (through `_raw_block` where `RAW_RAND` holds). The one stream both the
    simulator's HAL and a HIL node (simhost.node) use, so a robot draws the same numbers in
    every host.

    Drawn as uint32 (the stream depends on the dtype), kept as 16-bit words (a view of the raw
    outputs, or an array): one object a robot for the garbage collector to visit, where 4,096
    robots' lists of 1,024 ints were millions of items to walk at every full collection.
    """

    __slots__ = ("_rng", "_block", "_pos", "_next")

    def __init__(self, seed: int, index: int) -> None:
        self._rng = robot_rng(seed, index)
        self._block = memoryview(array("H"))
        self._pos = 0
        self._next = _RAND_FIRST

    def __call__(self) -> int:
        if self._pos >= len(self._block):
            count = self._next
            if RAW_RAND:
                block = _raw_block(self._rng.bit_generator, count)
            else:
                drawn = array("H")
                drawn.frombytes(self._rng.integers(0, 65536, size=count, dtype=np.uint32).astype(np.ushort).tobytes())
                block = memoryview(drawn)
            self._block = block
            self._pos = 0
            self._next = count * 2 if count < _RAND_BLOCK else _RAND_BLOCK
        value = self._block[self._pos]
        self._pos += 1
        return value


class SimClock:
    """The tick counter shared by every SimHal of one simulation."""

    __slots__ = ("tick",)

    def __init__(self) -> None:
        self.tick = 0


class SimHal(Hal):
    """HAL of robot `index` in a simulation.

    :param index: the robot's index (0-based, the order of the world's bodies).
    :param clock: shared tick counter.
    :param cmd_v, cmd_w, cmd_led: the simulator's command lists (mm/s, mrad/s, palette index).
    :param v_limit, w_limit: the motors' saturation, mm/s and mrad/s.
    :param seed: trial seed for rand().
    :param radio: the simulation's radio (every robot's inbox); None gives this robot a radio
        of its own, which delivers nothing (a HAL tested alone).
    """

    has_pose = True
    has_tracker = True
    has_radio = True

    def __init__(
        self,
        index: int,
        clock: SimClock,
        cmd_v: list[int],
        cmd_w: list[int],
        cmd_led: list[int],
        v_limit: int,
        w_limit: int,
        seed: int,
        store: bytearray | None = None,
        radio: Radio | None = None,
    ) -> None:
        self.index = index
        self._k3 = 3 * index  # robot index's first floor reading in frame.floor
        self._clock = clock
        self._cmd_v = cmd_v
        self._cmd_w = cmd_w
        self._cmd_led = cmd_led
        self._v_limit = int(v_limit)
        self._w_limit = int(w_limit)
        self._rand = RandStream(seed, index)
        # A SensorFrame (compiled with this module: a HAL call reads the frame's lists natively).
        self.frame: SensorFrame = SensorFrame()
        self.store = store if store is not None else bytearray()
        self.store_capacity = STORE_CAPACITY
        self.radio = radio if radio is not None else Radio(index + 1, seed)
        self._inbox = self.radio.inbox[index]
        self._from = -1
        self._dist = -1
        # floor() and neighbors(): the firmware's buffer of the last call and what to write it
        # through (`_writer`).
        self._floor_buf: object = None
        self._floor_out: Any = None
        self._nb_buf: object = None
        self._nb_out: Any = None

    # -- sensors -----------------------------------------------------------------------

    def floor(self, buf3) -> int:
        rd: list[Any] = self.frame.floor
        k = self._k3
        if buf3 is self._floor_buf:  # every tick but the first: the firmware keeps its buffer
            out = self._floor_out
        else:
            out = self._floor_out = _writer(buf3)
            self._floor_buf = buf3
        if isinstance(out, list):  # the compiled firmware's buffer (tools.compiled.list_buffers)
            # Typed, the stores are native list stores, not generic item assignments.
            lst: list[Any] = out
            lst[0] = rd[k]
            lst[1] = rd[k + 1]
            lst[2] = rd[k + 2]
            return 3
        out[0] = rd[k]
        out[1] = rd[k + 1]
        out[2] = rd[k + 2]
        return 3

    def obstacle(self) -> int:
        bits: list[Any] = self.frame.obstacle
        return bits[self.index]

    def neighbors(self, buf) -> int:
        f = self.frame
        k = self.index
        counts: list[Any] = f.nb_count
        n: int = counts[k]
        if not n:
            return 0
        cap = len(buf)
        if n > cap:
            n = cap
        starts: list[Any] = f.nb_start
        s: int = starts[k]
        dist: list[Any] = f.nb_dist
        if buf is self._nb_buf:
            out = self._nb_out
        else:
            out = self._nb_out = _writer(buf)
            self._nb_buf = buf
        if n == 1:
            out[0] = dist[s]
            return 1
        for m in range(n):
            out[m] = dist[s + m]
        return n

    def cluster_size(self) -> int:
        sizes: list[Any] = self.frame.cluster_size
        return sizes[self.index]

    def cluster_coverage(self) -> int:
        return self.frame.coverage(self.index)

    def pose(self, buf3) -> int:
        rows: list[Any] = self.frame.pose
        row: tuple[Any, Any, Any] = rows[self.index]
        buf3[0], buf3[1], buf3[2] = row
        return 3

    def ticks(self) -> int:
        return self._clock.tick

    def rand(self) -> int:
        return self._rand()

    # -- actuators ---------------------------------------------------------------------

    def drive(self, v, w) -> None:
        if type(v) is not int or type(w) is not int:
            raise TypeError(f"drive(v, w) takes ints (mm/s, mrad/s), got {type(v).__name__}, {type(w).__name__}")
        # Compared as native ints; stored as the very int objects given unless saturated (no
        # new int object for a command above 256).
        vi: int = v
        wi: int = w
        lim = self._v_limit
        if vi > lim:
            v = lim
        elif vi < -lim:
            v = -lim
        lim = self._w_limit
        if wi > lim:
            w = lim
        elif wi < -lim:
            w = -lim
        k = self.index
        cmd_v: list[Any] = self._cmd_v
        cmd_w: list[Any] = self._cmd_w
        cmd_v[k] = v
        cmd_w[k] = w

    def led(self, color) -> None:
        # What led() accepts: 0..LED_COUNT-1 but LED_FAULT (compared, not looked up: native ints).
        if type(color) is not int or not 0 <= color < LED_COUNT or color == LED_FAULT:
            raise ValueError(f"led({color!r}): palette index 0..{LED_COUNT - 1} except {LED_FAULT} (fault, host only)")
        self._cmd_led[self.index] = color

    # -- radio -------------------------------------------------------------------------

    def send(self, buf, n) -> int:
        if type(n) is not int or not 1 <= n <= MSG_MAX:
            raise ValueError(f"send(buf, {n!r}): n is the message's length, 1..{MSG_MAX} bytes")
        if len(buf) < n:
            raise ValueError(f"send(buf, {n}): the buffer holds only {len(buf)} bytes")
        return self.radio.send(self.index, bytes(buf[:n]))

    def recv(self, buf) -> int:
        if len(buf) < MSG_MAX:
            raise ValueError(f"recv(buf): the buffer holds {len(buf)} bytes; make it bytearray({MSG_MAX}) at boot")
        box = self._inbox
        if not box:
            self._from = -1
            self._dist = -1
            return 0
        self._from, self._dist, data = box.popleft()
        n = len(data)
        for m in range(n):
            buf[m] = data[m]
        return n

    def recv_from(self) -> int:
        return self._from

    def recv_distance(self) -> int:
        return self._dist

    def recv_overflow(self) -> int:
        return self.radio.overflow[self.index]

    def radio_id(self) -> int:
        return self.index

    # -- storage -----------------------------------------------------------------------

    def store_read(self, buf) -> int:
        n = min(len(buf), len(self.store))
        buf[:n] = self.store[:n]
        return n

    def store_write(self, buf) -> int:
        if len(buf) > self.store_capacity:
            raise ValueError(f"store_write: {len(buf)} bytes exceed the store's {self.store_capacity}")
        self.store[:] = bytes(buf)
        return len(buf)


def _writer(buf: object) -> Any:
    """What SimHal writes the firmware's buffer `buf` through: a memoryview of it if it is an
    array (an item store then converts the int directly, where array's own store parses it
    with PyArg_Parse: a compiled floor() call 1,283 -> 890 instructions; struct's pack_into
    parses its buffer argument so, 966), else `buf` itself (a
    bytearray, whose stores are direct already, a list, a test's double). The same values land
    in the same buffer either way. The view pins the array's size (an array with an export
    cannot be resized): the firmware allocates its buffers once and never resizes them."""
    if type(buf) is array:
        return memoryview(buf)  # type: ignore[arg-type]
    return buf


def point(hals: list[SimHal], frame: SensorFrame) -> None:
    """Give every HAL of `hals` this tick's frame (a `SensorFrame`). Compiled, one native loop:
    1.2 us a new frame at 512 robots, where an interpreted loop setting the compiled SimHal's
    attribute takes 8.8 (and 4.5 over interpreted SimHals; CPU time, best of 50)."""
    for hal in hals:
        hal.frame = frame


def run_steps(steps: list[Any], start: int, raised: list[Any]) -> int:
    """Call steps[start], steps[start + 1], ... in order (every live robot's bound `step`):
    -1 when all ran, else the index of the one that raised, its exception appended to `raised`
    (the caller stops that robot and goes on from the next). Compiled, the loop is native: 4.5
    against 7.1 us for 512 bound compiled methods called from an interpreted loop (CPU time,
    best of 7 x 3,000)."""
    k = start
    n = len(steps)
    try:
        while k < n:
            steps[k]()
            k += 1
    except Exception as exc:  # a firmware bug: that robot only
        raised.append(exc)
        return k
    return -1
