"""The body side of `lcn bridge`: the I/O loop a robot runs when its brain is a laptop.

The laptop runs the controller (hal.link.LinkHal behind hal.node.Node); the robot is its body,
the Webots remote-control pattern. Each control tick t the robot

1. reads its sensors through its `Board`: floor A, B, C, contact bits, pose, cluster size and
   coverage, neighbour distances;
2. sends FLOOR, POSE, TRACK and its NEIGHBORS frames (seq = t & 255, node = its id), then its
   own SYNC(t) at 0x080 + its node id, the end of *its* readings of tick t (hal.wire's catalog, the
   frames a HIL plant sends; the plant's SYNC is the broadcast at node 0);
3. waits for DRIVE(t) from the brain up to `deadline_ms`, polling its link;
4. applies it (`set_motors`, `set_led`); without one by the deadline it stops its motors (the
   watchdog) and counts the miss; then `wait_tick()` and t + 1.

Radio (a board with `has_radio`): the brain's step sends its messages as MSG_TX frames before its
DRIVE(t); the loop keeps them (OUTBOX_SIZE, the rest dropped as the HAL's outbox would) and, with
DRIVE(t), hands each to `radio_send`; a late DRIVE's messages are dropped with it. What the radio
received since the last tick goes to the brain before SYNC(t), each message as MSG_FROM (sender,
distance) + MSG_RX (payload), in `radio_recv` order: a serial line is point to point, so the
payload crosses it (hal.link, relayed). The brain's inbox keeps and overflows them.

A DRIVE for another tick (the brain answering late) is counted in `late` and dropped. Until the
brain's first DRIVE the robot *holds* (`hold_ms` > 0): motors off, it sends tick 0 again every
`hold_ms` without advancing, so a brain that starts after the robot misses nothing and the run is
the same as the simulator's. `hold_ms=0` streams from the start whatever answers.

Links: `link.send(can_id, buf, n)` transmits one frame and `link.poll(sink)` calls
`sink(can_id, data, n)` for every frame received since the last call and returns how many (it may
block briefly, e.g. a UART's read timeout). `SerialLink` is that over a byte stream with COBS and
CRC-16 framing (hal.framing): a UART, a USB-serial or radio dongle. A CAN board's port gives its
CAN controller the same two methods.

Many robots on one line (a CAN bus, a radio dongle, RS-485 multi-drop): every frame carries
the node id, SYNC included, so one `lcn bridge --robot-ids 1-8` tells each robot's tick end from
the others' and steps that robot's controller alone; each robot keeps its own clock, watchdog
and deadline (a silent one stops itself; the others go on). Before addressed SYNCs a body sent
the broadcast SYNC (0x080): a bridge still takes it as the end of the tick of every robot it
drives, so a body flashed before works with one bridge of one robot. Several bodies in one host
(a simulator, simhost.sim_robot) call `send_readings()` and `send_sync()` each, then
`poll()`/`on_frame()`, `apply()` and `advance()`, which `step()` composes for one robot.

A physical robot of a mixed run (`lcn run --physical 3,5`) runs `FollowLoop` instead: its
firmware is a node elsewhere on the bus (`lcn node`, or a board running hal.link's node) that the
plant feeds with readings computed from the world, and the robot only takes that node's DRIVE off
the line and applies it to its motors; it sends nothing (its pose reaches the plant from a camera
tracker over the plant's UDP input). Without a DRIVE for `deadline_ms` it stops (the watchdog).

MicroPython-compatible: imports only hal; integers only; nothing is allocated per tick once the
loop is constructed (buffers and the bound sink are made in __init__).
"""

from hal import wire
from hal.compat import const, zeros
from hal.contract import MSG_MAX, OUTBOX_SIZE
from hal.framing import MAX_WIRE, FrameDecoder, encode_frame

#: Board.ms() counts milliseconds modulo 2**30, as MicroPython's time.ticks_ms() does on a
#: 32-bit port; the loop takes differences with this mask.
MS_MASK = const(0x3FFFFFFF)
NEIGHBORS_MAX = const(255)  # a NEIGHBORS set counts at most 255 distances (u8)


def wait_got(loop, limit_ms):
    """Poll `loop`'s link (into its bound sink) until its `got` is set or limit_ms has passed on
    its board's clock; return got. (RemoteLoop's and FollowLoop's wait for their DRIVE.)"""
    board = loop.board
    link = loop.link
    sink = loop._sink
    start = board.ms()
    while not loop.got:
        link.poll(sink)
        if ((board.ms() - start) & MS_MASK) >= limit_ms:
            break
    return loop.got


