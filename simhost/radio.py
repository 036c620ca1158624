"""The simulator's radio: messages sent during tick t's steps reach the robots in range at t + 1.

One `Radio` per simulation holds every robot's inbox and this tick's outbox; `SimHal` serves the
HAL's message calls (hal.contract: `send`, `recv`, ...) from it. Tick t:

1. the robots step; each `send()` appends (sender, bytes) to the outbox, in robot order;
2. `collect(frame, t)`, before physics: every message's receivers are the robots that tick t's
   frame pairs with its sender (centre distance < 2 r_c: the pairs sensor E and the tracker
   already use), all messages and receivers at once in numpy; with a loss probability p, each
   (message, receiver) is dropped with probability p, one uniform draw each, drawn in the order
   (message, receiver id) from the radio's own generator, SeedSequence(trial seed, spawn key (2,));
   the batch is due at t + 1 + latency_ticks;
3. `deliver(t + 1)`, after tick t + 1's sensing: the due batches enter the inboxes, each
   receiver's arrivals in sender order then send order; a full inbox (INBOX_SIZE) keeps what it
   holds and counts the arrival as overflow.

Over a link (simhost.plant) the inboxes are the nodes' own (hal.link): the plant routes with
`collect` as here and takes each due batch with `take` to send it to the receivers' nodes, which
keep and overflow their inboxes exactly as `deliver` does; `delivered` then counts the
deliveries relayed (the nodes count their overflow).

Robots whose firmware is elsewhere and whose body forwards what it hears (simhost.sim_robot, `lcn
bridge`: `hold(robots)`) get their deliveries in `held[r]` instead of an inbox, all of them: the
brain's own inbox (hal.link) keeps and overflows them, as `deliver` would have.

With no message sent nothing is computed and nothing is drawn: a trial whose firmware never
sends keeps its trajectory bit for bit (the golden traces). The distance a receiver reads is
the one its sensor E read at the send tick (floored mm).

Must not import tools or firmware.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from hal.contract import INBOX_SIZE, OUTBOX_SIZE

#: recv_overflow() saturates here: a small int on a 32-bit MicroPython port.
OVERFLOW_MAX = 2**30 - 1
_UINT16_MAX = 65535


def radio_rng(seed: int) -> np.random.Generator:
    """The generator behind a trial's radio loss (a stream of its own: robots' rand() use (1, id))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(2,))))


