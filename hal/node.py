"""`Node`: what a robot's microcontroller runs on the bus, around its controller and `LinkHal`.

The protocol side of a hardware-in-the-loop node, the same on a board (MicroPython) and on a
host (simhost.node adds logging, the simulator's rand() and the controller registry):

1. boot: HEARTBEAT(boot); the owner repeats `heartbeat()` while `status == HB_BOOT`;
2. configuration: a KIND_CONFIG transfer (controller name, robot index, seed, motor limits,
   parameters) and, if it says so, a KIND_STORE transfer (the Q-table blob), each answered
   with XFER_ACK(status); then `boot_controller(node)` (the owner's function: it builds the
   controller from `node.config` and `node.hal`, and returns it) and HEARTBEAT(ready);
   `configure(blob, n, store, store_n)` does the same from a blob the owner holds (lcn bridge);
3. running: on SYNC(t) with every reading of tick t in, one `step()`, the radio messages it sent
   (MSG_TX, in send order) and DRIVE(t); a SYNC with
   a reading missing is left unanswered (`incomplete`), a repeated SYNC(t) is not stepped twice;
   HEARTBEAT(running) every `heartbeat_steps` steps;
4. a firmware exception stops the controller: `on_fault(exc, tick)`, HEARTBEAT(fault), and from
   then on DRIVE(0, 0, fault colour, state 255) on every SYNC;
5. NMT reset: back to 1; NMT stop: HEARTBEAT(stopped), `stopped` = 1;
6. XFER_UPLOAD: the store goes back as a KIND_STORE transfer (a learner saves first).

`send(can_id, buf, n)` is the owner's transmit function; `buf` is reused, copy it if you queue.
Hand `handle` every frame on the bus, the peers' MSG_TX and DRIVE too: the radio's MSG_DELIVER (or TRACK_DELIVER)
names messages the node read off the bus itself (hal.link; `radio_peers` sizes what it keeps).
`on_event(code, a, b)` (optional) hears about malformed frames (EVT_BAD_FRAME, error code, id)
and refused transfers (EVT_REFUSED, kind, status).

MicroPython-compatible: imports only hal; nothing is allocated per frame or per step once the
node is configured (the transfers' buffers are sized at construction).
"""

from hal import wire
from hal.compat import const
from hal.link import (
    EV_BAD, EV_NMT, EV_SYNC, EV_XFER_BEGIN, EV_XFER_DATA, EV_XFER_UPLOAD,
    HB_BOOT, HB_FAULT, HB_READY, HB_RUNNING, HB_STOPPED, LinkHal,
)
from hal.xfer import KIND_CONFIG, KIND_STORE, XFER_BAD_CONFIG, XFER_BAD_STORE, XFER_OK, XFER_WRONG_CONTROLLER
from hal.xfer import Config, XferReceiver, XferSender

EVT_BAD_FRAME = const(1)
EVT_REFUSED = const(2)
FAULT_STATE = const(255)


