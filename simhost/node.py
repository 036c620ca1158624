"""Hardware-in-the-loop nodes on a host: one robot's firmware behind a `LinkHal`, on a transport.

A `NodeRunner` is what a robot's microcontroller does on the bus, written against the same
hal/ classes a board uses (hal.link, hal.xfer), with the host's conveniences: the controller
comes from `firmware.CONTROLLERS`, rand() is the simulator's stream for (seed, robot index),
and problems are logged instead of blinking an LED.

Life of a node:
1. boot: HEARTBEAT(boot), repeated until the plant configures it (and after NMT reset);
2. configuration: a KIND_CONFIG transfer (controller name, robot index, seed, motor limits,
   parameters), then a KIND_STORE transfer if the configuration says one follows; each is
   acknowledged (XFER_ACK with a status); then the controller is built, HEARTBEAT(ready);
3. running: on SYNC(t) with every reading of tick t in, one `step()` and DRIVE(t); a SYNC whose
   readings are incomplete (a frame was lost) gets no answer (the plant's watchdog stops the
   robot for that tick); a repeated SYNC(t) is not stepped twice; HEARTBEAT(running) every
   TICK_HZ steps;
4. a firmware exception stops the controller: HEARTBEAT(fault), and from then on DRIVE(0, 0,
   fault colour, state 255) on every SYNC, as the in-process simulator shows a faulted robot;
5. NMT stop: HEARTBEAT(stopped) and `stopped` is set (the `lcn node` loop then exits).

`NodeGroup` runs several runners on one transport, handing each frame to the node it is for
(the nodes of one process share a bus, as if each had its own controller with an acceptance
filter). `serve()` is the loop of a node process.

Must not import tools.
"""

from __future__ import annotations

import logging
import time
import traceback
from typing import Callable

import numpy as np

from firmware import CONTROLLERS
from firmware.params import Params
from hal import wire
from hal.contract import TICK_HZ
from hal.link import (
    EV_BAD, EV_NMT, EV_SYNC, EV_XFER_BEGIN, EV_XFER_DATA, EV_XFER_UPLOAD,
    HB_BOOT, HB_FAULT, HB_READY, HB_RUNNING, HB_STOPPED, LinkHal,
)
from hal.xfer import (
    KIND_CONFIG, KIND_STORE, XFER_BAD_STORE, XFER_OK, XFER_STATUS_NAMES, XFER_WRONG_CONTROLLER,
    Config, XferReceiver, XferSender,
)
from simhost.simhal import STORE_CAPACITY, robot_rng
from simhost.transport import FrameTransport

log = logging.getLogger("lcn.node")

NMT_STOP, NMT_RESET = wire.NMT_STOP, wire.NMT_RESET_NODE
BOOT_HEARTBEAT_S = 0.25  # an unconfigured node repeats HEARTBEAT(boot) this often (wall clock)
_RAND_BLOCK = 1024
_LOG_FIRST = 20  # malformed frames logged one by one per node, then every 1000th


class RandStream:
    """rand() of robot `index` in a trial with `seed`: the same numbers as the simulator's SimHal."""

    def __init__(self, seed: int, index: int) -> None:
        self._rng = robot_rng(seed, index)
        self._block: list[int] = []
        self._pos = 0

    def __call__(self) -> int:
        if self._pos >= len(self._block):
            self._block = self._rng.integers(0, 65536, size=_RAND_BLOCK, dtype=np.uint32).tolist()
            self._pos = 0
        value = self._block[self._pos]
        self._pos += 1
        return value


def seed_words(seed: int) -> list[int]:
    """A trial seed (0..2**63-1) as 4 16-bit words, low first (the configuration blob's form)."""
    return [(seed >> (16 * k)) & 0xFFFF for k in range(4)]


def seed_from_words(words) -> int:
    return sum(int(words[k]) << (16 * k) for k in range(4))


