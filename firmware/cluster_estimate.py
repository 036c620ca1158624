"""Cluster size from messages only: what the arena tracker's cluster_size() gives, without it.

The tracker's cluster is a connected component of the graph "centre distance < 2 r_c", which
is exactly the radio's range (hal.contract: `send`), so a flood over the radio reaches the
tracker's cluster and nothing else.

Algorithm (epoch-reset membership flood, one 8-byte message per tick):
- Each robot keeps two membership bitsets of TR bits (ceil(TR / 8) bytes each, at most 7 for
  MAX_ROBOTS = 56; made at boot): `cur`, the robots heard (directly or transitively) in the
  current epoch, and `prev`, those of the last completed epoch. Its estimate is popcount(prev | cur).
- Every tick it reads its inbox, then broadcasts [epoch, cur] (1 + ceil(TR / 8) bytes: 2 for
  TR = 8, so the message costs a CAN frame of 2 data bytes, not 8) and ORs its own bit into cur.
  A message of another length (neither the bits alone nor the bits and my payload's
  bytes) is not a membership message of this swarm and is skipped. A message of my epoch:
  cur |= its set. Of the epoch before mine: prev |= its set (a neighbour that has not turned
  over yet). Of a newer epoch (mod-256 difference 1..127, or 128 and a lower sender id, so
  that two robots can never both call the other older): I turn over to it (prev = cur when it is my next epoch, else empty; cur = me | its set).
- An epoch lasts W = epoch_ticks ticks of my own timer; the first robot to turn over pulls
  its neighbours over (they adopt the newer epoch), so a cluster's epochs stay within a few
  ticks of each other without a shared clock.
- Departed robots drop out because nothing carries them into a new epoch: every set sent in
  epoch e holds only robots that themselves sent during epoch e (or its predecessor, via prev,
  which is never sent). There is no count-to-infinity: a set is rebuilt from scratch each epoch.

Lag (static cluster, no loss, diameter D hops): a robot that joins is counted by everyone within
D ticks (one hop per tick: a message sent at t is read at t + 1). A robot that leaves is
still counted for between W and 2 W + D ticks (until two epochs have turned over without it).
Default W = 4 (TR - 1), at least 16: 28 ticks (0.93 s) for TR = 8, whose largest cluster
diameter is 7 hops, so a new epoch's set is complete (2 D ticks after the first turn-over at
the far end) well before the epoch ends.

Failure modes: radio loss slows each hop (1 / (1 - loss) ticks on average); when a member's
messages miss a whole epoch's chain (long chain, heavy loss) it drops out for a moment
(an undercount; prev | cur makes that rarer); a robot that left is overcounted for up to
2 W + D ticks (a stopped HRSF robot may stop one epoch early); a full inbox (more than
INBOX_SIZE senders in range) drops messages as loss does; ids must be below MAX_ROBOTS.

A payload (the learners' coverage estimate, `firmware.coverage_estimate`) may ride in the
bytes after the bits: it sees every message of my swarm that carries one and fills its bytes
before I send when it is due (`fill` returns 1; the message is then `msg_len` bytes, else
`base_len`). Without one (the hard-coded controllers) the message is the epoch and the bits alone.

Integers only, no allocation in step(): the buffers are made at boot. Imports only hal (a
payload is handed in, never imported).
"""

from hal.compat import const
from hal.contract import MSG_MAX, require_radio

#: Robots a membership bitset holds: 7 bytes of one 8-byte message (the first is the epoch).
MAX_ROBOTS = const(56)


def popcount8(b):
    """Set bits of one byte (no table: small ints only)."""
    c = 0
    while b:
        b &= b - 1
        c += 1
    return c