class Node:
    """One robot's firmware on a bus.

    :param node_id: 1..127.
    :param name: the controller's name as bytes (a configuration for another is refused).
    :param send: transmit function, send(can_id, buf, n).
    :param boot_controller: boot_controller(node) -> controller; may raise (a boot fault).
    """

    def __init__(self, node_id, name, send, boot_controller, neighbor_capacity=32, store_capacity=4096,
                 max_params=64, rand=None, heartbeat_steps=30, on_event=None, on_fault=None,
                 radio_peers=wire.NODE_MAX):
        self.node_id = node_id
        self.name = name
        self.send = send
        self.boot_controller = boot_controller
        self.on_event = on_event
        self.on_fault = on_fault
        self.heartbeat_steps = heartbeat_steps
        self.buf = bytearray(8)
        self.mbuf = bytearray(8)  # a MSG_TX being sent (buf holds the DRIVE meanwhile)
        self.hal = LinkHal(node_id, neighbor_capacity, store_capacity, rand, radio_peers)
        self.rx = XferReceiver(store_capacity + 512)
        self.config = Config(max_params)
        self.sender = XferSender()
        self.id_drive = wire.can_id(wire.DRIVE, node_id)
        self.id_heartbeat = wire.can_id(wire.HEARTBEAT, node_id)
        self.id_xfer = wire.can_id(wire.XFER_TX, node_id)
        self.id_msg = wire.can_id(wire.MSG_TX, node_id)
        self.boots = 0
        self.steps = 0
        self.incomplete = 0
        self.repeated_syncs = 0
        self.stopped = 0
        self.controller = None
        self.status = HB_BOOT
        self.code = 0
        self.last_stepped = -1
        self.faulted = 0
        self.reset()

    def reset(self):
        """Power-on state: no controller, no configuration; announces HEARTBEAT(boot)."""
        self.controller = None
        self.status = HB_BOOT
        self.code = 0
        self.last_stepped = -1
        self.faulted = 0
        self.stopped = 0
        hal = self.hal
        hal.store_len = 0
        hal.tick = 0
        hal.cmd_v = 0
        hal.cmd_w = 0
        hal.cmd_led = 0
        hal.reset_radio()
        self.boots += 1
        self.heartbeat()

    def heartbeat(self):
        n = self.hal.encode_heartbeat(self.buf, self.status, self.code)
        self.send(self.id_heartbeat, self.buf, n)

    def handle(self, can_id, data, n):
        """Take one received frame."""
        hal = self.hal
        ev = hal.feed(can_id, data, n)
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
            if hal.nmt_command == wire.NMT_RESET_NODE:
                self.reset()
            elif hal.nmt_command == wire.NMT_STOP:
                self.status = HB_STOPPED
                self.stopped = 1
                self.heartbeat()
        elif ev == EV_XFER_UPLOAD:
            self._upload()
        elif ev == EV_BAD and self.on_event is not None:
            self.on_event(EVT_BAD_FRAME, hal.last_error, hal.last_error_id)

    def _sync(self):
        hal = self.hal
        if self.status != HB_READY and self.status != HB_RUNNING and self.status != HB_FAULT:
            return
        t = hal.sync_tick
        if t == self.last_stepped:
            self.repeated_syncs += 1
            return
        if not hal.complete():
            self.incomplete += 1
            return
        if self.controller is None:
            return  # a boot fault: nothing to step
        hal.begin_step()
        self.last_stepped = t
        buf = self.buf
        if self.faulted:
            n = hal.encode_fault_drive(buf)
        else:
            try:
                self.controller.step()
                n = hal.encode_drive(buf, getattr(self.controller, "state", 0))
            except Exception as exc:  # firmware bug: stop this robot, keep the node answering
                self._fault(exc, t)
                n = hal.encode_fault_drive(buf)
        # What the step sent before DRIVE: the plant takes a node's messages with its DRIVE(t)
        # (a step that raised keeps what it sent before, as in process).
        for k in range(hal.out_count):
            m = hal.outbox_frame(k, self.mbuf)
            self.send(self.id_msg, self.mbuf, m)
        hal.out_count = 0
        self.send(self.id_drive, buf, n)
        self.steps += 1
        if self.status == HB_READY:
            self.status = HB_RUNNING
        if self.steps % self.heartbeat_steps == 0:
            self.heartbeat()

    def _fault(self, exc, tick):
        self.faulted = 1
        self.status = HB_FAULT
        if self.on_fault is not None:
            self.on_fault(exc, tick)
        self.heartbeat()

    def _ack(self, kind, status, length):
        v = self.hal.v
        v[0] = kind
        v[1] = status
        v[2] = length
        n = wire.encode(wire.M_XFER_ACK, v, self.buf)
        self.send(self.id_xfer, self.buf, n)

    def _take_config(self, buf, n):
        """Parse and check a configuration blob; set the motor limits. XFER_OK or a refusal."""
        status = self.config.parse(buf, n)
        if status == XFER_OK and not self.config.name_is(self.name):
            status = XFER_WRONG_CONTROLLER
        if status == XFER_OK:
            self.hal.v_limit = self.config.v_limit
            self.hal.w_limit = self.config.w_limit
            self.hal.store_len = 0
        return status

    def configure(self, blob, n, store, store_n):
        """Configure and boot from a blob held here, not transferred (a brain that configures its
        own controller: lcn bridge), with the checks of a KIND_CONFIG transfer (and KIND_STORE
        when store_n > 0). Returns XFER_OK, or the refusal code (kept in `code`); a controller
        that faults at boot is reported through on_fault and leaves `controller` None."""
        status = self._take_config(blob, n)
        if status == XFER_OK and store_n != self.config.store_len:
            status = XFER_BAD_CONFIG
        if status == XFER_OK and store_n and not self.hal.set_store(store, store_n):
            status = XFER_BAD_STORE
        if status != XFER_OK:
            self.code = status
            return status
        self._boot()
        return XFER_OK

    def _transfer_done(self):
        rx = self.rx
        kind = rx.done
        status = rx.status
        if status == XFER_OK and kind == KIND_CONFIG:
            status = self._take_config(rx.buf, rx.length)
            if status == XFER_OK:
                self._ack(kind, status, rx.length)
                if self.config.store_len == 0:
                    self._boot()
                return
        elif status == XFER_OK and kind == KIND_STORE:
            if self.hal.set_store(rx.buf, rx.length):
                self._ack(kind, status, rx.length)
                self._boot()
                return
            status = XFER_BAD_STORE
        self.code = status
        if self.on_event is not None:
            self.on_event(EVT_REFUSED, kind, status)
        self._ack(kind, status, rx.got)

    def _boot(self):
        try:
            self.controller = self.boot_controller(self)
        except Exception as exc:  # a controller that cannot boot: a fault, said in the heartbeat
            self.code = XFER_BAD_CONFIG
            self.controller = None
            self._fault(exc, -1)
            return
        self.status = HB_READY
        self.code = 0
        self.heartbeat()

    def _upload(self):
        learner = getattr(self.controller, "learner", None)
        if learner is not None and not self.faulted:
            learner.save()  # the newest table, not the one of the last periodic save
        self.sender.start(KIND_STORE, self.hal.store, self.hal.store_len)
        while True:
            n = self.sender.next_frame(self.buf)
            if n <= 0:
                break
            self.send(self.id_xfer, self.buf, n)
