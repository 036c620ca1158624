"""Hardware-in-the-loop nodes on a host: one robot's firmware on a transport, as a board runs it.

`NodeRunner` wraps `hal.node.Node` (the node protocol a board runs: boot, configuration and
Q-table transfers, lockstep steps, faults, NMT; see its docstring) with the host's
conveniences: the controller comes from `firmware.CONTROLLERS`, rand() is the simulator's
stream for (seed, robot index) so a node steps exactly as the in-process robot, and malformed
frames, refused transfers and firmware faults are logged (the first ones one by one).

`NodeGroup` runs several runners on one transport, handing each frame to the node it is for
(the nodes of one process share a bus, as if each had its own controller with an acceptance
filter). Radio frames are the exception, as on a bus: every node hears its peers' MSG_TX and the
DRIVE that closes them (hal.link reads messages off the bus), those from other processes and
those of its neighbours in this process, which the transport never brings back to the process
that sent them. The group hands a frame one of its nodes sent to the others once the frame being
handled has reached every node (a SYNC reaches all nodes before any answers, as on a bus).
`serve()` is the loop of a node process (`lcn node`).

Must not import tools.
"""

from __future__ import annotations

import logging
import time
import traceback
from typing import TYPE_CHECKING, Callable


from firmware import CONTROLLERS
from firmware.params import Params
from hal import wire
from hal.contract import TICK_HZ
from hal.link import HB_BOOT
from hal.node import EVT_BAD_FRAME, EVT_REFUSED, Node
from hal.xfer import KIND_CONFIG, XFER_STATUS_NAMES, pack_config
from simhost.simhal import STORE_CAPACITY, RandStream
from simhost.transport import FrameTransport

if TYPE_CHECKING:
    from simhost.scenario import Scenario

log = logging.getLogger("lcn.node")

NMT_STOP, NMT_RESET = wire.NMT_STOP, wire.NMT_RESET_NODE  # the plant's commands
BOOT_HEARTBEAT_S = 0.25  # an unconfigured node repeats HEARTBEAT(boot) this often (wall clock)
_LOG_FIRST = 20  # malformed frames logged one by one per node, then the 100th, 1000th, 10000th...


def worth_logging(n: int) -> bool:
    """Whether the n-th occurrence of a repeated problem gets a log line: the first `_LOG_FIRST`,
    then each power of ten (a flood of a million bad frames logs 25 lines, not a thousand)."""
    return n <= _LOG_FIRST or (n >= 100 and str(n).rstrip("0") == "1")


def seed_words(seed: int) -> list[int]:
    """A trial seed (0..2**63-1) as 4 16-bit words, low first (the configuration blob's form)."""
    return [(seed >> (16 * k)) & 0xFFFF for k in range(4)]


def seed_from_words(words) -> int:
    return sum(int(words[k]) << (16 * k) for k in range(4))


def config_blob(sc: "Scenario", params: Params, index: int, store_len: int) -> bytes:
    """The KIND_CONFIG blob of robot `index` of `sc` (hal.xfer.pack_config): what a plant sends a
    node, and what `lcn bridge` configures its own controller with."""
    name = sc.controller.encode("ascii")
    values = [int(getattr(params, f)) for f in Params.FIELDS]
    buf = bytearray(64 + len(name) + 4 * len(values))
    n = pack_config(buf, name, index, seed_words(sc.seed), sc.v_limit_mm_s, sc.w_limit_mrad_s, store_len, values)
    return bytes(buf[:n])