class ClusterEstimate:
    """Estimate my cluster's size from a flooded membership bitset; call `step()` once a tick."""

    def __init__(self, hal, params, epoch_ticks=0, payload=None):
        require_radio(hal, "the cluster estimate (params tracker = 0)")
        if params.tr > MAX_ROBOTS:
            raise ValueError("the cluster estimate holds at most %d robots (TR is %d): use the tracker"
                             % (MAX_ROBOTS, params.tr))
        self.hal = hal
        me = hal.radio_id()
        self.me_byte = me >> 3
        self.me_bit = 1 << (me & 7)
        self.me = me
        self.w = epoch_ticks if epoch_ticks > 0 else max(16, 4 * (params.tr - 1))
        #: Bytes of a bitset (TR bits); a message is the epoch and one bitset.
        self.set_bytes = (params.tr + 7) >> 3
        #: What rides in the message after the bits (the learners' `firmware.coverage_estimate`),
        #: or None (the hard-coded controllers: the message is the epoch and the bits alone).
        self.payload = payload
        #: The membership message (the epoch and the bits) and, with a payload, the message that
        #: carries it too (the payload decides which each tick: `fill`).
        self.base_len = 1 + self.set_bytes
        self.msg_len = self.base_len + (0 if payload is None else payload.size)
        self.cur = bytearray(self.set_bytes)
        self.prev = bytearray(self.set_bytes)
        self.tx = bytearray(MSG_MAX)
        self.rx = bytearray(MSG_MAX)
        self.epoch = 0
        self.timer = 0
        self.turnovers = 0  # epochs begun by my own timer or a neighbour's (for tests)
        self.n = 1
        self.cur[self.me_byte] = self.me_bit

    def nbytes(self):
        """Bytes of state kept between ticks (buffers and counters)."""
        return 2 * self.set_bytes + 2 * MSG_MAX + 10 * 4 + (
            0 if self.payload is None else self.payload.nbytes())

    def coverage_q10(self):
        """The payload's coverage term (a learner's CoverageEstimate) over this epoch's members and
        the last's: here, so that a learner reads it without naming cur, prev and payload (on a board
        every name is RAM)."""
        return self.payload.coverage_q10(self.cur, self.prev)

    def _turn_over(self, epoch, keep):
        """Begin `epoch`: prev = cur when `keep` (it follows mine), else empty; cur = me."""
        cur = self.cur
        prev = self.prev
        for i in range(self.set_bytes):
            prev[i] = cur[i] if keep else 0
            cur[i] = 0
        cur[self.me_byte] = self.me_bit
        self.epoch = epoch
        self.timer = 0
        self.turnovers += 1

    def step(self):
        """Read the inbox, update the sets, send mine; return the estimated cluster size (>= 1)."""
        hal = self.hal
        rx = self.rx
        payload = self.payload
        if payload is not None:
            payload.tick()
        self.timer += 1
        if self.timer >= self.w:
            self._turn_over((self.epoch + 1) & 255, 1)
        while True:
            k = hal.recv(rx)
            if k == 0:
                break
            if k == self.msg_len:
                if payload is not None:
                    payload.heard(rx, hal.recv_from())
            elif k != self.base_len:
                continue  # not a membership message of this swarm (another firmware's, another TR)
            d = (rx[0] - self.epoch) & 255
            if d == 0:
                dst = self.cur
            elif d == 255:
                dst = self.prev
            elif d < 128 or (d == 128 and hal.recv_from() < self.me):
                self._turn_over(rx[0], d == 1)
                dst = self.cur
            else:
                continue  # older than my last epoch: nothing it says is still known
            for i in range(self.set_bytes):
                dst[i] |= rx[1 + i]
        cur = self.cur
        prev = self.prev
        tx = self.tx
        tx[0] = self.epoch
        n = 0
        for i in range(self.set_bytes):
            tx[1 + i] = cur[i]
            n += popcount8(cur[i] | prev[i])
        n_tx = self.base_len
        if payload is not None and payload.fill(tx, cur, prev):
            n_tx = self.msg_len
        hal.send(tx, n_tx)
        self.n = n
        return n
