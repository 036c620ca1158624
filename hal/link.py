"""`LinkHal`: the HAL contract served from frames received over a link (CAN or serial).

The same class is the HAL of a controller on a hardware-in-the-loop node (its readings come
from the plant, simhost.plant) and of a controller on a laptop driving a physical robot (its
readings come from the robot). It knows nothing of the transport: the node's loop hands it
every received frame with `feed(can_id, data, n)` and sends what `encode_drive` and
`encode_heartbeat` write.

Per tick the plant sends FLOOR, POSE, TRACK and the NEIGHBORS frames of robot `node_id`, then
SYNC(t). `feed` keeps the latest values and the tick (seq = t & 255) each arrived for; on SYNC
it returns EV_SYNC and `complete()` says whether every reading of tick t is in. Keeping the
readings is hal.tracklink.TrackLink's, the base class (all a UART board's main.py loads: lcn
export); this class adds `complete()` and every other frame (`_other`: NMT, the radio, the
transfers), the actuators, the store and the encoders. A frame for
another node is ignored silently (SYNC included: at node 0 it is the plant's, every node's; at
0x080 + k robot k's own, from its body to `lcn bridge`) (a CAN controller's acceptance filter would never pass it up);
a malformed one (wrong length, unknown id, out-of-range value, wrong multiplexer) is counted in
`bad_frames` / `bad_by_error[-code]`, kept in `last_error` and `last_error_id` for the node's
log line, and dropped: it never reaches the firmware and never raises.

The radio (hal.contract's message calls, `has_radio`): `send` copies the message into a fixed
outbox (OUTBOX_SIZE messages) that the node's loop sends as MSG_TX frames after the step, before
its DRIVE (`outbox_frame`); the plant routes them (simhost.radio, the same as in process) and
tells each receiver which messages reach it, before the SYNC of the delivery tick, in one of two
ways. `feed` puts each in a fixed ring inbox of INBOX_SIZE messages; a full inbox keeps what it
holds and counts the arrival (`recv_overflow`), as simhost.radio does.

- Relayed (any line; the plant's choice with radio latency or a point-to-point line): the pair
  MSG_FROM (sender, distance) and MSG_RX (the payload again). A MSG_RX without its MSG_FROM just
  before it is a malformed frame (ERR_MUX): dropped, counted.
- Read off the bus (CAN, latency 0: each node hears every frame, so the payload need not cross
  the bus twice): `feed` keeps the MSG_TX frames of every peer (radio id = node id - 1 below
  `radio_peers`), up to OUTBOX_SIZE a peer, in fixed buffers made here (radio_peers x OUTBOX_SIZE
  x MSG_MAX bytes: 2 KB for 127 peers), and closes a peer's set with its DRIVE (whose tick16 says
  the tick; a DRIVE with no MSG_TX before it empties the set; a MSG_TX after a SYNC the set did
  not begin under starts a new one: a step whose DRIVE never came is forgotten, as the plant
  forgets it). Then one MSG_DELIVER (hal.wire) names the messages that reach this node: a rank
  mask over this node's NEIGHBORS set of the send tick (the distance: the radio's distance is
  sensor E's at the send tick, the same floored mm) and one who byte per message (sender | index
  << 7) in rank order. A MSG_DELIVER that names a message this node did not hear, or a rank its
  set does not have (or a set already overwritten by the next tick's), is a malformed frame
  (ERR_MUX, ERR_RANGE): dropped whole, counted, nothing half-delivered. Its messages enter the
  inbox in (sender, index) order, the simulator's. A board with acceptance filters must pass
  MSG_TX (0x400-0x47F) and DRIVE (0x380-0x3FF) of every node for this. A receiver of one or two
  messages gets TRACK_DELIVER in TRACK's place instead: TRACK's values and the same mask and who
  bytes after them, checked alike (a bad one drops the frame whole, its TRACK with it).

Checks a real board would not make, the same as SimHal's, so that a controller behaves the same
on every host: `drive` refuses non-integers, `led` refuses the host-reserved fault colour,
`store_write` refuses more than the store's capacity. `drive` saturates at the limits the
plant's configuration gives (v_limit mm/s, w_limit mrad/s).

MicroPython-compatible: imports only hal; no allocation in `feed`, the HAL calls or the
encoders (buffers are sized at construction).
"""