def take_drive(loop, v):
    """A DRIVE's decoded values (v, w, led, state) as `loop`'s command; sets its `got`."""
    loop.cmd_v = v[0]
    loop.cmd_w = v[1]
    loop.cmd_led = v[2]
    loop.state = v[3]
    loop.got = 1


class Board:
    """What a robot's board port implements for `RemoteLoop`; ints in and out, buffers owned by
    the caller, nothing allocated. The simulator's board is simhost.sim_robot.SimBoard.
    """

    #: A board with a radio (robots within 2 r_c hear it) sets this and implements radio_send
    #: and radio_recv; the loop then carries its brain's messages (`lcn bridge --radio`).
    has_radio = False

    def read_floor(self, buf3):
        """Floor light under sensors A (centre), B (left, -45 deg), C (right, +45 deg), each
        0..1023 (a 10-bit ADC; shift a 12-bit one right by 2), into buf3[0..2]. Return 3."""
        raise NotImplementedError("this board has no floor sensors")

    def read_contacts(self):
        """Contact sensor D: bit 0 something within 5 mm of the rim at -45 deg, bit 1 at +45 deg (0..3)."""
        raise NotImplementedError("this board has no contact sensors")

    def read_pose(self, buf3):
        """Position F from the robot's localisation (an overhead tracker, odometry): x mm, y mm
        (0..65535, origin top-left, y down), heading mrad 0..6282, into buf3[0..2]. Return 3.
        A board without localisation writes zeros (only controllers that never use pose()
        then behave)."""
        raise NotImplementedError("this board has no localisation")

    def read_cluster(self, buf2):
        """The arena tracker's (or the comm sensor's) view of my cluster: buf2[0] robots in my
        connected cluster, me included (1..65535), buf2[1] its coverage 0..1024. Return 2."""
        raise NotImplementedError("this board has no cluster information")

    def read_neighbors(self, buf):
        """Comm/range sensor E: centre distances in mm of robots within 2 r_c, nearest first,
        at most len(buf) of them, into buf. Return how many."""
        raise NotImplementedError("this board has no range sensor")

    def radio_send(self, buf, n):
        """Broadcast buf[0:n] (1..8 bytes) to the robots within 2 r_c; 1 sent, 0 refused."""
        raise NotImplementedError("this board has no radio")

    def radio_recv(self, buf, meta2):
        """The next message the radio received (oldest first) into buf (8 bytes), its sender's radio
        id (robot index) and centre distance in mm at the send tick into meta2[0], meta2[1];
        return its length, 0 when none is left."""
        raise NotImplementedError("this board has no radio")

    def set_motors(self, v, w):
        """Drive: v forward mm/s, w turn mrad/s (positive = right); the board saturates at its limits."""
        raise NotImplementedError("this board has no motors")

    def set_led(self, color):
        """Indicator colour, palette index 0..7 (hal.palette; 7: the brain's firmware faulted)."""

    def ms(self):
        """A millisecond counter modulo 2**30 (MicroPython: time.ticks_ms())."""
        raise NotImplementedError("this board has no millisecond clock")

    def wait_tick(self):
        """Return at the start of the next control tick (1 / TICK_HZ after the last one). A real
        board sleeps out the rest of the period; the simulator steps its physics."""


class SerialLink:
    """Catalog frames over a byte stream (hal.framing: COBS, CRC-16, 0x00-delimited).

    :param stream: has `write(buf, n)` (send buf[0:n]) and `readinto(buf)` (the bytes read, 0 or
        None when none came within the stream's own timeout): a MicroPython `machine.UART`
        (`UART(1, 115200, timeout=2)`) as it is; on CPython an adapter (simhost.sim_robot).
    :param rx_size: bytes read per `readinto` call.
    """

    def __init__(self, stream, rx_size=64):
        self.stream = stream
        self.out = bytearray(MAX_WIRE)
        self.rx = bytearray(rx_size)
        self.decoder = FrameDecoder()
        self.sent = 0

    def send(self, can_id, data, n):
        m = encode_frame(can_id, data, n, self.out)
        if m > 0:
            self.stream.write(self.out, m)
            self.sent += 1

    def poll(self, sink):
        n = self.stream.readinto(self.rx)
        if not n:
            return 0
        return self.decoder.feed(self.rx, n, sink)

    def refused(self):
        """Frames refused by the decoder so far (bad CRC, bad COBS, unknown id, wrong length)."""
        return self.decoder.refused()


