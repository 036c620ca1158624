"""Stand-in bodies for the physical robots of a mixed run, in a process of their own (`lcn stand-in`).

`StandInLoop` listens on the plant's CAN bus (any `FrameTransport`: the socketcand hub in tests,
python-can's virtual bus, a real bus) for the DRIVE frames of its robots. Each physical robot is
a body running `hal.ports.remote.FollowLoop`, the loop a real robot of a mixed run runs on its
board, whose `Board` (`StandInBoard`) has the motors of `simhost.mixed.StandIn` (the same seeded
model, noise and jitter as in process); the new poses go to the plant's tracker input
(`simhost.mixed.UdpPoseInput`, UDP lines ``tick id x y heading``), as a camera tracker would:

- before the run, the tick-0 poses every `hello_s` until the first DRIVE (the plant waits for them
  before its first tick, and may start after the stand-in);
- each DRIVE frame of a physical robot goes to its body's loop (a real robot hears every frame and
  keeps only its own DRIVE), which applies it to the motors (`StandIn.drive`); once each physical robot has applied its DRIVE(t) (tick16 of the tick awaited)
  the world steps and each pose for t + 1 is reported, after its jitter delay (a real sleep: a pose
  past the plant's deadline is late there);
- SYNC(t') of the plant past the tick awaited (it moved on without some DRIVE): the bodies
  without theirs stop (`FollowLoop.watchdog`) and the world steps up to t';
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
from hal.ports.remote import MS_MASK, Board, FollowLoop
from simhost.mixed import StandIn, pose_line
from simhost.node import NMT_STOP
from simhost.scenario import Scenario
from simhost.transport import FrameTransport


class StandInBoard(Board):
    """Physical robot `k`'s board in the stand-in: its motors are the model's (no sensors: a
    following robot reads none)."""

    def __init__(self, host: "StandInLoop", k: int) -> None:
        self.host = host
        self.k = k

    def set_motors(self, v: int, w: int) -> None:
        self.host.model.drive(self.k, v, w, self.host.tick)

    def ms(self) -> int:
        return int(time.monotonic() * 1000.0) & MS_MASK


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
        # One body per physical robot, running the loop of a real one (hal.ports.remote.FollowLoop)
        self.bodies = {k: FollowLoop(StandInBoard(self, k), None, k + 1) for k in self.physical}
        self.got: set[int] = set()  # physical robots whose DRIVE of that tick is on their motors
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
            if k not in self.got:  # no DRIVE: the robot's own watchdog stops it
                self.bodies[k].watchdog()
        self.short_steps += len(self.got) < len(self.physical)
        model.step()
        for k in self.physical:
            pose, delay = model.report(k)
            if delay > 0:
                time.sleep(delay / 1000.0)
            self.sock.sendto(pose_line(t + 1, k + 1, pose).encode("ascii"), self.pose_to)
            self.reports += 1
        self.got = set()
        self.tick = t + 1

    def run(self) -> str:
        """Serve until the plant stops; why it ended ('stopped' or 'timeout')."""
        last = time.monotonic()
        next_hello = 0.0
        bodies = self.bodies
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
            elif fn == wire.DRIVE and node - 1 in bodies:
                body = bodies[node - 1]
                body.on_frame(can_id, data, len(data))
                if not body.apply():
                    continue  # not a DRIVE the robot takes (a repeat, an old one, malformed)
                if body.tick16 != self.tick & 0xFFFF:
                    continue  # on its motors, but for a tick already stepped: the next DRIVE replaces it
                self.started = True
                self.drives += 1
                self.got.add(node - 1)
                if len(self.got) == len(self.physical):
                    self._step()

    def watchdog_stops(self) -> int:
        """Ticks a body was stopped by its watchdog (the plant moved on without its DRIVE)."""
        return sum(body.missed for body in self.bodies.values())

    def late_drives(self) -> int:
        """DRIVEs older than one a body had already taken (dropped by its loop)."""
        return sum(body.late for body in self.bodies.values())

    def close(self) -> None:
        self.sock.close()
        self.transport.close()