class NodeRunner:
    """One robot's firmware on a bus. `handle()` each received frame; it sends through `send`."""

    def __init__(self, node_id: int, controller: str, send: Callable[[int, bytes], None],
                 neighbor_capacity: int = 255, store_capacity: int = STORE_CAPACITY) -> None:
        if not 1 <= node_id <= wire.NODE_MAX:
            raise ValueError(f"node id {node_id}: must be 1..{wire.NODE_MAX}")
        if controller not in CONTROLLERS:
            raise ValueError(f"controller {controller!r}: not one of {', '.join(sorted(CONTROLLERS))}")
        self.node_id = node_id
        self.controller_name = controller
        self._name_bytes = controller.encode("ascii")
        self._send = send
        self._neighbor_capacity = neighbor_capacity
        self._store_capacity = store_capacity
        self._buf = bytearray(8)
        self.boots = 0
        self.steps = 0
        self.incomplete = 0  # SYNCs answered with silence: a reading of that tick was missing
        self.repeated_syncs = 0
        self.faults: list[str] = []
        self.stopped = False
        self.hal: LinkHal
        self.reset()

    # -- life cycle ---------------------------------------------------------------------

    def reset(self) -> None:
        """Power-on: forget everything, announce HEARTBEAT(boot)."""
        self.hal = LinkHal(self.node_id, self._neighbor_capacity, self._store_capacity)
        self.rx = XferReceiver(self._store_capacity + 512)
        self.config = Config(64)
        self.sender = XferSender()
        self.controller = None
        self.status = HB_BOOT
        self.code = 0
        self.last_stepped = -1
        self.faulted = False
        self.boots += 1
        self._last_boot_hb = time.monotonic()
        self._heartbeat()

    def _heartbeat(self) -> None:
        n = self.hal.encode_heartbeat(self._buf, self.status, self.code)
        self._send(wire.can_id(wire.HEARTBEAT, self.node_id), bytes(self._buf[:n]))

    def idle(self) -> None:
        """Call when nothing arrived for a while: repeats HEARTBEAT(boot) while unconfigured."""
        if self.status == HB_BOOT and time.monotonic() - self._last_boot_hb >= BOOT_HEARTBEAT_S:
            self._last_boot_hb = time.monotonic()
            self._heartbeat()

    # -- frames -------------------------------------------------------------------------

    def handle(self, can_id: int, data: bytes) -> None:
        hal = self.hal
        ev = hal.feed(can_id, data, len(data))
        if ev == EV_SYNC:
            self._sync()
        elif ev == EV_XFER_BEGIN:
            v = hal.v
            self.rx.begin(v[0], v[1], v[2], v[3])
            if self.rx.done:
                self._transfer_done()
        elif ev == EV_XFER_DATA:
            if self.rx.data(hal.v):
                self._transfer_done()
        elif ev == EV_NMT:
            self._nmt(hal.nmt_command)
        elif ev == EV_XFER_UPLOAD:
            self._upload()
        elif ev == EV_BAD:
            n = hal.bad_frames
            if n <= _LOG_FIRST or n % 1000 == 0:
                log.warning("node %d: dropped frame 0x%03X [%d bytes]: %s (%d malformed so far)", self.node_id,
                            hal.last_error_id & 0x1FFFFFFF, len(data), wire.ERROR_NAMES[-hal.last_error], n)

    def _nmt(self, command: int) -> None:
        if command == NMT_RESET:
            self.reset()
        elif command == NMT_STOP:
            self.status = HB_STOPPED
            self.stopped = True
            self._heartbeat()

    def _sync(self) -> None:
        hal = self.hal
        if self.status not in (HB_READY, HB_RUNNING, HB_FAULT):
            return
        t = hal.sync_tick
        if t == self.last_stepped:
            self.repeated_syncs += 1
            return
        if not hal.complete():
            self.incomplete += 1
            return
        hal.begin_step()
        self.last_stepped = t
        buf = self._buf
        if self.faulted:
            n = hal.encode_fault_drive(buf)
        else:
            try:
                self.controller.step()
                n = hal.encode_drive(buf, getattr(self.controller, "state", 0))
            except Exception as exc:  # firmware bug: stop this robot, keep the node answering
                self._fault(exc, t)
                n = hal.encode_fault_drive(buf)
        self._send(wire.can_id(wire.DRIVE, self.node_id), bytes(buf[:n]))
        self.steps += 1
        if self.status == HB_READY:
            self.status = HB_RUNNING
        if self.steps % TICK_HZ == 0:
            self._heartbeat()

    def _fault(self, exc: BaseException, tick: int) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
        line = f"node {self.node_id} firmware faulted at tick {tick}: {type(exc).__name__}: {exc} ({where}); it is stopped"
        self.faults.append(line)
        log.error(line)
        self.faulted = True
        self.status = HB_FAULT
        self._heartbeat()

    def _ack(self, kind: int, status: int, length: int) -> None:
        v = self.hal.v
        v[0] = kind
        v[1] = status
        v[2] = length
        n = wire.encode(wire.M_XFER_ACK, v, self._buf)
        self._send(wire.can_id(wire.XFER_TX, self.node_id), bytes(self._buf[:n]))

    def _transfer_done(self) -> None:
        rx = self.rx
        kind, status = rx.done, rx.status
        if status == XFER_OK and kind == KIND_CONFIG:
            status = self.config.parse(rx.buf, rx.length)
            if status == XFER_OK and not self.config.name_is(self._name_bytes):
                status = XFER_WRONG_CONTROLLER
            if status == XFER_OK:
                cfg = self.config
                self.hal.v_limit = cfg.v_limit
                self.hal.w_limit = cfg.w_limit
                self.hal.store_len = 0
                self._ack(kind, status, rx.length)
                if cfg.store_len == 0:
                    self._boot_controller()
                return
        elif status == XFER_OK and kind == KIND_STORE:
            if not self.hal.set_store(rx.buf, rx.length):
                status = XFER_BAD_STORE
            else:
                self._ack(kind, status, rx.length)
                self._boot_controller()
                return
        self.code = status
        name = "configuration" if kind == KIND_CONFIG else "store"
        log.warning("node %d: %s transfer refused: %s", self.node_id, name, XFER_STATUS_NAMES[status])
        self._ack(kind, status, rx.got)

    def _boot_controller(self) -> None:
        cfg = self.config
        params = Params()
        if not cfg.apply_params(params, Params.FIELDS):
            self.code = 5
            log.warning("node %d: configuration has %d parameters, this firmware %d", self.node_id, cfg.count,
                        len(Params.FIELDS))
            self._heartbeat()
            return
        self.hal._rand = RandStream(seed_from_words(cfg.seed_words), cfg.index)
        try:
            self.controller = CONTROLLERS[self.controller_name](self.hal, params)
        except Exception as exc:  # a controller that cannot boot: say so, stay unconfigured
            self._fault(exc, -1)
            return
        self.status = HB_READY
        self.code = 0
        self._heartbeat()

    def _upload(self) -> None:
        """Send the store back (XFER_UPLOAD): what a learning controller saved last."""
        learner = getattr(self.controller, "learner", None)
        if learner is not None and not self.faulted and hasattr(learner, "save"):
            learner.save()  # the newest table, not the one of the last periodic save
        self.sender.start(KIND_STORE, self.hal.store, self.hal.store_len)
        cid = wire.can_id(wire.XFER_TX, self.node_id)
        while True:
            n = self.sender.next_frame(self._buf)
            if n <= 0:
                break
            self._send(cid, bytes(self._buf[:n]))


class NodeGroup:
    """Several nodes on one transport, in one process."""

    def __init__(self, transport: FrameTransport, node_ids: list[int], controller: str, **kwargs) -> None:
        self.transport = transport
        send = transport.send
        self.nodes = {nid: NodeRunner(nid, controller, send, **kwargs) for nid in node_ids}
        self._order = [self.nodes[nid] for nid in sorted(self.nodes)]

    def dispatch(self, can_id: int, data: bytes) -> None:
        """Hand one frame to the node it is for (broadcasts to every node, in id order)."""
        if can_id <= 0x7FF and (can_id & 0x780) in (wire.NMT, wire.SYNC):
            for node in self._order:
                node.handle(can_id, data)
            return
        node = self.nodes.get(can_id & 0x7F)
        if node is not None:
            node.handle(can_id, data)
        elif can_id > 0x7FF or (can_id & 0x7F) == 0:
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