from hal import wire
from hal.base import Hal
from hal.compat import const, zeros
from hal.contract import INBOX_SIZE, MSG_MAX, OUTBOX_SIZE
from hal.palette import LED_COUNT, LED_FAULT
from hal.tracklink import EV_BAD, EV_NONE, EV_SYNC, TrackLink, xorshift16  # noqa: F401  (re-exported)

EV_NMT = const(2)  # a network command for this node: see nmt_command
EV_XFER_BEGIN = const(3)  # XFER BEGIN for this node: values in `xv` (kind, length, crc_lo, crc_hi)
EV_XFER_DATA = const(4)  # XFER DATA for this node: values in `xv` (seq, 6 bytes)
EV_XFER_UPLOAD = const(5)  # the host asks for this node's store (kind in xv[0])

# HEARTBEAT status values (the catalog's)
HB_BOOT = wire.STATUS_BOOT
HB_READY = wire.STATUS_READY
HB_RUNNING = wire.STATUS_RUNNING
HB_FAULT = wire.STATUS_FAULT
HB_STOPPED = wire.STATUS_STOPPED


class LinkHal(TrackLink, Hal):
    """HAL of robot `node_id` (1..127), fed by frames: the tracker's readings (TrackLink) and the rest.

    :param node_id: this node's id on the wire (robot index + 1).
    :param neighbor_capacity: most neighbour distances kept per tick (more are counted, not kept).
    :param store_capacity: bytes of non-volatile store.
    :param rand: a function returning 16 random bits; None: a seeded xorshift16.
    :param radio_peers: peers (radio ids 0..radio_peers-1) whose MSG_TX frames are kept off the bus
        for MSG_DELIVER; OUTBOX_SIZE x MSG_MAX + 4 bytes each.
    """

    has_radio = True

    def __init__(self, node_id, neighbor_capacity=32, store_capacity=4096, rand=None, radio_peers=wire.NODE_MAX):
        TrackLink.__init__(self, node_id, neighbor_capacity)
        self.xv = self.v
        self.nmt_command = 0
        # actuators
        self.v_limit = 32767
        self.w_limit = 32767
        self.cmd_v = 0
        self.cmd_w = 0
        self.cmd_led = 0
        # store
        self.store = bytearray(store_capacity)
        self.store_len = 0
        self.store_capacity = store_capacity
        # rand
        self._rand = rand
        self._xs = (node_id * 40503) & 0xFFFF or 1
        # radio: a ring inbox and the step's outbox, MSG_MAX bytes a slot
        self.in_data = bytearray(INBOX_SIZE * MSG_MAX)
        self.in_len = zeros("B", INBOX_SIZE)
        self.in_from = zeros("B", INBOX_SIZE)
        self.in_dist = zeros("H", INBOX_SIZE)
        self.in_head = 0
        self.in_count = 0
        self.overflow = 0
        self.hdr_from = -1  # the MSG_FROM waiting for its MSG_RX (-1: none)
        self.hdr_dist = 0
        self.rx_from = -1
        self.rx_dist = -1
        self.out_data = bytearray(OUTBOX_SIZE * MSG_MAX)
        self.out_len = zeros("B", OUTBOX_SIZE)
        self.out_count = 0
        self.radio_frames = 0  # MSG_FROM, MSG_RX, MSG_DELIVER and TRACK_DELIVER frames taken
        # radio off the bus: each peer's MSG_TX frames of its last step, closed by its DRIVE
        self.radio_peers = radio_peers
        self.peer_data = bytearray(radio_peers * OUTBOX_SIZE * MSG_MAX)
        self.peer_len = zeros("B", radio_peers * OUTBOX_SIZE)
        self.peer_count = zeros("B", radio_peers)
        self.peer_closed = zeros("B", radio_peers)  # 1: its DRIVE came; peer_tick is the step's tick16
        self.peer_tick = zeros("H", radio_peers)
        self.peer_open = zeros("H", radio_peers)  # tick16 of the SYNC a peer's open set began under
        self.dl_key = zeros("H", wire.DELIVER_MAX)  # a MSG_DELIVER's messages: sender << 1 | index
        self.dl_rank = zeros("B", wire.DELIVER_MAX)

    # -- frames in ---------------------------------------------------------------------

    def feed(self, can_id, data, n):
        """TrackLink's, except that another robot's own SYNC (0x080 + its node id, sent by its body
        to `lcn bridge --robot-ids`) is not this node's tick: ignored, as every frame for another
        node is. (Here, not in TrackLink: a board's main.py steps on its own clock and never asks.)"""
        if can_id & 0x780 == wire.SYNC and can_id & 0x7F and can_id & 0x7F != self.node_id:
            return EV_NONE
        return TrackLink.feed(self, can_id, data, n)

    def _other(self, m, can_id, data, n):
        """Every frame but SYNC and this node's FLOOR, POSE, TRACK and NEIGHBORS (TrackLink's)."""
        if m == wire.M_NMT:
            r = wire.decode(m, data, n, self.v)
            if r < 0:
                return self._bad(r, can_id)
            if self.v[1] != 0 and self.v[1] != self.node_id:
                return EV_NONE
            self.nmt_command = self.v[0]
            return EV_NMT
        node = can_id & 0x7F
        if node != self.node_id:
            if m == wire.M_MSG_TX or m == wire.M_DRIVE:
                self._peer_frame(m, node - 1, data, n)
            return EV_NONE
        if m == wire.M_DRIVE or m == wire.M_HEARTBEAT or m == wire.M_MSG_TX or wire.function_of(can_id) == wire.XFER_TX:
            return EV_NONE  # our own kind of traffic echoed back, or another host's
        r = wire.decode(m, data, n, self.v)
        if r < 0:
            return self._bad(r, can_id)
        v = self.v
        if m == wire.M_MSG_FROM:
            self.radio_frames += 1
            self.hdr_from = v[0]
            self.hdr_dist = v[1]
        elif m == wire.M_MSG_RX:
            if self.hdr_from < 0:
                return self._bad(wire.ERR_MUX, can_id)  # a message without its sender
            self.radio_frames += 1
            sender = self.hdr_from
            self.hdr_from = -1
            self._arrive(sender, self.hdr_dist, data, 0, n)
        elif m == wire.M_MSG_DELIVER:
            r = self._deliver(data, 0, n)
            if r < 0:
                return self._bad(r, can_id)
            self.radio_frames += 1
        elif m == wire.M_TRACK_DELIVER:
            r = self._deliver(data, wire.TRACK_DELIVER_MASK, n)  # after TRACK's 5 bytes
            if r < 0:
                return self._bad(r, can_id)  # dropped whole: its TRACK too (the tick is incomplete)
            self.radio_frames += 1
            self.cluster_size_v = v[1]
            self.coverage_v = v[2]
            self.seq[2] = v[0]  # TRACK
        elif m == wire.M_XFER_BEGIN:
            return EV_XFER_BEGIN
        elif m == wire.M_XFER_DATA:
            return EV_XFER_DATA
        elif m == wire.M_XFER_UPLOAD:
            return EV_XFER_UPLOAD
        return EV_NONE

    def _peer_frame(self, m, k, data, n):
        """A peer's MSG_TX or DRIVE heard on the bus (radio id k): keep its step's messages."""
        if k >= self.radio_peers:
            return
        if m == wire.M_DRIVE:
            if n != 8:
                return  # the plant counts a malformed DRIVE; here it closes nothing
            if self.peer_closed[k]:
                self.peer_count[k] = 0  # a step that sent nothing
            self.peer_closed[k] = 1
            self.peer_tick[k] = data[6] | (data[7] << 8)
            return
        if n < 1 or n > MSG_MAX:
            return
        t16 = self.sync_tick & 0xFFFF
        if self.peer_closed[k] or self.peer_open[k] != t16:
            self.peer_closed[k] = 0  # a new step's first message (or an old one's whose DRIVE never came)
            self.peer_count[k] = 0
            self.peer_open[k] = t16
        c = self.peer_count[k]
        if c >= OUTBOX_SIZE:
            return  # past its outbox: the plant's radio refuses it too
        self.peer_count[k] = c + 1
        slot = k * OUTBOX_SIZE + c
        self.peer_len[slot] = n
        d = self.peer_data
        o = slot * MSG_MAX
        for i in range(n):
            d[o + i] = data[i]

    def _deliver(self, data, off, n):
        """A MSG_DELIVER's mask and who bytes (data[off:n]; off 5 in a TRACK_DELIVER): check every
        message they name, then put them in the inbox; its count or an error code (nothing
        delivered then)."""
        if n < off + 2:
            return wire.ERR_LENGTH
        s = self.sync_tick & 255
        if self.seq[3] != s or self.nb_seq != s:  # NEIGHBORS
            return wire.ERR_RANGE  # the send tick's neighbour set is not here (or no longer whole)
        cap = self.nb_count if self.nb_count < len(self.nb) else len(self.nb)
        t16 = self.sync_tick & 0xFFFF
        mask = data[off]
        rank = -1
        prev = -1
        count = 0
        for i in range(off + 1, n):
            b = data[i]
            k = b & 0x7F
            if k != prev:
                rank += 1
                while rank < wire.DELIVER_RANKS and not (mask >> rank) & 1:
                    rank += 1
                if rank >= wire.DELIVER_RANKS or rank >= cap:
                    return wire.ERR_RANGE  # more senders than the mask names, or a rank past my set
                prev = k
            elif b <= data[i - 1]:
                return wire.ERR_RANGE  # one sender's two messages: index 0, then 1
            idx = b >> 7
            if (k >= self.radio_peers or not self.peer_closed[k] or self.peer_tick[k] != t16
                    or idx >= self.peer_count[k]):
                return wire.ERR_MUX  # a message this node did not hear
            self.dl_key[count] = (k << 1) | idx
            self.dl_rank[count] = rank
            count += 1
        if mask >> (rank + 1):
            return wire.ERR_RANGE  # the mask names more senders than the frame has
        key = self.dl_key
        rk = self.dl_rank
        for i in range(1, count):  # the inbox's order: (sender, index); insertion sort, in place
            a = key[i]
            r = rk[i]
            j = i - 1
            while j >= 0 and key[j] > a:
                key[j + 1] = key[j]
                rk[j + 1] = rk[j]
                j -= 1
            key[j + 1] = a
            rk[j + 1] = r
        for i in range(count):
            a = key[i]
            slot = (a >> 1) * OUTBOX_SIZE + (a & 1)
            self._arrive(a >> 1, self.nb[rk[i]], self.peer_data, slot * MSG_MAX, self.peer_len[slot])
        return count

    def _arrive(self, sender, dist, data, off, n):
        if self.in_count >= INBOX_SIZE:
            if self.overflow < 0x3FFFFFFF:
                self.overflow += 1
            return
        slot = self.in_head + self.in_count
        if slot >= INBOX_SIZE:
            slot -= INBOX_SIZE
        self.in_count += 1
        self.in_len[slot] = n
        self.in_from[slot] = sender
        self.in_dist[slot] = dist
        d = self.in_data
        o = slot * MSG_MAX
        for k in range(n):
            d[o + k] = data[off + k]

    def reset_radio(self):
        """Power-on state of the radio: inbox and outbox empty, no overflow counted."""
        self.in_head = 0
        self.in_count = 0
        self.overflow = 0
        self.hdr_from = -1
        self.rx_from = -1
        self.rx_dist = -1
        self.out_count = 0
        for k in range(self.radio_peers):
            self.peer_count[k] = 0
            self.peer_closed[k] = 0

    def outbox_frame(self, k, buf):
        """Message k of the step's outbox into buf; its length (MSG_TX's DLC)."""
        n = self.out_len[k]
        d = self.out_data
        o = k * MSG_MAX
        for m in range(n):
            buf[m] = d[o + m]
        return n

    def complete(self):
        """1 when every reading of the SYNC's tick has arrived."""
        s = self.sync_tick & 255
        seq = self.seq  # FLOOR, POSE, TRACK, NEIGHBORS
        if seq[0] == s and seq[1] == s and seq[2] == s and seq[3] == s:
            return 1
        return 0

    def begin_step(self):
        """Make the SYNC's tick the one firmware sees in ticks(); empty the outbox."""
        self.tick = self.sync_tick
        self.out_count = 0

    # -- frames out --------------------------------------------------------------------

    def encode_drive(self, buf, state):
        """DRIVE for the tick just stepped into buf; its length."""
        v = self.v
        v[0] = self.cmd_v
        v[1] = self.cmd_w
        v[2] = self.cmd_led
        v[3] = state & 0xFF
        v[4] = self.tick & 0xFFFF
        return wire.encode(wire.M_DRIVE, v, buf)

    def encode_fault_drive(self, buf):
        """DRIVE of a robot whose firmware faulted: stopped, fault colour, state 255."""
        v = self.v
        v[0] = 0
        v[1] = 0
        v[2] = LED_FAULT
        v[3] = 255
        v[4] = self.tick & 0xFFFF
        return wire.encode(wire.M_DRIVE, v, buf)

    def encode_heartbeat(self, buf, status, code):
        v = self.v
        v[0] = status
        v[1] = code & 0xFF
        v[2] = self.tick if self.tick >= 0 else 0
        return wire.encode(wire.M_HEARTBEAT, v, buf)

    # -- the HAL contract --------------------------------------------------------------

    def rand(self):
        if self._rand is not None:
            return self._rand()
        self._xs = xorshift16(self._xs)
        return self._xs

    def drive(self, v, w):
        if type(v) is not int or type(w) is not int:
            raise TypeError("drive(v, w) takes ints (mm/s, mrad/s)")
        lim = self.v_limit
        self.cmd_v = lim if v > lim else (-lim if v < -lim else v)
        lim = self.w_limit
        self.cmd_w = lim if w > lim else (-lim if w < -lim else w)

    def led(self, color):
        if type(color) is not int or color < 0 or color >= LED_COUNT or color == LED_FAULT:
            raise ValueError("led(): palette index 0..6 (7 is the host's fault colour)")
        self.cmd_led = color

    def send(self, buf, n):
        if type(n) is not int or n < 1 or n > MSG_MAX:
            raise ValueError("send(buf, n): n is the message's length, 1..8 bytes")
        if len(buf) < n:
            raise ValueError("send(buf, n): the buffer holds fewer than n bytes")
        k = self.out_count
        if k >= OUTBOX_SIZE:
            return 0
        self.out_count = k + 1
        self.out_len[k] = n
        d = self.out_data
        o = k * MSG_MAX
        for m in range(n):
            d[o + m] = buf[m]
        return 1

    def recv(self, buf):
        if len(buf) < MSG_MAX:
            raise ValueError("recv(buf): the buffer holds fewer than 8 bytes; make it bytearray(8) at boot")
        if self.in_count == 0:
            self.rx_from = -1
            self.rx_dist = -1
            return 0
        slot = self.in_head
        self.in_head = slot + 1 if slot + 1 < INBOX_SIZE else 0
        self.in_count -= 1
        n = self.in_len[slot]
        self.rx_from = self.in_from[slot]
        self.rx_dist = self.in_dist[slot]
        d = self.in_data
        o = slot * MSG_MAX
        for m in range(n):
            buf[m] = d[o + m]
        return n

    def recv_from(self):
        return self.rx_from

    def recv_distance(self):
        return self.rx_dist

    def recv_overflow(self):
        return self.overflow

    def radio_id(self):
        return self.node_id - 1

    def store_read(self, buf):
        n = len(buf)
        if n > self.store_len:
            n = self.store_len
        s = self.store
        for k in range(n):
            buf[k] = s[k]
        return n

    def store_write(self, buf):
        n = len(buf)
        if n > self.store_capacity:
            raise ValueError("store_write: more bytes than the store holds")
        s = self.store
        for k in range(n):
            s[k] = buf[k]
        self.store_len = n
        return n

    def set_store(self, src, n):
        """The host's store image (a KIND_STORE transfer): what store_read serves from now."""
        if n > self.store_capacity:
            return 0
        s = self.store
        for k in range(n):
            s[k] = src[k]
        self.store_len = n
        return 1
