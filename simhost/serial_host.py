"""`lcn run --host serial`: every robot's firmware on a node across a serial line (COBS frames).

`SerialHost` opens the plant's end (`simhost.serial_link.open_serial`). With external nodes that
is `LinkOptions.serial_port` (a robot, or `lcn node --serial-port` at the other end of `lcn
serial-pair`); with local nodes it is a pty pair made for the run (simhost.pty_port), the nodes
serving its master end in a thread (simhost.node_thread). `fault_flip` corrupts bytes on the line
during the run only (the boot, the configuration and the tables' upload get through).

With local nodes the plant also knows when a tick has settled (the thread handled every byte the
plant wrote, and the plant read every byte the thread answered): a tick whose frames were lost
to flipped bytes then costs the line's round trip instead of the whole deadline, and a run
without faults is unchanged (every DRIVE comes before the line settles). Registered in
simhost.links.HOSTS.

Must not import tools.
"""

from __future__ import annotations

from typing import Callable

from hal.errors import InitError
from simhost.links import LinkHost, LinkOptions
from simhost.node_thread import NodeThread
from simhost.pty_port import pty_pair
from simhost.scenario import Scenario
from simhost.serial_link import SerialTransport, open_serial
from simhost.sim import RunResult, Simulation


class SerialHost(LinkHost):
    """The nodes across a serial line (see the module docstring)."""

    name = "serial"

    def __init__(self, sc: Scenario, options: LinkOptions) -> None:
        super().__init__(sc, options)
        o = options
        self.thread: NodeThread | None = None
        kw = {"flip": o.fault_flip, "flip_seed": sc.seed}
        if o.nodes == "external":
            if not o.serial_port:  # (lcn run says it in its own words first)
                raise InitError("serial host: external nodes need the plant's end of the line (serial_port)")
            self.serial = open_serial(o.serial_port, o.baud, silence_s=max(2.0, 2 * o.deadline_s), **kw)
        else:
            path, master = pty_pair()
            try:
                self.serial = open_serial(path, o.baud, **kw)
            except BaseException:
                master.close()
                raise
            nodes_end = SerialTransport(master, f"pty master of {path}", o.baud, reopen_s=None)
            self.thread = NodeThread(nodes_end, list(range(1, sc.robots + 1)), sc.controller).start()
        self.serial.flipping = False  # until the run starts
        self.transport = self.serial

    def plant_options(self) -> dict:
        if self.thread is None:
            return {}
        return {"nodes_here": self.thread.group, "settled": self._settled}

    def _settled(self) -> bool:
        """No more frames can come this tick: the plant's end wrote all it has, the nodes' end read
        all of it, and the plant's end read all the nodes wrote after handling it."""
        s = self.thread.settled  # type: ignore[union-attr]
        end = self.serial
        return s is not None and not end.buffered() and s[0] >= end.bytes_out and end.bytes_in >= s[1]

    def run(self, sim: Simulation, record_every: int, progress: Callable[[int, int], None] | None = None) -> RunResult:
        self.serial.flipping = self.options.fault_flip > 0  # the run's bytes, not the boot's nor the upload's
        try:
            return super().run(sim, record_every, progress)
        finally:
            self.serial.flipping = False

    def finish(self, sim: Simulation) -> list[bytes | None]:
        blobs = super().finish(sim)
        self.serial.flush()  # the NMT stop
        thread = self.thread
        if thread is not None:
            if not thread.join(5.0):
                self.warnings.append("the local nodes did not stop within 5 s")
            elif thread.error is not None:
                self.warnings.append(f"the local nodes ended early: {thread.error}")
        return blobs

    def close(self) -> None:
        super().close()
        if self.thread is not None:
            self.thread.stop()
            self.thread.transport.close()
