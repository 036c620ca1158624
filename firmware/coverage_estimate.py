"""Cluster coverage from messages only: what the arena tracker's cluster_coverage() gives, without it.

The learners' reward (Eq. 2, `firmware.reward`) needs my cluster's union U_n of coverage discs
over TR pi r_c^2. With tracker = 0 (no overhead camera) it is estimated from what the robots say.

What each robot knows: the distances to its neighbours (sensor E), so its own disc's share of the
union, `reward.disc_share_q14` = a whole disc less half of each lens it shares (each lens is shared
by two discs). Summed over a cluster that is inclusion-exclusion to the pairs: exact where no three
discs share a point (always so in a good cluster: discs 1.869 r_c apart or more cannot overlap
three at a point), low where robots bunch (triple overlaps counted twice).

Why sum shares over messages instead of the local estimate (`reward.estimate_coverage_q10`,
n times MY share): the local estimate assumes every member overlaps as I do, so the two ends of a
chain and its middle disagree by a lens each, a lone robot touching a bunch believes the bunch is
as sparse as it is, and robots of one cluster reward themselves differently for one union. The sum
of everybody's share is the same number at every member once it has spread.

How it spreads (one message a tick, shared with `firmware.cluster_estimate`): every EVERY-th
(2nd) membership message [epoch, TR bits] of a learner carries after the bits my share (a byte,
255 = a whole disc) and one relayed entry [id, share, age] from my table, rotating over the
members I know; the others are the membership alone. Why not every message: on a CAN bus the
payload's 4 bytes are about a third of the radio's bits (a 6-byte MSG_TX is about 100 bits, a
2-byte one 66), and the learners were close to the issue's 25% bus budget (hrsf-rl +24.7% at
10,000 ticks, seeds 0-7, with the payload in every message; every second one: at most +21.9%);
shares change slowly, so the estimate loses little (measured below). Each robot keeps a table
of TR (share, age) pairs: age = ticks since that robot measured it (255 = unknown); every tick all ages grow by one, my own entry is re-measured (age 0), a neighbour's own byte
arrives with age 1, and a relayed entry is taken when it is fresher (a + 1 < mine). Ages only grow
along relays, so a stale value never wins over a fresh one and nothing counts to infinity; who is in
the cluster is the membership estimate's, so robots that left drop out with it.
coverage = (sum of my members' known shares, scaled by members / known for those not heard yet)
           / (255 TR), in Q10: with nothing heard it is n times my share, the local estimate.

Size: 1 + ceil(TR / 8) membership bytes + 1 + 3 = 6 bytes at TR = 8 (<= MSG_MAX, one CAN payload),
every EVERY-th tick; 2 bytes between.
For TR of 25..48 only my own share fits (neighbours' shares; members further away take their
mean); above 48 nothing fits and it is the local estimate. The hard-coded controllers send no
payload: their messages, and so their trajectories, are the membership estimate's alone.

Lag: a neighbour's share arrives within EVERY ticks; a share h hops away after about
EVERY (1 + (h - 1) (n - 1) / 2) ticks (each robot relays one of its n - 1 known members a payload);
loss slows every hop.

Measured (python -m tools.coverage_table; README "Without the arena tracker"): where the robot's
n is right the error is about 2 Q10 (LRSF RL) and -6 Q10 (HRSF RL, bunched: triple overlaps); the
rest is the membership's overcount of robots that just left, which the coverage shares (both
count the same members, so the reward's two terms agree). What EVERY costs (python -m
tools.coverage_table --seeds 3 --ticks 3000 --part errors; frozen greedy, so the same trajectories;
mean abs error in Q10 at loss 0 / 0.1 / 0.3): HRSF RL 8.3 / 8.7 / 12.5 with a payload in every
message, 8.4 / 8.9 / 12.7 at EVERY = 2, 8.5 / 9.2 / 13.0 at 4; LRSF RL where n is right 1.5 / 1.1 /
1.7, 1.8 / 1.2 / 2.0, 2.0 / 1.3 / 2.2 (the rest of its error, n's overcount, does not move).
Tried and not kept (3 seeds x 3,000 ticks, frozen greedy, loss 0 / 0.1 / 0.3): dropping members
whose share is older than 28 ticks (LRSF RL's error 82 -> 62 Q10, but HRSF RL's at 30% loss
12.5 -> 22.4: far members' shares are that old too), and a share that models overlaps as
independent, E[1 / (1 + X)] with X the number of neighbours covering a point (HRSF RL 5.9 -> 1.5 Q10
where n is right, random bunched clusters -235 -> -22, but +12..16 Q10 on evenly spaced 100 mm
chains and rings, where the pairwise share is exact; and a second share model beside the local
estimate's).

Integers only, no allocation in step(): the buffers are made at boot. Imports only hal and firmware.
"""

from firmware.cluster_estimate import ClusterEstimate
from firmware.reward import disc_share_q14
from hal.compat import const
from hal.contract import COVERAGE_ONE, MSG_MAX