class RemoteLoop:
    """One robot's body on a link, its brain elsewhere; see the module docstring.

    :param board: the `Board`.
    :param link: `send(can_id, buf, n)` and `poll(sink)` (`SerialLink`, or a CAN port's).
    :param node_id: this robot's id on the wire, 1..127 (robot index + 1; `lcn bridge --robot-id`).
    :param deadline_ms: how long a tick waits for DRIVE(t) before the watchdog stops the motors.
    :param hold_ms: until the brain's first DRIVE, resend tick 0 this often (0: do not hold).
    :param neighbor_capacity: most neighbour distances read per tick (<= 255).
    """

    def __init__(self, board, link, node_id, deadline_ms=100, hold_ms=250, neighbor_capacity=32):
        if node_id < 1 or node_id > wire.NODE_MAX:
            raise ValueError("node_id must be 1..127")
        if neighbor_capacity < 1 or neighbor_capacity > NEIGHBORS_MAX:
            raise ValueError("neighbor_capacity must be 1..255")
        self.board = board
        self.link = link
        self.node_id = node_id
        self.deadline_ms = deadline_ms
        self.hold_ms = hold_ms
        self.holding = 1 if hold_ms > 0 else 0
        self.v = [0] * 8
        self.buf = bytearray(8)
        self.floor = zeros("H", 3)
        self.pose = zeros("H", 3)
        self.cluster = zeros("H", 2)
        self.nb = zeros("H", neighbor_capacity)
        self.id_floor = wire.can_id(wire.FLOOR, node_id)
        self.id_pose = wire.can_id(wire.POSE, node_id)
        self.id_track = wire.can_id(wire.TRACK, node_id)
        self.id_neighbors = wire.can_id(wire.NEIGHBORS, node_id)
        self.id_drive = wire.can_id(wire.DRIVE, node_id)
        self.id_sync = wire.can_id(wire.SYNC, node_id)  # addressed: this robot's readings are complete
        # radio: the brain's messages of this tick, until its DRIVE; one received message
        self.radio = 1 if getattr(board, "has_radio", False) else 0
        self.id_msg_tx = wire.can_id(wire.MSG_TX, node_id)
        self.id_msg_from = wire.can_id(wire.MSG_FROM, node_id)
        self.id_msg_rx = wire.can_id(wire.MSG_RX, node_id)
        self.tx_data = bytearray(OUTBOX_SIZE * MSG_MAX)
        self.tx_len = zeros("B", OUTBOX_SIZE)
        self.tx_count = 0
        self.mbuf = bytearray(MSG_MAX)
        self.meta = zeros("H", 2)
        self.radio_sent = 0  # messages handed to radio_send
        self.radio_forwarded = 0  # messages sent to the brain
        self.tick = 0
        self.got = 0  # DRIVE(tick) has come
        self.cmd_v = 0
        self.cmd_w = 0
        self.cmd_led = 0
        self.state = 0
        # counters
        self.answered = 0  # ticks that got their DRIVE
        self.missed = 0  # ticks stopped by the watchdog
        self.late = 0  # DRIVEs for another tick, dropped
        self.repeats = 0  # tick-0 rounds resent while holding
        self.bad_readings = 0  # board values outside the catalog's ranges (that frame not sent)
        self._sink = self.on_frame  # bound once: poll() allocates nothing

    # -- frames out ------------------------------------------------------------------------

    def _send(self, msg, can_id):
        n = wire.encode(msg, self.v, self.buf)
        if n < 0:
            self.bad_readings += 1
            return
        self.link.send(can_id, self.buf, n)

    def send_readings(self):
        """Read the board and send FLOOR, POSE, TRACK and NEIGHBORS of this tick."""
        board = self.board
        v = self.v
        seq = self.tick & 255
        f = self.floor
        board.read_floor(f)
        v[0] = seq
        v[1] = f[0]
        v[2] = f[1]
        v[3] = f[2]
        v[4] = board.read_contacts()
        self._send(wire.M_FLOOR, self.id_floor)
        p = self.pose
        board.read_pose(p)
        v[0] = seq
        v[1] = p[0]
        v[2] = p[1]
        v[3] = p[2]
        self._send(wire.M_POSE, self.id_pose)
        c = self.cluster
        board.read_cluster(c)
        v[0] = seq
        v[1] = c[0]
        v[2] = c[1]
        self._send(wire.M_TRACK, self.id_track)
        nb = self.nb
        count = board.read_neighbors(nb)
        if count > len(nb):
            count = len(nb)
        for k in range(wire.neighbor_frames(count)):
            first = 2 * k
            v[0] = seq
            v[1] = count
            v[2] = first
            v[3] = nb[first] if first < count else 0
            v[4] = nb[first + 1] if first + 1 < count else 0
            self._send(wire.M_NEIGHBORS, self.id_neighbors)
        if self.radio:
            self._forward_radio()

    def _forward_radio(self):
        """What the radio received since the last tick, to the brain: MSG_FROM + MSG_RX each."""
        board = self.board
        v = self.v
        meta = self.meta
        mbuf = self.mbuf
        while True:
            n = board.radio_recv(mbuf, meta)
            if n <= 0:
                return
            v[0] = meta[0]
            v[1] = meta[1]
            m = wire.encode(wire.M_MSG_FROM, v, self.buf)
            if m < 0 or n > MSG_MAX:
                self.bad_readings += 1
                continue
            self.link.send(self.id_msg_from, self.buf, m)
            self.link.send(self.id_msg_rx, mbuf, n)
            self.radio_forwarded += 1

    def send_sync(self):
        """SYNC(tick) at 0x080 + node id: this robot's readings of this tick are complete."""
        self.v[0] = self.tick
        self._send(wire.M_SYNC, self.id_sync)

    # -- frames in -------------------------------------------------------------------------

    def on_frame(self, can_id, data, n):
        """Take one received frame: DRIVE(tick) for this robot sets the command, its MSG_TX frames
        before it are its messages; the rest is ignored."""
        if can_id == self.id_msg_tx:
            k = self.tx_count
            if self.radio and 1 <= n <= MSG_MAX and k < OUTBOX_SIZE and not self.got:
                self.tx_count = k + 1
                self.tx_len[k] = n
                d = self.tx_data
                o = k * MSG_MAX
                for i in range(n):
                    d[o + i] = data[i]
            return
        if can_id != self.id_drive:
            return
        v = self.v
        if wire.decode(wire.M_DRIVE, data, n, v) < 0:
            return
        if v[4] != self.tick & 0xFFFF:
            self.late += 1
            self.tx_count = 0  # a late answer's messages go with it
            return
        if self.got:
            return  # the same answer twice
        take_drive(self, v)

    def poll(self):
        """Handle what the link has received; return how many frames."""
        return self.link.poll(self._sink)

    def wait_drive(self):
        """Poll until DRIVE(tick) comes, or deadline_ms (hold_ms while holding) has passed; return got."""
        return wait_got(self, self.hold_ms if self.holding else self.deadline_ms)

    # -- actuators and time ------------------------------------------------------------------

    def apply(self):
        """The tick's command to the motors and LED, or stop (the watchdog) without one; return got."""
        if self.got:
            self.board.set_motors(self.cmd_v, self.cmd_w)
            self.board.set_led(self.cmd_led)
            if self.tx_count:
                self._transmit()
            return 1
        self.board.set_motors(0, 0)
        return 0

    def _transmit(self):
        """The answered step's messages, in send order, to the radio."""
        board = self.board
        mbuf = self.mbuf
        d = self.tx_data
        for k in range(self.tx_count):
            n = self.tx_len[k]
            o = k * MSG_MAX
            for i in range(n):
                mbuf[i] = d[o + i]
            self.radio_sent += board.radio_send(mbuf, n)
        self.tx_count = 0

    def advance(self):
        """Count the tick (answered or missed) and move to the next one."""
        self.tx_count = 0  # messages of a step whose DRIVE never came
        if self.got:
            self.answered += 1
        else:
            self.missed += 1
        self.holding = 0
        self.got = 0
        self.tick += 1

    def step(self):
        """One tick of one robot; 1 when it advanced, 0 when it is still holding for its brain."""
        self.send_readings()
        self.send_sync()
        self.wait_drive()
        got = self.apply()
        if self.holding and not got:
            self.repeats += 1
            return 0
        self.advance()
        self.board.wait_tick()
        return 1

    def run(self, ticks=0):
        """Run `ticks` ticks (0: forever)."""
        while ticks == 0 or self.tick < ticks:
            self.step()


