"""Stand-in bodies for the physical robots of a mixed run, in a process of their own (`lcn stand-in`).

`StandInLoop` listens on the plant's CAN bus (any `FrameTransport`: the socketcand hub in tests,
a real bus) for the DRIVE frames of its robots, as a real robot's motors take its firmware's
commands, moves each robot with `simhost.mixed.StandIn` (the same seeded model, noise and jitter
as in process) and reports the new pose to the plant's tracker input (`simhost.mixed.UdpPoseInput`,
UDP lines ``tick id x y heading``), as a camera tracker would:

- before the run, the tick-0 poses every `hello_s` until the first DRIVE (the plant waits for them
  before its first tick, and may start after the stand-in);
- DRIVE(t) of robot k (its tick16 extended from the last tick seen): move k, report its pose for
  t + 1, after its jitter delay (a real sleep: a pose past the plant's deadline is late there);
- NMT stop (the plant's `finish`), or `timeout_s` without a frame: the end.

With no noise and no jitter a run whose physical robots are these bodies gives the trace of the
same run with the model in process (`lcn run --stand-in`): the line and the tracker input add nothing.

Must not import tools.
"""

from __future__ import annotations

import socket
import struct
import time

from hal import wire
from simhost.mixed import StandIn, pose_line
from simhost.node import NMT_STOP
from simhost.scenario import Scenario
from simhost.transport import FrameTransport


class StandInLoop:
    """Robots `physical` (0-based) of `sc` as stand-in bodies on `transport`, reporting to `pose_to`."""

    def __init__(self, sc: Scenario, physical: list[int], transport: FrameTransport, pose_to: tuple[str, int], *,
                 noise_mm: float = 0.0, noise_rad: float = 0.0, jitter_ms: float = 0.0, hello_s: float = 0.1,
                 timeout_s: float = 30.0) -> None:
        self.model = StandIn(sc, physical, noise_mm=noise_mm, noise_rad=noise_rad, jitter_ms=jitter_ms)
        self.physical = sorted(set(physical))
        self.transport = transport
        self.pose_to = pose_to
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.hello_s = hello_s
        self.timeout_s = timeout_s
        n = sc.robots
        self.seen = [(0, 0, 0)] * n  # every robot's last POSE reading from the plant
        self.tick = 0  # the tick whose DRIVEs are awaited
        self.got: dict[int, tuple[int, int]] = {}  # physical robot -> (v, w) of that tick
        self.drives = 0
        self.reports = 0
        self.short_steps = 0  # ticks stepped without every physical robot's DRIVE (the plant moved on)
        self.started = False

    def _hello(self) -> None:
        """The tick-0 poses, exactly (no draw: noise starts with the first move)."""
        lines = "".join(pose_line(0, k + 1, self.model.true_pose(k)) for k in self.physical)
        self.sock.sendto(lines.encode("ascii"), self.pose_to)

    def _step(self) -> None:
        """Tick `tick` of the bodies: the others at their readings, every physical robot driven, the poses out."""
        t = self.tick
        model = self.model
        model.observe(t, self.seen)
        for k in self.physical:
            v, w = self.got.get(k, (0, 0))  # no DRIVE: the robot's own watchdog stops it
            model.drive(k, v, w, t)
        self.short_steps += len(self.got) < len(self.physical)
        model.step()
        for k in self.physical:
            pose, delay = model.report(k)
            if delay > 0:
                time.sleep(delay / 1000.0)
            self.sock.sendto(pose_line(t + 1, k + 1, pose).encode("ascii"), self.pose_to)
            self.reports += 1
        self.got = {}
        self.tick = t + 1

    def run(self) -> str:
        """Serve until the plant stops; why it ended ('stopped' or 'timeout')."""
        last = time.monotonic()
        next_hello = 0.0
        physical = set(self.physical)
        while True:
            now = time.monotonic()
            if not self.started and now >= next_hello:
                self._hello()
                next_hello = now + self.hello_s
            frame = self.transport.recv(self.hello_s)
            if frame is None:
                if time.monotonic() - last > self.timeout_s:
                    return "timeout"
                continue
            last = time.monotonic()
            can_id, data = frame
            fn = wire.function_of(can_id)
            node = can_id - fn
            if fn == wire.POSE and 1 <= node <= len(self.seen) and len(data) >= 7:
                _seq, x, y, h = struct.unpack_from("<BHHH", data)
                self.seen[node - 1] = (x, y, h)
            elif fn == wire.SYNC and node == 0 and len(data) >= 4:
                t = struct.unpack_from("<I", data)[0]
                while self.started and self.tick < t:  # the plant moved on without some DRIVE
                    self._step()
                self.tick = max(self.tick, t)
            elif fn == wire.NMT and len(data) >= 1 and data[0] == NMT_STOP and self.started:
                return "stopped"
            elif fn == wire.DRIVE and node - 1 in physical and len(data) >= 8:
                v, w, _led, _state, tick16 = struct.unpack_from("<hhBBH", data)
                if tick16 != self.tick & 0xFFFF:
                    continue  # a late DRIVE, for a tick already stepped
                self.started = True
                self.drives += 1
                self.got[node - 1] = (v, w)
                if len(self.got) == len(self.physical):
                    self._step()

    def close(self) -> None:
        self.sock.close()
        self.transport.close()