class Radio:
    """Inboxes and outbox of `robots` robots.

    :param seed: the trial seed (loss draws).
    :param loss: probability that a message misses one receiver, in [0, 1].
    :param latency_ticks: extra ticks before delivery (0: the next tick).
    """

    def __init__(self, robots: int, seed: int = 0, loss: float = 0.0, latency_ticks: int = 0) -> None:
        self.robots = int(robots)
        self.loss = float(loss)
        self.latency_ticks = int(latency_ticks)
        self._rng = radio_rng(seed) if self.loss > 0.0 else None
        #: This tick's messages, in send order: sender index and payload.
        self.out_src: list[int] = []
        self.out_data: list[bytes] = []
        #: Messages each robot sent this tick (OUTBOX_SIZE at most).
        self.sent_now = [0] * self.robots
        #: Each robot's inbox, oldest first: (sender, distance mm, payload).
        self.inbox: list[deque] = [deque() for _ in range(self.robots)]
        #: Arrivals each robot's full inbox dropped (saturating at OVERFLOW_MAX).
        self.overflow = [0] * self.robots
        #: Batches on their way: (due tick, receivers, senders, distances, payloads), oldest first.
        self._pending: deque = deque()
        #: Deliveries of the robots in `hold`, oldest first, for the host that forwards them.
        self.held: list[deque] = [deque() for _ in range(self.robots)]
        self._hold = [False] * self.robots
        #: Totals for the run's summary: messages sent, and (message, receiver) deliveries
        #: delivered into an inbox, lost on the air, dropped at a full inbox.
        self.sent = 0
        self.delivered = 0
        self.lost = 0
        self.dropped = 0

    def send(self, k: int, data: bytes) -> int:
        """Queue robot k's message for this tick; 0 when it already sent OUTBOX_SIZE."""
        if self.sent_now[k] >= OUTBOX_SIZE:
            return 0
        self.sent_now[k] += 1
        self.out_src.append(k)
        self.out_data.append(data)
        return 1

    def collect(self, frame, tick: int) -> None:
        """Route this tick's outbox with `frame`'s close pairs (the frame of the send tick)."""
        if not self.out_src:
            return
        n = self.robots
        src = np.array(self.out_src, dtype=np.int64)
        data = self.out_data
        # Messages in (sender, send) order: the order robots step in, made sure of here.
        by_src = np.argsort(src, kind="stable")
        if (by_src != np.arange(len(src))).any():
            src = src[by_src]
            data = [data[m] for m in by_src.tolist()]
        self.sent += len(src)
        self.out_src = []
        self.out_data = []
        self.sent_now = [0] * n
        i, j, d = frame.pairs
        e_src = np.concatenate([i, j])
        e_dst = np.concatenate([j, i])
        e_dist = np.minimum(np.floor(np.concatenate([d, d])), _UINT16_MAX).astype(np.int64)
        order = np.argsort(e_src, kind="stable")  # each robot's edges together
        counts = np.bincount(e_src, minlength=n)
        starts = np.cumsum(counts) - counts
        reps = counts[src]  # receivers of each message
        total = int(reps.sum())
        if total == 0:
            return
        msg = np.repeat(np.arange(len(src)), reps)
        within = np.arange(total) - np.repeat(np.cumsum(reps) - reps, reps)
        edge = order[starts[src][msg] + within]
        dst = e_dst[edge]
        # (message, receiver id): a canonical order for the loss draws, whatever order the
        # pairs came in.
        o = np.lexsort((dst, msg))
        msg, dst, dist = msg[o], dst[o], e_dist[edge][o]
        if self._rng is not None:
            keep = self._rng.random(total) >= self.loss
            self.lost += int(total - keep.sum())
            msg, dst, dist = msg[keep], dst[keep], dist[keep]
        by_dst = np.argsort(dst, kind="stable")  # each receiver's arrivals in (sender, send) order
        msg, dst, dist = msg[by_dst], dst[by_dst], dist[by_dst]
        # Each message's place among its sender's messages of the tick (0..OUTBOX_SIZE-1): what a
        # node that read the sender's MSG_TX frames off the bus needs to find it (simhost.plant).
        first = np.searchsorted(src, src, side="left")
        nth = (np.arange(len(src)) - first)[msg]
        self._pending.append((tick + 1 + self.latency_ticks, dst.tolist(), src[msg].tolist(), dist.tolist(),
                              [data[m] for m in msg.tolist()], nth.tolist()))

    def take(self, tick: int) -> list[tuple[list, list, list, list, list]]:
        """Every batch due by `tick`, oldest first, out of the radio: (receivers, senders, distances,
        payloads, each message's index among its sender's messages of the send tick), each
        receiver's arrivals in the order its inbox takes them."""
        pending = self._pending
        out = []
        while pending and pending[0][0] <= tick:
            out.append(pending.popleft()[1:])
        return out

    def hold(self, robots: list[int]) -> None:
        """Deliver to these robots into `held` (unbounded: their brains' inboxes bound them)."""
        for r in robots:
            self._hold[r] = True

    def deliver(self, tick: int) -> None:
        """Put every batch due by `tick` into its receivers' inboxes (`held` for those in `hold`)."""
        inbox = self.inbox
        overflow = self.overflow
        hold = self._hold
        for dst, src, dist, data, _nth in self.take(tick):
            for r, s, dd, payload in zip(dst, src, dist, data):
                if hold[r]:
                    self.held[r].append((s, dd, payload))
                    self.delivered += 1
                    continue
                box = inbox[r]
                if len(box) < INBOX_SIZE:
                    box.append((s, dd, payload))
                    self.delivered += 1
                else:
                    self.dropped += 1
                    if overflow[r] < OVERFLOW_MAX:
                        overflow[r] += 1

    @property
    def pending(self) -> bool:
        return bool(self._pending)

    def summary(self) -> dict[str, int | float]:
        return {"sent": self.sent, "delivered": self.delivered, "lost": self.lost, "dropped_inbox_full": self.dropped,
                "loss": self.loss, "latency_ticks": self.latency_ticks}