class FollowLoop:
    """A physical robot of a mixed run: its node's DRIVE to its motors, nothing sent back.

    The node (robot id `node_id`, fed by the plant) answers each tick with DRIVE(t) at 0x380 +
    node id; this loop, on the same bus or line, takes it off the line and applies it with
    `Board.set_motors` and `Board.set_led`. The DRIVEs pace it (no `wait_tick`: the plant's clock
    is the run's). A DRIVE older than the last one applied (tick16, modulo 2**16) is counted in
    `late` and dropped, the same one again is ignored. No DRIVE within `deadline_ms`: the motors
    stop (the watchdog, counted in `missed` once per silent deadline), and the next DRIVE, of
    whatever tick (the plant may have been restarted), drives them again. The board needs only
    `set_motors`, `set_led` and `ms`.

    A host of several simulated bodies (simhost.stand_in) calls `on_frame()` for each frame, then
    `apply()` or `watchdog()` itself; `step()` composes them for one robot on its own link.

    :param board: the `Board` (its motors, LED and clock).
    :param link: `send(can_id, buf, n)` and `poll(sink)` (only poll is used: it sends nothing).
    :param node_id: the robot's id, 1..127: its node's, whose DRIVE it follows.
    :param deadline_ms: silence after which the motors stop.
    """

    def __init__(self, board, link, node_id, deadline_ms=100):
        if node_id < 1 or node_id > wire.NODE_MAX:
            raise ValueError("node_id must be 1..127")
        self.board = board
        self.link = link
        self.node_id = node_id
        self.deadline_ms = deadline_ms
        self.id_drive = wire.can_id(wire.DRIVE, node_id)
        self.v = [0] * 8
        self.got = 0  # a fresh DRIVE waits to be applied
        self.synced = 0  # tick16 holds the last DRIVE's tick (0: take any tick next)
        self.tick16 = 0  # the tick (& 0xFFFF) of the last DRIVE taken
        self.cmd_v = 0
        self.cmd_w = 0
        self.cmd_led = 0
        self.state = 0
        self.stopped = 1  # the motors are off (at start, and after the watchdog)
        # counters
        self.answered = 0  # DRIVEs applied
        self.missed = 0  # deadlines passed without one (the watchdog)
        self.late = 0  # DRIVEs older than the last one taken, dropped
        self._sink = self.on_frame  # bound once: poll() allocates nothing

    def on_frame(self, can_id, data, n):
        """Take one received frame: a DRIVE of this robot newer than the last one becomes the
        command (`got`); the rest (other robots', readings, SYNC) is ignored."""
        if can_id != self.id_drive:
            return
        v = self.v
        if wire.decode(wire.M_DRIVE, data, n, v) < 0:
            return
        t16 = v[4]
        if self.synced:
            d = (t16 - self.tick16) & 0xFFFF
            if d == 0:
                return  # the same answer twice
            if d >= 0x8000:
                self.late += 1
                return
        self.synced = 1
        self.tick16 = t16
        take_drive(self, v)

    def poll(self):
        """Handle what the link has received; return how many frames."""
        return self.link.poll(self._sink)

    def wait_drive(self):
        """Poll until a fresh DRIVE comes or deadline_ms has passed; return got."""
        return wait_got(self, self.deadline_ms)

    def apply(self):
        """The fresh DRIVE to the motors and LED; 1, or 0 (nothing done) without one."""
        if not self.got:
            return 0
        self.got = 0
        self.stopped = 0
        self.answered += 1
        self.board.set_motors(self.cmd_v, self.cmd_w)
        self.board.set_led(self.cmd_led)
        return 1

    def watchdog(self):
        """No DRIVE in time: stop the motors, count it, and take the next DRIVE of any tick."""
        self.missed += 1
        self.stopped = 1
        self.synced = 0
        self.board.set_motors(0, 0)

    def step(self):
        """Wait for the next DRIVE (up to deadline_ms) and apply it, or stop; return 1 if applied."""
        if self.wait_drive():
            return self.apply()
        self.watchdog()
        return 0

    def run(self, steps=0):
        """Follow `steps` deadlines or DRIVEs (0: forever)."""
        k = 0
        while steps == 0 or k < steps:
            self.step()
            k += 1
