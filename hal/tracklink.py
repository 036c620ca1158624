"""`TrackLink`: the tracker's readings of one robot, kept from the frames that carry them.

What a robot cannot sense itself comes from the arena tracker as catalog frames (hal.wire), over
CAN or a serial line (hal.framing): per tick FLOOR, POSE, TRACK and the NEIGHBORS frames of robot
`node_id`, then SYNC(t). `feed(can_id, data, n)` keeps the latest values and the tick (seq = t &
255) each arrived for (`seq`: FLOOR, POSE, TRACK, NEIGHBORS at 0..3; one array rather than four
attributes, whose names would be RAM on a board), and serves them through
the HAL calls `floor`, `obstacle`, `neighbors`, `cluster_size`, `cluster_coverage` and `pose`; on
SYNC it returns EV_SYNC (a bus node's LinkHal then asks `complete()` whether every reading of tick
t is in; a board steps on its own clock). A malformed frame (wrong length, unknown id, out-of-range
value) is counted in `bad_frames` / `bad_by_error[-code]`, kept in `last_error` and
`last_error_id`, and dropped: it never reaches the firmware and never raises.

This is all a board on a UART needs (lcn export's main.py: its own sensors and motors, the
tracker's readings from here). Every other frame goes to `_other`, which ignores it here;
hal.link.LinkHal, the HAL of a node on a bus, extends it with the radio, the network commands,
the transfers, the actuators and the store. Kept apart so that a board does not load that code:
on MicroPython a module loaded from the file system keeps its bytecode and names on the heap.

MicroPython-compatible: imports only hal; no allocation in `feed` or the HAL calls (buffers are
sized at construction).
"""

from hal import wire_rx as wire
from hal.compat import const, zeros

EV_NONE = const(0)  # nothing for this node (another node's frame, or a reading stored)
EV_SYNC = const(1)  # SYNC(t): step now if complete()
EV_BAD = const(6)  # a malformed frame was dropped (see last_error)


def xorshift16(state):
    """Next state of a 16-bit xorshift (period 65,535; never 0): rand() for a board without one."""
    state ^= (state << 7) & 0xFFFF
    state ^= state >> 9
    state ^= (state << 8) & 0xFFFF
    return state


class TrackLink:
    """The tracker's readings for robot `node_id` (1..127), fed by frames.

    Not a `Hal` itself (hal.base stays off a board): LinkHal adds the base, a board's BoardHal wraps it.

    :param node_id: this node's id on the wire (robot index + 1).
    :param neighbor_capacity: most neighbour distances kept per tick (more are counted, not kept).
    """

    has_pose = True
    has_tracker = True

    def __init__(self, node_id, neighbor_capacity=32):
        self.node_id = node_id
        self.v = [0] * 8  # decoded values of the frame being fed
        self.floor_v = zeros("H", 3)
        self.obstacle_v = 0
        self.pose_v = zeros("H", 3)
        self.cluster_size_v = 1
        self.coverage_v = 0
        self.nb = zeros("H", neighbor_capacity if neighbor_capacity > 0 else 1)
        self.nb_count = 0
        self.nb_frames = 0  # NEIGHBORS frames received for the set being assembled
        self.nb_seq = -1
        # which readings arrived for which tick: FLOOR, POSE, TRACK, NEIGHBORS (set when the
        # neighbour set of a tick is complete); -1 before the first
        self.seq = zeros("h", 4)
        for k in range(4):
            self.seq[k] = -1
        self.tick = 0  # the tick being stepped (SYNC's)
        self.sync_tick = -1
        # malformed-frame accounting
        self.bad_frames = 0
        self.bad_by_error = [0] * 5
        self.last_error = 0
        self.last_error_id = 0

    # -- frames in ---------------------------------------------------------------------

    def feed(self, can_id, data, n):
        """Take one received frame; return an EV_* code."""
        m = wire.classify(can_id, data, n) if can_id <= 0x7FF else wire.ERR_UNKNOWN
        if m < 0:
            return self._bad(m, can_id)
        if m == wire.M_SYNC:
            r = wire.decode(m, data, n, self.v)
            if r < 0:
                return self._bad(r, can_id)
            self.sync_tick = self.v[0]
            return EV_SYNC
        if m < wire.M_FLOOR or m > wire.M_NEIGHBORS or can_id & 0x7F != self.node_id:
            return self._other(m, can_id, data, n)
        v = self.v
        r = wire.decode(m, data, n, v)
        if r < 0:
            return self._bad(r, can_id)
        if m == wire.M_FLOOR:
            self.floor_v[0] = v[1]
            self.floor_v[1] = v[2]
            self.floor_v[2] = v[3]
            self.obstacle_v = v[4]
            self.seq[0] = v[0]  # FLOOR
        elif m == wire.M_POSE:
            self.pose_v[0] = v[1]
            self.pose_v[1] = v[2]
            self.pose_v[2] = v[3]
            self.seq[1] = v[0]  # POSE
        elif m == wire.M_TRACK:
            self.cluster_size_v = v[1]
            self.coverage_v = v[2]
            self.seq[2] = v[0]  # TRACK
        else:  # NEIGHBORS: one frame of the set, two distances (inline: a method's name is heap on a board)
            seq = v[0]
            count = v[1]
            first = v[2]
            if first == 0:
                self.nb_seq = seq
                self.nb_count = count
                self.nb_frames = 0
            elif seq != self.nb_seq or count != self.nb_count or first != 2 * self.nb_frames:
                self.nb_seq = -1  # a frame of the set was lost: the set is incomplete
                return EV_NONE
            cap = len(self.nb)
            if first < cap:
                self.nb[first] = v[3]
            if first + 1 < cap:
                self.nb[first + 1] = v[4]
            self.nb_frames += 1
            if self.nb_frames == wire.neighbor_frames(count):
                self.seq[3] = seq  # NEIGHBORS
        return EV_NONE

    def _other(self, m, can_id, data, n):
        """A frame that is not this node's FLOOR, POSE, TRACK or NEIGHBORS, nor SYNC: ignored here."""
        return EV_NONE

    def _bad(self, code, can_id):
        self.bad_frames += 1
        self.bad_by_error[-code] += 1
        self.last_error = code
        self.last_error_id = can_id
        return EV_BAD

    # -- the HAL contract: the tracker's readings --------------------------------------

    def floor(self, buf3):
        f = self.floor_v
        buf3[0] = f[0]
        buf3[1] = f[1]
        buf3[2] = f[2]
        return 3

    def obstacle(self):
        return self.obstacle_v

    def neighbors(self, buf):
        n = self.nb_count
        if n > len(self.nb):
            n = len(self.nb)
        if n > len(buf):
            n = len(buf)
        nb = self.nb
        for m in range(n):
            buf[m] = nb[m]
        return n

    def cluster_size(self):
        return self.cluster_size_v

    def cluster_coverage(self):
        return self.coverage_v

    def pose(self, buf3):
        p = self.pose_v
        buf3[0] = p[0]
        buf3[1] = p[1]
        buf3[2] = p[2]
        return 3

    def ticks(self):
        return self.tick