#: A table age that means "never heard" (ages saturate below it).
UNKNOWN = const(255)
#: Bytes of one relayed entry: id, share, age.
_ENTRY = const(3)
#: A whole disc, as a share byte.
_WHOLE = const(255)
#: My payload rides in every EVERY-th membership message (the others are the membership alone):
#: the bus budget (see the module's docstring). Robots need not agree on the phase.
EVERY = const(2)


class CoverageEstimate:
    """My cluster's coverage (Q10) from shares flooded in the membership messages' spare bytes.

    `firmware.cluster_estimate.ClusterEstimate(..., payload=this)` calls `tick()`, `heard()` and
    `fill()`; the learner asks `coverage_q10(cur, prev)` with that estimator's membership sets.
    """

    def __init__(self, hal, params, overlap):
        self.overlap = overlap
        self.r_c = params.r_c_mm
        tr = params.tr
        self.tr = tr
        self.me = hal.radio_id()
        if self.me >= tr:
            raise ValueError("the coverage estimate needs radio ids below TR (%d): this robot is %d"
                             % (tr, self.me))
        #: Where my bytes start in the message: after the epoch and the membership bits.
        self.off = 1 + ((tr + 7) >> 3)
        room = MSG_MAX - self.off
        #: Relayed entries per message (1 when they fit, TR <= 24), and the payload's bytes.
        self.relays = 1 if room >= 1 + _ENTRY else 0
        self.size = (1 + _ENTRY * self.relays) if room >= 1 else 0
        self.val = bytearray(tr)
        self.age = bytearray(tr)
        for k in range(tr):
            self.age[k] = UNKNOWN
        self.next = 0  # the next table slot to try relaying
        self.share = 0  # my last measured share byte
        self.phase = EVERY - 1  # ticks since my last payload (the first message carries one)

    def nbytes(self):
        """Bytes of state kept between ticks (the table and counters)."""
        return 2 * self.tr + 8 * 4

    def tick(self):
        """Start of a tick, before the inbox: every entry one tick older; mine measured afresh."""
        age = self.age
        for k in range(self.tr):
            a = age[k]
            if a < UNKNOWN - 1:
                age[k] = a + 1
        ov = self.overlap
        self.share = (disc_share_q14(ov.dist, ov.n, self.r_c) * _WHOLE + 8192) >> 14
        me = self.me
        self.val[me] = self.share
        age[me] = 0

    def heard(self, rx, sender):
        """One membership message of my swarm that carries a payload, from robot `sender`."""
        if self.size == 0:
            return
        tr = self.tr
        me = self.me
        age = self.age
        o = self.off
        if 0 <= sender < tr and sender != me:
            self.val[sender] = rx[o]
            age[sender] = 1
        if self.relays:
            k = rx[o + 1]
            a = rx[o + 3] + 1
            if k < tr and k != me and a < age[k]:
                self.val[k] = rx[o + 2]
                age[k] = a

    def fill(self, tx, cur, prev):
        """Write my payload into tx after the membership bytes (cur, prev: this tick's sets) when it
        is due (every EVERY-th message); 1 when written, 0 when this message is the membership alone."""
        if self.size == 0:
            return 0
        self.phase += 1
        if self.phase < EVERY:
            return 0
        self.phase = 0
        o = self.off
        tx[o] = self.share
        if not self.relays:
            return 1
        tr = self.tr
        age = self.age
        me = self.me
        k = self.next
        for _ in range(tr):
            k = k + 1 if k + 1 < tr else 0
            if k != me and age[k] < UNKNOWN and (cur[k >> 3] | prev[k >> 3]) >> (k & 7) & 1:
                tx[o + 1] = k
                tx[o + 2] = self.val[k]
                tx[o + 3] = age[k]
                self.next = k
                return 1
        tx[o + 1] = UNKNOWN  # nobody to relay: an id no robot has
        tx[o + 2] = 0
        tx[o + 3] = UNKNOWN
        return 1

    def coverage_q10(self, cur, prev):
        """My cluster's coverage, 0..1024, over the members in the sets cur | prev."""
        val = self.val
        age = self.age
        s = 0
        known = 0
        members = 0
        for k in range(self.tr):
            if (cur[k >> 3] | prev[k >> 3]) >> (k & 7) & 1:
                members += 1
                if age[k] < UNKNOWN:
                    known += 1
                    s += val[k]
        if known == 0:  # cannot happen while my own bit is set; no division by zero regardless
            return 0
        # s <= 56 * 255 and members <= 56: products stay far below 2**30 (a small int on a board).
        q = s * members // known * COVERAGE_ONE // (_WHOLE * self.tr)
        return q if q < COVERAGE_ONE else COVERAGE_ONE


def radio_estimate(hal, params, overlap):
    """A learner's estimators for params.tracker = 0: a ClusterEstimate of n whose payload is this
    robot's CoverageEstimate (what the learning controllers build; one import of one name each)."""
    return ClusterEstimate(hal, params, payload=CoverageEstimate(hal, params, overlap))
