"""The plant: the pymunk world as the robots' bodies, their firmware on nodes over a bus.

`BusPlant` is a `Simulation` without firmware (`firmware=False`): `think()` is a lockstep
exchange over a `FrameTransport` (simhost.transport) instead of calls into controllers.

Boot: NMT reset to every node; wait for each node's HEARTBEAT(boot) (up to `boot_timeout_s`);
send each its KIND_CONFIG transfer (controller name, robot index, seed, motor limits, the
scenario's Params) and, if its store is not empty, a KIND_STORE transfer (the Q-table blob);
wait for HEARTBEAT(ready). A refusal (XFER_ACK with a status) or a node that never answers is
an `InitError` naming the node and what to do.

Tick t, after `sense()`:
1. for every robot k (node k + 1): FLOOR, POSE, TRACK and its NEIGHBORS frames, then SYNC(t)
   (with a `pacer`, simhost.pacing, held until tick t is due in wall time: `lcn run --realtime`);
2. nodes in this process (`local`) handle their frames at once (`NodeGroup.poll`); otherwise the
   plant waits for DRIVE(t) from every live node up to `deadline_s` (wall clock), or, on a line
   that can say so (`settled`: local nodes in a thread across a pty, simhost.serial_host), until
   no more frames can come: a tick whose frames were lost on the line ends after its round trip;
3. each robot gets its node's DRIVE(t); a robot whose DRIVE did not come keeps its last command
   for at most `watchdog_ticks` ticks (0: it stops at once), then is stopped: the watchdog.
   A node that misses `lost_after` deadlines in a row is lost: the plant stops waiting for it
   (its robot stays stopped) until it answers again; a HEARTBEAT(boot) from a node already
   configured (it restarted) gets its configuration again, and it rejoins at the next SYNC.
Radio messages (hal.contract's send/recv): a node sends its step's messages as MSG_TX frames
before its DRIVE(t); the plant takes them with that DRIVE (a late or repeated DRIVE's are
dropped with it) into the simulation's `simhost.radio.Radio`, which routes them in `act()` as in
process (the same receivers, loss draws, latency); at the delivery tick each receiver's node is
told which messages reach it, before SYNC, in one of two ways (`radio_direct`; hal.link):
- read off the bus (a CAN bus without injected faults, radio latency 0: every node heard the
  MSG_TX frames itself): a rank mask over its NEIGHBORS set of the send tick (the distances;
  `deliver_frame`) and a who byte per message, where MSG_FROM + MSG_RX cost two frames a
  message: for 1..2 messages (most receivers, most ticks) in TRACK_DELIVER, in its TRACK's place
  (TRACK's 5 bytes and these 2..3: no frame of its own; the TRACK it replaces is counted as the
  other traffic's, `track_bits`), for 3..7 in one MSG_DELIVER (2..8 bytes) before its readings;
  a receiver with more than 7 messages, or a sender past rank 7 of its set, gets that tick's
  messages relayed instead;
- relayed (a serial line, which is point to point; latency > 0, where the payload would have to
  wait at every node; injected faults, where a node may hear what the plant lost): per message
  MSG_FROM (sender, distance) + MSG_RX (payload) after its readings, in its inbox's order.
The nodes keep (and overflow) their inboxes themselves.
Then `act()` steps physics as in-process. With no faults and every node answering, each
robot's commands are exactly the in-process ones: the same `trace_sha256`.

Accounting (`link_summary`, summary.json's ``link``, for the line the plant used): every frame
(`simhost.canbits.BusStats`; on a CAN bus also the bits with stuffing and the load at `bitrate`;
on a serial line its own bytes, refusals and load, `FrameTransport.line_summary`), per node:
deadlines missed, watchdog stops, late, repeated and malformed frames, restarts; ticks that waited
out the deadline or ended early; the age of every command applied (never above `watchdog_ticks`);
and for nodes of this process what they counted (`node_side`); paced, ``realtime``: the ticks
paced and those that overran their period (`Pacer.summary`).
`can_log`: every frame sent or received, stamped in simulated bus time (tick / TICK_HZ plus the
frames' transmission times at `bitrate`), written by python-can in the format of the file's
suffix (.log candump, .asc, .blf).

The plant is one class of about 450 lines: its boot, its lockstep tick and its accounting share
the per-node state (configured, lost, fresh, the pending commands) on the hot path; what stands
apart has its own module (simhost.can_log, simhost.reading_range, simhost.canbits).

Must not import tools.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from hal import wire
from hal.contract import TICK_HZ
from hal.errors import InitError
from hal.link import HB_BOOT, HB_FAULT, HB_READY
from hal.xfer import KIND_CONFIG, KIND_STORE, XFER_OK, XFER_STATUS_NAMES, XferReceiver, XferSender
from simhost.can_log import CanLog
from simhost.canbits import BusStats, frame_bits
from simhost.reading_range import unfit_reading
from simhost.node import NMT_RESET, NMT_STOP, NodeGroup, config_blob, worth_logging
from simhost.scenario import Scenario, check_range
from simhost.sim import FAULT_STATE, Fault, Simulation
from simhost.transport import FOREIGN_ID, FaultyTransport, FrameTransport

log = logging.getLogger("lcn.plant")

_LOG_FIRST = 20
#: With `settled`: how long one wait for a tick's frames lasts before asking it again (s).
_SETTLE_POLL_S = 0.0005


@dataclass
class NodeStats:
    """What the plant saw of one node."""

    node_id: int
    answered: int = 0
    missed: int = 0  # ticks without its DRIVE(t) by the deadline
    watchdog_stops: int = 0  # ticks its robot was stopped by the watchdog
    late: int = 0  # DRIVEs that came for an older tick
    repeated: int = 0  # a second DRIVE for the same tick
    malformed: int = 0
    restarts: int = 0
    lost_events: int = 0
    last_status: int = -1
    refusals: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "last_status"}


#: The frames that carry radio messages (the link summary's "radio" share).
RADIO_FRAMES = ("MSG_TX", "MSG_FROM", "MSG_RX", "MSG_DELIVER")
#: A TRACK and a MSG_DELIVER in one frame: its bits beyond the TRACK it replaced are the radio's.
JOINT_FRAME = "TRACK_DELIVER"
#: The issue's budget: radio frames may add this much to the other frames' bits (8 robots).
RADIO_LOAD_BUDGET = 0.25


def deliver_frame(near: list[int], got: list[tuple[int, int, bytes, int]]) -> bytes | None:
    """The MSG_DELIVER payload telling a receiver which messages reach it, or None when they do not
    fit one (more than DELIVER_MAX, a sender past rank DELIVER_RANKS - 1, a distance not in its set).
    Of 1..TRACK_WHO messages it rides after TRACK's bytes in a TRACK_DELIVER instead.

    :param near: the receiver's NEIGHBORS distances of the send tick, nearest first (sensor E).
    :param got: its deliveries in inbox order: (sender, distance, payload, index in the sender's step).
    Senders at the same distance take the ranks of that distance in sender order: any of them gives
    the receiver the same distance.
    """
    if len(got) > wire.DELIVER_MAX:
        return None
    limit = min(len(near), wire.DELIVER_RANKS)
    used: dict[int, int] = {}
    entries = []
    prev, rank = -1, -1
    for sender, dist, _, nth in got:
        if sender != prev:
            if dist not in near:
                return None
            rank = near.index(dist) + used.get(dist, 0)  # the next of that distance's ranks
            used[dist] = used.get(dist, 0) + 1
            if rank >= limit or near[rank] != dist:
                return None
            prev = sender
        entries.append((rank, sender | nth * wire.WHO_INDEX))
    entries.sort()
    mask = 0
    for rank, _ in entries:
        mask |= 1 << rank
    return bytes([mask] + [who for _, who in entries])


def _namer(can_id: int) -> str:
    if can_id > 0x7FF:
        return "FOREIGN"
    fn = can_id & 0x780
    for name in ("NMT", "SYNC", "FLOOR", "POSE", "TRACK", "NEIGHBORS", "DRIVE", "XFER_TX", "XFER_RX", "HEARTBEAT",
                 JOINT_FRAME) + RADIO_FRAMES:
        if getattr(wire, name) == fn:
            return name
    return "UNKNOWN"


class BusPlant(Simulation):
    """One trial with every robot's firmware on a node across `transport`.

    :param local: the nodes run in this process on `local_transport` (stepped by the plant,
        deterministic and fast); otherwise they are other processes (`lcn node`).
    :param deadline_s: wall-clock wait for the DRIVEs of a tick (external nodes).
    :param watchdog_ticks: how long a robot may keep its last command without a new DRIVE.
    :param nodes_here: nodes of this process the plant does not step (a thread at the other end
        of a serial line, simhost.node_thread): the summary counts their side too.
    :param settled: called while a tick waits: True when no more frames can come for it (the
        other end handled all the plant sent and the plant read all it answered; see
        simhost.node_thread), so a lost frame costs the line's round trip, not `deadline_s`.
    :param radio_direct: deliver radio messages as MSG_DELIVER (the nodes read the payloads off the
        bus) rather than relay them; None: where that is sound (a CAN bus, no injected faults, radio
        latency 0). True elsewhere is refused: a serial line or latency cannot carry it.
    """

    def __init__(
        self,
        scenario: Scenario,
        transport: FrameTransport,
        *,
        local_transport: FrameTransport | None = None,
        stores: bytes | list[bytes] | None = None,
        deadline_s: float = 1.0,
        watchdog_ticks: int = 0,
        lost_after: int = 3,
        boot_timeout_s: float = 10.0,
        bitrate: int = 1_000_000,
        can_log: str | Path | None = None,
        faults=None,
        nodes_here: NodeGroup | None = None,
        settled: Callable[[], bool] | None = None,
        radio_direct: bool | None = None,
    ) -> None:
        check_range("hardware in the loop", "deadline_s", deadline_s, 0.0, 3600.0, ends="(]", unit=" s",
                    what="the wall-clock wait for a tick's DRIVEs; lcn run --deadline-ms gives it in ms")
        check_range("hardware in the loop", "boot_timeout_s", boot_timeout_s, 0.0, 86400.0, ends="(]", unit=" s",
                    what="the wait for every node to boot; lcn run --boot-timeout")
        super().__init__(scenario, stores=stores, firmware=False)
        n = scenario.robots
        if n > wire.NODE_MAX:
            raise InitError(f"hardware in the loop: {n} robots, but the message catalog addresses nodes 1..{wire.NODE_MAX} "
                            "only; run fewer robots, or run this scenario in process (--host sim)")
        if type(watchdog_ticks) is not int or watchdog_ticks < 0:
            raise InitError(f"watchdog: whole ticks >= 0, got {watchdog_ticks!r}")
        self.link: FrameTransport = FaultyTransport(transport, faults) if faults is not None and faults.any else transport
        self.faulty = isinstance(self.link, FaultyTransport)
        self.local = NodeGroup(local_transport, list(range(1, n + 1)), scenario.controller) if local_transport else None
        self.nodes_here = self.local or nodes_here
        self.settled = settled
        self.deadline_s = 0.0 if self.local else float(deadline_s)
        self.watchdog_ticks = watchdog_ticks
        self.lost_after = lost_after
        self.boot_timeout_s = boot_timeout_s
        self.bitrate = int(bitrate)
        self.bus = BusStats(_namer)
        self.can_log = CanLog(Path(can_log), self.bitrate) if can_log else None
        self.nodes = [NodeStats(k + 1) for k in range(n)]
        self.configured = [False] * n
        self.lost = [False] * n
        self._streak = [0] * n
        self._fresh = [False] * n
        self._last_cmd_tick = [-1] * n  # tick of the DRIVE the robot's command came from
        self._pending_v = [0] * n
        self._pending_w = [0] * n
        self.max_command_age = 0
        self.malformed = 0
        self.waited_out = 0  # ticks that waited the whole deadline for a DRIVE
        self.settled_short = 0  # ticks ended before the deadline because the line settled (`settled`)
        self._buf = bytearray(8)
        self._v = [0] * 8
        self._sync_frame = bytearray(8)
        self._sender = XferSender()
        self._acks: dict[int, tuple[int, int, int]] = {}
        self.boot_wall_s = 0.0
        self._upload_rx: list | None = None
        self._uploaded: list = []
        self._config_sent = [0.0] * n
        self._msgs: list[list[bytes]] = [[] for _ in range(n)]  # each node's MSG_TX of this tick, till its DRIVE
        self._due: list = []  # this tick's radio deliveries (simhost.radio.Radio.take)
        sound = self.link.host == "can" and not self.faulty and self.radio.latency_ticks == 0
        if radio_direct and not sound:
            raise InitError("hardware in the loop: radio_direct needs a CAN bus without injected faults and radio "
                            "latency 0 (the nodes read the messages off the bus); leave it unset to relay them")
        self.radio_direct = sound if radio_direct is None else bool(radio_direct)
        self._nb_prev: tuple | None = None  # the last tick's NEIGHBORS sets (the ranks MSG_DELIVER names)
        self.deliveries_direct = 0  # (message, receiver) deliveries named in MSG_DELIVER or TRACK_DELIVER frames
        self.track_delivers = 0  # TRACK_DELIVER frames sent (each in place of a TRACK)
        self.track_bits = 0  # the bits the TRACK frames they replaced would have taken (the other traffic's)
        self.deliveries_relayed = 0  # ... and relayed as MSG_FROM + MSG_RX
        #: a simhost.pacing.Pacer holding each SYNC until its tick is due (lcn run --realtime); None: unpaced
        self.pacer = None
        if self.faulty:
            self.link.active = False  # type: ignore[union-attr]  # faults hit the run, not the set-up
        self._boot()
        if self.faulty:
            self.link.active = True  # type: ignore[union-attr]

    # -- frames out and in --------------------------------------------------------------

    def _send(self, can_id: int, data: bytes) -> None:
        self.link.send(can_id, data)
        bits = self.bus.add(can_id, data, self.clock.tick)
        if self.can_log:
            self.can_log.write(can_id, data, False, bits)

    def _encode_send(self, msg: int, node: int, base: int | None = None) -> None:
        n = wire.encode(msg, self._v, self._buf)
        if n < 0:
            raise unfit_reading(msg, self._v, node, self.clock.tick)
        self._send(wire.can_id(wire.base_of(msg) if base is None else base, node), bytes(self._buf[:n]))

    def _track_deliver(self, node: int, joint: bytes) -> None:
        """TRACK (its values in self._v[0:3]) and a MSG_DELIVER payload of 1..2 messages as one
        TRACK_DELIVER; the TRACK it replaces is counted as the other traffic's (`track_bits`)."""
        n = wire.encode(wire.M_TRACK, self._v, self._buf)
        if n < 0:
            raise unfit_reading(wire.M_TRACK, self._v, node, self.clock.tick)
        self.track_bits += frame_bits(wire.can_id(wire.TRACK, node), bytes(self._buf[:n]))
        self.track_delivers += 1
        self._send(wire.can_id(wire.TRACK_DELIVER, node), bytes(self._buf[:n]) + joint)

    def _received(self, frame: tuple[int, bytes]) -> None:
        can_id, data = frame
        bits = self.bus.add(can_id & 0x1FFFFFFF, data, self.clock.tick, bool(can_id & FOREIGN_ID))
        if self.can_log:
            self.can_log.write(can_id, data, True, bits)
        m = wire.classify(can_id, data, len(data)) if can_id <= 0x7FF else wire.ERR_UNKNOWN
        if m == wire.M_NMT or m == wire.M_SYNC:
            return  # another plant's broadcast: not for us
        node = can_id & 0x7F
        k = node - 1
        if m >= 0 and not 0 <= k < len(self.nodes):
            self._bad(can_id, data, "a node id outside this swarm", None)
            return
        if m < 0:
            self._bad(can_id, data, wire.ERROR_NAMES[-m], k if 0 <= k < len(self.nodes) and can_id <= 0x7FF else None)
            return
        if m in (wire.M_NMT, wire.M_SYNC, wire.M_FLOOR, wire.M_POSE, wire.M_TRACK, wire.M_NEIGHBORS,
                 wire.M_MSG_FROM, wire.M_MSG_RX, wire.M_MSG_DELIVER, wire.M_TRACK_DELIVER) or (can_id & 0x780) == wire.XFER_RX:
            return  # plant-to-node traffic (another plant's, or echoed): not for us
        r = wire.decode(m, data, len(data), self._v)
        if r < 0:
            self._bad(can_id, data, wire.ERROR_NAMES[-r], k)
            return
        v = self._v
        if m == wire.M_MSG_TX:
            self._msgs[k].append(data)
        elif m == wire.M_DRIVE:
            self._drive(k, v)
        elif m == wire.M_HEARTBEAT:
            self._heartbeat(k, v[0], v[1])
        elif m == wire.M_XFER_ACK:
            self._acks[k] = (v[0], v[1], v[2])
        else:
            self._upload_frame(k, m, v)

    def _bad(self, can_id: int, data: bytes, why: str, k: int | None) -> None:
        self.malformed += 1
        if k is not None:
            self.nodes[k].malformed += 1
        if worth_logging(self.malformed):
            log.warning("plant: dropped frame 0x%X [%d bytes] at tick %d: %s (%d malformed so far)",
                        can_id & 0x1FFFFFFF, len(data), self.clock.tick, why, self.malformed)

    def _drive(self, k: int, v: list[int]) -> None:
        t = self.clock.tick
        st = self.nodes[k]
        msgs = self._msgs[k]
        if msgs:
            self._msgs[k] = []
        if v[4] != t & 0xFFFF:
            st.late += 1
            return
        if self._fresh[k]:
            st.repeated += 1
            return
        self._fresh[k] = True
        for data in msgs:  # in the order the node's step sent them
            self.radio.send(k, data)
        st.answered += 1
        lim_v, lim_w = self.scenario.v_limit_mm_s, self.scenario.w_limit_mrad_s
        self._pending_v[k] = max(-lim_v, min(lim_v, v[0]))  # the motors saturate, whatever a node asks
        self._pending_w[k] = max(-lim_w, min(lim_w, v[1]))
        self.cmd_led[k] = v[2]
        if v[3] == FAULT_STATE and self.state[k] != FAULT_STATE:
            self.faults.append(Fault(k, t, "firmware fault reported by its node (see the node's log)",
                                     f"node {k + 1}"))
        self.state[k] = v[3]
        if self.lost[k]:
            self.lost[k] = False
            log.debug("plant: node %d answers again at tick %d", k + 1, t)

    def _heartbeat(self, k: int, status: int, code: int) -> None:
        st = self.nodes[k]
        previous = st.last_status
        st.last_status = status
        if status == HB_BOOT and self.configured[k]:
            st.restarts += 1
            self.configured[k] = False
            log.warning("plant: node %d restarted at tick %d; configuring it again", k + 1, self.clock.tick)
            self._configure(k)
        elif status == HB_BOOT and previous != HB_BOOT and self._booted:
            self._configure(k)
        elif status == HB_READY:
            self.configured[k] = True
        elif status == HB_FAULT and code:
            st.refusals.append(f"boot refused: {XFER_STATUS_NAMES[code] if code < len(XFER_STATUS_NAMES) else code}")

    # -- boot ---------------------------------------------------------------------------

    _booted = False

    def _transfer(self, k: int, kind: int, payload: bytes) -> None:
        s = self._sender
        s.start(kind, payload, len(payload))
        cid = wire.can_id(wire.XFER_RX, k + 1)
        while True:
            n = s.next_frame(self._buf)
            if n <= 0:
                break
            self._send(cid, bytes(self._buf[:n]))

    def _configure(self, k: int) -> None:
        store = self.stores[k]
        blob = config_blob(self.scenario, self.params, k, len(store))
        self._config_sent[k] = time.monotonic()
        self._transfer(k, KIND_CONFIG, blob)
        if store:
            self._transfer(k, KIND_STORE, store)

    def _pump(self, timeout: float) -> bool:
        """Handle what arrives for up to `timeout` s (local nodes: what is there). True if any."""
        if self.local:
            self.local.poll()
        got = False
        end = time.monotonic() + timeout
        while True:
            frame = self.link.recv(0 if self.local else max(0.0, end - time.monotonic()))
            if frame is None:
                if self.local or time.monotonic() >= end:
                    return got
                continue
            got = True
            self._received(frame)
            if self.local:
                self.local.poll()

    def _boot(self) -> None:
        t0 = time.monotonic()
        n = self.scenario.robots
        self._v[0], self._v[1] = NMT_RESET, 0
        self._encode_send(wire.M_NMT, 0)
        seen_boot = [False] * n
        deadline = t0 + self.boot_timeout_s
        while True:
            self._pump(0 if self.local else 0.05)
            now = time.monotonic()
            for k, st in enumerate(self.nodes):
                if st.last_status == HB_BOOT and (not seen_boot[k] or now - self._config_sent[k] > 1.0):
                    seen_boot[k] = True  # (again after 1 s without an answer: the transfer may have been lost)
                    st.last_status = -1
                    self._configure(k)
            refused = [(k, a) for k, a in self._acks.items() if a[1] != XFER_OK]
            if refused:
                k, (kind, status, _) = refused[0]
                what = "configuration" if kind == KIND_CONFIG else "store (Q-table)"
                raise InitError(f"node {k + 1} refused its {what}: {XFER_STATUS_NAMES[status]}"
                                + (" (is it running the same controller? lcn node --controller "
                                   f"{self.scenario.controller})" if status == 6 else ""))
            if all(self.configured):
                break
            if time.monotonic() > deadline:
                missing = [k + 1 for k in range(n) if not self.configured[k]]
                silent = [k + 1 for k in range(n) if not seen_boot[k]]
                hint = (f"start them with `lcn node --node-id ID --controller {self.scenario.controller} ...` on the "
                        "same bus" if silent else "they booted but never became ready; see their logs")
                raise InitError(f"node(s) {_ranges(missing)} not ready after {self.boot_timeout_s:g} s: {hint}")
        self._booted = True
        self.boot_wall_s = time.monotonic() - t0

    # -- the lockstep tick --------------------------------------------------------------

    def sense(self):
        # The deliveries due now go to the nodes' inboxes (think), not to the radio's.
        # (Counted here, as in process: a run's last sense takes a batch no node gets.)
        self._due = self.radio.take(self.clock.tick) if self.radio.pending else []
        for batch in self._due:
            self.radio.delivered += len(batch[0])
        return super().sense()

    def _deliveries(self) -> list[list[tuple[int, int, bytes, int]]]:
        """This tick's deliveries per receiver: (sender, distance, payload, index in the sender's
        step), in inbox order."""
        per: list[list[tuple[int, int, bytes, int]]] = [[] for _ in range(self.scenario.robots)]
        for dst, src, dist, data, nth in self._due:
            for r, s, d, payload, i in zip(dst, src, dist, data, nth):
                per[r].append((s, d, payload, i))
        self._due = []
        return per

    def think(self) -> None:
        t = self.clock.tick
        if self.can_log:
            self.can_log.start_tick(t)
        self.link.set_tick(t)
        frame = self.frame
        n = self.scenario.robots
        v = self._v
        seq = t & 255
        msgs = self._msgs
        for k in range(n):
            if msgs[k]:
                msgs[k] = []  # messages of an earlier tick whose DRIVE never came: lost with it
        inbound = self._deliveries() if self._due else None
        near = self._nb_prev if self.radio_direct else None
        for k in range(n):
            node = k + 1
            relay = None
            joint = None
            if inbound is not None and inbound[k]:
                got = inbound[k]
                payload = None
                if near is not None:  # before the readings: its ranks name the send tick's NEIGHBORS
                    s0 = near[0][k]
                    payload = deliver_frame(near[2][s0:s0 + near[1][k]], got)
                if payload is not None:
                    self.deliveries_direct += len(got)
                    if len(got) <= wire.TRACK_WHO:
                        joint = payload  # named in TRACK_DELIVER, in TRACK's place below
                        payload = None
                    else:
                        self._send(wire.can_id(wire.MSG_DELIVER, node), payload)
                else:
                    relay = got
                    self.deliveries_relayed += len(got)
            a, b, c = frame.floor[3 * k : 3 * k + 3]
            v[0], v[1], v[2], v[3], v[4] = seq, a, b, c, frame.obstacle[k]
            self._encode_send(wire.M_FLOOR, node)
            x, y, h = frame.pose[k]
            v[0], v[1], v[2], v[3] = seq, x, y, h
            self._encode_send(wire.M_POSE, node)
            v[0], v[1], v[2] = seq, frame.cluster_size[k], frame.coverage(k)
            if joint is None:
                self._encode_send(wire.M_TRACK, node)
            else:
                self._track_deliver(node, joint)
            count = min(frame.nb_count[k], 255)
            s = frame.nb_start[k]
            d = frame.nb_dist
            for f in range(wire.neighbor_frames(count)):
                first = 2 * f
                v[0], v[1], v[2] = seq, count, first
                v[3] = d[s + first] if first < count else 0
                v[4] = d[s + first + 1] if first + 1 < count else 0
                self._encode_send(wire.M_NEIGHBORS, node)
            if relay:
                rx = wire.can_id(wire.MSG_RX, node)
                for sender, dist, payload, _ in relay:
                    v[0], v[1] = sender, dist
                    self._encode_send(wire.M_MSG_FROM, node)
                    self._send(rx, payload)
        if self.radio_direct:
            self._nb_prev = (frame.nb_start, frame.nb_count, frame.nb_dist)
        v[0] = t
        if self.pacer is not None:  # real time: SYNC(t) no earlier than t / TICK_HZ after the start
            self.pacer.wait(t)
        self._encode_send(wire.M_SYNC, 0)
        self._collect(t)

    def _collect(self, t: int) -> None:
        n = self.scenario.robots
        fresh = self._fresh
        for k in range(n):
            fresh[k] = False
        # Wait for exactly the nodes that are live now: a lost node that answers again must not
        # stand in for a live one that has not answered yet.
        waiting = [k for k in range(n) if self.configured[k] and not self.lost[k]]
        if self.local:
            self._pump(0)
        else:
            end = time.monotonic() + self.deadline_s
            settled = self.settled
            # A lost node is not waited for; on a line that says when it settled, its answer is still
            # taken in the tick it was meant for, so which ticks it answers does not depend on timing.
            linger = settled is not None and len(waiting) < n
            while not all(fresh[k] for k in waiting) or (linger and not settled()):  # type: ignore[misc]
                left = end - time.monotonic()
                if left <= 0:
                    self.waited_out += 1
                    break
                frame = self.link.recv(left if settled is None else min(left, _SETTLE_POLL_S))
                if frame is not None:
                    self._received(frame)
                elif settled is not None and settled():
                    self.settled_short += 1  # nothing more can come this tick: the rest were lost on the line
                    break
            while True:  # whatever else is already there (heartbeats, late frames)
                frame = self.link.recv(0)
                if frame is None:
                    break
                self._received(frame)
        W = self.watchdog_ticks
        for k in range(n):
            st = self.nodes[k]
            if fresh[k]:
                self._streak[k] = 0
                self._last_cmd_tick[k] = t
                self.cmd_v[k] = self._pending_v[k]
                self.cmd_w[k] = self._pending_w[k]
                continue
            st.missed += 1
            self._streak[k] += 1
            if self._streak[k] == self.lost_after and not self.lost[k]:
                self.lost[k] = True
                st.lost_events += 1
                if not self.local and sum(s.lost_events for s in self.nodes) <= _LOG_FIRST:
                    log.warning("plant: node %d missed %d deadlines in a row at tick %d: not waiting for it until it "
                            "answers", k + 1, self.lost_after, t)
            age = t - self._last_cmd_tick[k]
            if self._last_cmd_tick[k] < 0 or age > W:
                self.cmd_v[k] = 0
                self.cmd_w[k] = 0
                st.watchdog_stops += 1
            else:
                self.max_command_age = max(self.max_command_age, age)

    def states(self) -> list[int]:
        if self.mixed is not None:
            self.mixed.mark(self.state)
        return self.state

    # -- the end ------------------------------------------------------------------------

    def upload_stores(self, timeout_s: float = 5.0) -> list[bytes | None]:
        """Ask every node for its store (a learning controller's newest table); None where none came."""
        n = self.scenario.robots
        self._upload_rx = [XferReceiver(1 << 16) for _ in range(n)]
        self._uploaded = [None] * n
        if self.faulty:
            self.link.active = False  # type: ignore[union-attr]  # the run is over: collect what the nodes hold
        for k in range(n):
            self._v[0] = KIND_STORE
            self._encode_send(wire.M_XFER_UPLOAD, k + 1, wire.XFER_RX)
        end = time.monotonic() + (0 if self.local else timeout_s)
        while any(o is None for o in self._uploaded):
            self._pump(0 if self.local else 0.05)
            if time.monotonic() >= end:
                break
        out, self._upload_rx = self._uploaded, None
        return out

    def _upload_frame(self, k: int, m: int, v: list[int]) -> None:
        rx = self._upload_rx[k] if self._upload_rx else None
        if rx is None:
            return
        done = rx.begin(v[0], v[1], v[2], v[3]) == XFER_OK and rx.done if m == wire.M_XFER_BEGIN else rx.data(v)
        if done and rx.status == XFER_OK and rx.done == KIND_STORE:
            self._uploaded[k] = bytes(rx.buf[:rx.length])

    def finish(self) -> None:
        """NMT stop to every node, close the log (the transport stays the caller's)."""
        self._v[0], self._v[1] = NMT_STOP, 0
        self._encode_send(wire.M_NMT, 0)
        if self.local:
            self.local.poll()
        if self.can_log:
            self.can_log.close()
            self.can_log = None

    def close(self) -> None:
        """Close the log and both transports."""
        if self.can_log:
            self.can_log.close()
            self.can_log = None
        self.link.close()
        if self.local:
            self.local.transport.close()

    def radio_share(self) -> dict:
        """The radio's frames (MSG_TX, MSG_FROM, MSG_RX, MSG_DELIVER) against the rest: frames, bits,
        and how much they add to the bus load of the other traffic (`added_load`: radio bits / other
        bits, against `budget`, the issue's RADIO_LOAD_BUDGET); deliveries by path. A TRACK_DELIVER
        is a TRACK (frames and bits of the other traffic: the TRACK it replaced, exactly) and the
        radio's bits beyond it (`track_delivers` counts them; `frames` does not: they add none)."""
        per = self.bus.summary(None)["messages"]
        frames = sum(per[m]["frames"] for m in RADIO_FRAMES if m in per)
        bits = sum(per[m]["bits"] for m in RADIO_FRAMES if m in per)
        if JOINT_FRAME in per:  # each stands for a TRACK (the other traffic's) and the radio's bytes after it
            bits += per[JOINT_FRAME]["bits"] - self.track_bits
        other = self.bus.bits - bits
        return {"frames": frames, "bits": bits, "other_frames": self.bus.frames - frames, "other_bits": other,
                "added_load": round(bits / other, 4) if other else 0.0, "budget": RADIO_LOAD_BUDGET,
                "messages_sent": self.radio.sent, "deliveries": self.radio.delivered,
                "path": "off the bus (TRACK_DELIVER, MSG_DELIVER)" if self.radio_direct else "relayed (MSG_FROM + MSG_RX)",
                "deliveries_direct": self.deliveries_direct, "deliveries_relayed": self.deliveries_relayed,
                "track_delivers": self.track_delivers}

    def link_summary(self, wall_s: float | None = None) -> dict:
        """The run's link section: what crossed the line the plant used (a CAN bus: frames, bits and
        load at `bitrate`; a serial line: frames, and its own bytes and load as `serial`), per node
        what the plant saw, and (nodes of this process) what the nodes saw (`node_side`)."""
        ticks = max(1, self.clock.tick)
        seconds = ticks / TICK_HZ
        line = self.link.line_summary(seconds, wall_s)  # None: a CAN bus, whose bits the plant counted
        out: dict = {
            "host": self.link.host,
            "nodes": "local" if self.nodes_here else "external",
            "transport": self.link.name,
        }
        if line is None:
            out["bitrate"] = self.bitrate
        out.update({
            "bus": self.bus.summary(seconds, self.bitrate if line is None else None),
            "frames_per_wall_s": round(self.bus.frames / wall_s, 1) if wall_s else None,
            "deadline_s": self.deadline_s,
            "ticks_waited_out": self.waited_out,
            "ticks_settled_early": self.settled_short,
            "watchdog_ticks": self.watchdog_ticks,
            "max_command_age_ticks": self.max_command_age,
            "missed_deadlines": sum(s.missed for s in self.nodes),
            "watchdog_stops": sum(s.watchdog_stops for s in self.nodes),
            "late_frames": sum(s.late for s in self.nodes),
            "repeated_frames": sum(s.repeated for s in self.nodes),
            "malformed_frames": self.malformed,
            "restarts": sum(s.restarts for s in self.nodes),
            "boot_wall_s": round(self.boot_wall_s, 3),
            "per_node": [s.as_dict() for s in self.nodes],
        })
        out["radio"] = self.radio_share()
        out["realtime"] = self.pacer.summary() if self.pacer is not None else None
        if line is not None:
            out[self.link.host] = line
        if self.faulty:
            out["faults"] = self.link.summary()  # type: ignore[union-attr]
        if self.nodes_here:
            out["node_side"] = node_side(self.nodes_here)
        return out


def node_side(group: NodeGroup) -> dict:
    """What the nodes of this process counted: SYNCs they could not step (a frame of the tick
    missing) or saw twice, frames they refused, and (on a serial line) what their end's framing
    refused and skipped."""
    nodes = group.nodes.values()
    out = {
        "incomplete_syncs": sum(r.incomplete for r in nodes),
        "repeated_syncs": sum(r.repeated_syncs for r in nodes),
        "malformed_frames": sum(r.hal.bad_frames for r in nodes),
        "radio_frames": sum(r.hal.radio_frames for r in nodes),
        "inbox_overflow": sum(r.hal.overflow for r in nodes),
    }
    decoder = getattr(group.transport, "decoder", None)  # a serial end's framing (hal.framing)
    if decoder is not None:
        out["refused_frames"] = decoder.refused()
        out["skipped_bytes"] = decoder.skipped
    return out


def _ranges(ids: list[int]) -> str:
    return ", ".join(str(i) for i in ids) if len(ids) < 6 else f"{ids[0]}..{ids[-1]} ({len(ids)})"