class NodeRunner:
    """One robot's firmware on a bus (a `hal.node.Node` with the host's controllers, rand() and logs).

    `handle()` each received frame; it transmits through `send(can_id, data)`.
    """

    def __init__(self, node_id: int, controller: str, send: Callable[[int, bytes], None],
                 neighbor_capacity: int = 255, store_capacity: int = STORE_CAPACITY) -> None:
        if not 1 <= node_id <= wire.NODE_MAX:
            raise ValueError(f"node id {node_id}: must be 1..{wire.NODE_MAX}")
        if controller not in CONTROLLERS:
            raise ValueError(f"controller {controller!r}: not one of {', '.join(sorted(CONTROLLERS))}")
        self.node_id = node_id
        self.controller_name = controller
        self.faults: list[str] = []
        self._send = send
        self.local_resets = 0
        self._last_boot_hb = time.monotonic()
        self.node = Node(node_id, controller.encode("ascii"), self._transmit, self._boot_controller,
                         neighbor_capacity=neighbor_capacity, store_capacity=store_capacity,
                         heartbeat_steps=TICK_HZ, on_event=self._event, on_fault=self._fault)

    def _transmit(self, can_id: int, buf: bytearray, n: int) -> None:
        self._send(can_id, bytes(buf[:n]))

    # the Node's state, for reports
    hal = property(lambda self: self.node.hal)
    steps = property(lambda self: self.node.steps)
    incomplete = property(lambda self: self.node.incomplete)
    repeated_syncs = property(lambda self: self.node.repeated_syncs)
    boots = property(lambda self: self.node.boots)
    status = property(lambda self: self.node.status)
    controller = property(lambda self: self.node.controller)

    @property
    def stopped(self) -> bool:
        return bool(self.node.stopped)

    def reset(self) -> None:
        """Back to power-on here (not on the plant's word): counted apart from the plant's resets."""
        self.local_resets += 1
        self.node.reset()

    @property
    def plant_resets(self) -> int:
        """NMT resets from the plant: one at the start of every run the node joins, one more each time
        it was configured again (it came back after a cut or a restart)."""
        return self.node.boots - 1 - self.local_resets  # boots = power-on + every reset

    def boots_line(self) -> str:
        """`2 boot(s) (power-on + 1 reset by the plant, ...)`: why a node booted more than once."""
        p, k = self.plant_resets, self.local_resets
        why = [f"{p} reset(s) by the plant, which resets every node as a run starts and when one rejoins"] if p else []
        why += [f"{k} reset(s) between runs (--stay)"] if k else []
        return f"{self.node.boots} boot(s) ({' + '.join(['power-on', *why])})"

    def handle(self, can_id: int, data: bytes) -> None:
        self.node.handle(can_id, data, len(data))

    def idle(self) -> None:
        """Call when nothing arrived for a while: repeats HEARTBEAT(boot) while unconfigured."""
        if self.node.status == HB_BOOT and time.monotonic() - self._last_boot_hb >= BOOT_HEARTBEAT_S:
            self._last_boot_hb = time.monotonic()
            self.node.heartbeat()

    def _boot_controller(self, node: Node):
        cfg = node.config
        params = Params()
        if not cfg.apply_params(params, Params.FIELDS):
            raise ValueError(f"the configuration has {cfg.count} parameters, this firmware {len(Params.FIELDS)}")
        node.hal._rand = RandStream(seed_from_words(cfg.seed_words), cfg.index)
        return CONTROLLERS[self.controller_name](node.hal, params)

    def _event(self, code: int, a: int, b: int) -> None:
        if code == EVT_BAD_FRAME:
            n = self.node.hal.bad_frames
            if worth_logging(n):
                log.warning("node %d: dropped frame 0x%03X: %s (%d malformed so far)", self.node_id, b & 0x1FFFFFFF,
                            wire.ERROR_NAMES[-a], n)
        elif code == EVT_REFUSED:
            what = "configuration" if a == KIND_CONFIG else "store"
            log.warning("node %d: %s transfer refused: %s", self.node_id, what, XFER_STATUS_NAMES[b])

    def _fault(self, exc: BaseException, tick: int) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
        when = "at boot" if tick < 0 else f"at tick {tick}"
        line = f"node {self.node_id} firmware faulted {when}: {type(exc).__name__}: {exc} ({where}); it is stopped"
        self.faults.append(line)
        log.error(line)


class NodeGroup:
    """Several nodes on one transport, in one process."""

    def __init__(self, transport: FrameTransport, node_ids: list[int], controller: str, **kwargs) -> None:
        self.transport = transport
        self._echo: list[tuple[int, bytes]] = []  # radio frames sent here, for the other nodes here
        self._talking = 0  # the node whose MSG_TX was the last frame sent here (0: none)
        self._peers = len(node_ids) > 1
        self.nodes = {nid: NodeRunner(nid, controller, self._send, **kwargs) for nid in node_ids}
        self._order = [self.nodes[nid] for nid in sorted(self.nodes)]

    def _send(self, can_id: int, data: bytes) -> None:
        self.transport.send(can_id, data)
        if not self._peers:
            return
        fn = can_id & 0x780
        # A DRIVE matters to peers only after MSG_TX frames (it closes them): a silent run echoes nothing.
        if fn == wire.MSG_TX or (fn == wire.DRIVE and self._talking == can_id & 0x7F):
            self._echo.append((can_id, data))
        self._talking = can_id & 0x7F if fn == wire.MSG_TX else 0

    def dispatch(self, can_id: int, data: bytes) -> None:
        """Hand one frame to the node it is for (broadcasts to every node, in id order; a radio
        frame to every node but its sender), then the radio frames the nodes here sent meanwhile."""
        self._dispatch(can_id, data)
        echo = self._echo
        while echo:
            self._dispatch(*echo.pop(0))

    def _dispatch(self, can_id: int, data: bytes) -> None:
        fn = can_id & 0x780
        if can_id <= 0x7FF and (fn == wire.NMT or fn == wire.SYNC):
            for node in self._order:
                node.handle(can_id, data)
            return
        sender = can_id & 0x7F
        if can_id <= 0x7FF and sender and (fn == wire.MSG_TX or fn == wire.DRIVE):
            for node in self._order:
                if node.node_id != sender:
                    node.handle(can_id, data)
            return
        node = self.nodes.get(sender)
        if node is not None:
            node.handle(can_id, data)
        elif can_id > 0x7FF or sender == 0:
            self._order[0].handle(can_id, data)  # no node's to take (a foreign or node-0 id): counted once

    def poll(self) -> int:
        """Handle every frame waiting on the transport; return how many."""
        recv = self.transport.recv
        dispatch = self.dispatch
        count = 0
        while True:
            frame = recv(0)
            if frame is None:
                return count
            count += 1
            dispatch(*frame)

    def serve(self, stop_after_s: float | None = None, poll_s: float = 0.05) -> None:
        """The loop of a node process: until every node got NMT stop (or stop_after_s passed)."""
        t_end = None if stop_after_s is None else time.monotonic() + stop_after_s
        recv = self.transport.recv
        while not all(n.stopped for n in self._order):
            if t_end is not None and time.monotonic() > t_end:
                return
            frame = recv(poll_s)
            if frame is not None:
                self.dispatch(*frame)
            for node in self._order:
                node.idle()
