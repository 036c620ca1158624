"""Simulated robot bodies for `lcn bridge`: the pymunk world behind the reference body loop.

`SimBodies` is a `Simulation` without firmware (as simhost.plant.BusPlant is) whose robots each
run `hal.ports.remote.RemoteLoop`, the very loop a physical robot runs, under CPython with a
`SimBoard`: a `hal.ports.remote.Board` whose sensors are the tick's `SensorFrame` (the values the
in-process HAL serves and the plant sends) and whose motors are the simulator's command lists.
The brains are `lcn bridge` processes (or `simhost.bridge.Bridge` objects), one for several
robots or one per robot, at the other end of the links. `think()` is one tick of every body: each
sends its readings and its own SYNC(t) (0x080 + its node id, as a physical robot does), then they
wait together for their DRIVE(t) up to `deadline_ms`; a body without one stops (the watchdog).
`mute` silences bodies for some ticks (a robot that drops out: it sends nothing and hears nothing,
its watchdog stops it every tick, the world does not wait for it), and they rejoin after. Until
every brain has answered once the world holds at tick 0 (`hold_ms`), so the brains may start after
the bodies. With every DRIVE in time, `run()` gives the in-process
`trace_sha256`, LEDs and states.

`remote` picks which robots are bodies (default: all); the others run their firmware here, in
process, exactly as in `simhost.sim.Simulation` (their own HAL and rand() stream), so one bridge
can drive one robot of an eight-robot swarm and the run is still the in-process one (`lcn
sim-robot` is this behind a command line).

Links, each a hal.ports.remote link (`send(can_id, buf, n)`, `poll(sink)`):
- serial: `serial_link(port)`: `hal.ports.remote.SerialLink` (the robot's own COBS framing) over a
  `PortStream` of a pyserial-like port: the master of `simhost.pty_port.pty_pair()` (the
  bridge opens the slave's path), or one end of a `NullModem` (socket://; the bridge opens the
  other), or a real port; one per robot, or one shared by every body (`shared=True`: a radio
  dongle or an RS-485 multi-drop line, every frame carrying its node id);
- CAN: `TransportLink` over a `FrameTransport` (python-can's virtual bus, the socketcand hub),
  one shared by every body (`shared=True`).

Must not import tools.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable, MutableSequence
from typing import Any

from hal.errors import InitError, LinkTimeout
from hal.ports.remote import MS_MASK, Board, RemoteLoop, SerialLink
from simhost.scenario import Scenario
from simhost.sim import FAULT_STATE, Simulation
from simhost.transport import FrameTransport


class SimBoard(Board):
    """Robot `index` of `body` as a `Board`: readings from its SensorFrame, motors into its commands,
    its radio the simulator's (`simhost.radio.Radio`: what it sends is routed as in process, what
    reaches it waits in `held` for the loop to forward)."""

    has_radio = True

    def __init__(self, body: "SimBodies", index: int) -> None:
        self.body = body
        self.index = index
        self.v_limit = body.scenario.v_limit_mm_s
        self.w_limit = body.scenario.w_limit_mrad_s

    def read_floor(self, buf3: MutableSequence[int]) -> int:
        floor = self.body.frame.floor
        k = 3 * self.index
        buf3[0], buf3[1], buf3[2] = floor[k], floor[k + 1], floor[k + 2]
        return 3

    def read_contacts(self) -> int:
        return self.body.frame.obstacle[self.index]

    def read_pose(self, buf3: MutableSequence[int]) -> int:
        buf3[0], buf3[1], buf3[2] = self.body.frame.pose[self.index]
        return 3

    def read_cluster(self, buf2: MutableSequence[int]) -> int:
        f = self.body.frame
        buf2[0] = f.cluster_size[self.index]
        buf2[1] = f.coverage(self.index)
        return 2

    def read_neighbors(self, buf: MutableSequence[int]) -> int:
        f = self.body.frame
        k = self.index
        n = min(f.nb_count[k], len(buf))
        s = f.nb_start[k]
        for m in range(n):
            buf[m] = f.nb_dist[s + m]
        return n

    def radio_send(self, buf: bytes | bytearray, n: int) -> int:
        return self.body.radio.send(self.index, bytes(buf[:n]))

    def radio_recv(self, buf: bytearray, meta2: MutableSequence[int]) -> int:
        held = self.body.radio.held[self.index]
        if not held:
            return 0
        sender, dist, payload = held.popleft()
        n = len(payload)
        buf[:n] = payload
        meta2[0], meta2[1] = sender, dist
        return n

    def set_motors(self, v: int, w: int) -> None:
        k = self.index
        self.body.cmd_v[k] = max(-self.v_limit, min(self.v_limit, v))  # the motors saturate
        self.body.cmd_w[k] = max(-self.w_limit, min(self.w_limit, w))

    def set_led(self, color: int) -> None:
        self.body.cmd_led[self.index] = color

    def ms(self) -> int:
        return int(time.monotonic() * 1000.0) & MS_MASK

    def wait_tick(self) -> None:
        """Nothing: the host steps the world once every body has finished its tick."""


class PortStream:
    """A pyserial port (any URL `simhost.serial_ports.open_port` takes, or the master `PtyPort` of
    `simhost.pty_port.pty_pair()`) as the robot loop's byte stream: `write(buf, n)`,
    `readinto(buf)`, as a MicroPython UART has them.

    Reads never block (the host waits on `fileno()`); once the line is cut (the port raises, a
    socket:// peer leaves) both do nothing and `closed` is set, as a UART with its cable out.
    """

    def __init__(self, port: Any) -> None:
        self.port = port
        self.closed = False
        port.timeout = 0
        sock = getattr(port, "_socket", None)  # socket://: a tick is several small writes, no Nagle
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def fileno(self) -> int:
        return self.port.fileno()

    def write(self, buf: bytes | bytearray, n: int) -> None:
        if self.closed:
            return
        try:
            self.port.write(memoryview(buf)[:n])
        except Exception as exc:
            self._cut(exc)

    def readinto(self, buf: bytearray) -> int:
        if self.closed:
            return 0
        try:
            data = self.port.read(len(buf))
        except Exception as exc:
            self._cut(exc)
            return 0
        k = len(data)
        buf[:k] = data
        return k

    def _cut(self, exc: BaseException) -> None:
        if not isinstance(exc, (OSError, TimeoutError)) and type(exc).__module__.split(".")[0] != "serial":
            raise exc
        self.closed = True

    def close(self) -> None:
        self.closed = True
        try:
            self.port.close()
        except Exception:  # a port that already failed
            pass


def serial_link(port: Any) -> SerialLink:
    """The robot loop's COBS link (hal.ports.remote.SerialLink) over a pyserial-like port."""
    return SerialLink(PortStream(port))


class TransportLink:
    """A `FrameTransport` (a CAN bus) as a robot loop's link; `poll` waits up to `timeout_s`."""

    def __init__(self, transport: FrameTransport, timeout_s: float = 0.002) -> None:
        self.transport = transport
        self.timeout_s = timeout_s

    def send(self, can_id: int, data: bytes | bytearray, n: int) -> None:
        self.transport.send(can_id, bytes(data[:n]))

    def poll(self, sink: Callable[[int, bytes, int], None]) -> int:
        count = 0
        frame = self.transport.recv(self.timeout_s)
        while frame is not None:
            can_id, data = frame
            sink(can_id, data, len(data))
            count += 1
            frame = self.transport.recv(0)
        return count


class SimBodies(Simulation):
    """The robots of `scenario` as bodies, each running `RemoteLoop` on its link (robots not in
    `remote` run their firmware here).

    :param links: one link per remote robot, in the order of `remote` (robot k is node k + 1),
        or with `shared` one for all.
    :param remote: the indexes (0-based) of the robots whose brains are across the links;
        None: every robot.
    :param deadline_ms: how long a tick waits for every DRIVE(t) (wall clock).
    :param hold_ms: until every brain has answered once, resend tick 0 this often.
    :param hold_timeout_s: give up holding after this long (LinkTimeout).
    :param mute: (robot index, first tick, last tick) triples: that body is silent over those ticks.
    """

    def __init__(self, scenario: Scenario, links: list[Any], *, shared: bool = False, remote: list[int] | None = None,
                 deadline_ms: int = 5000, hold_ms: int = 250, hold_timeout_s: float = 60.0,
                 stores: bytes | list[bytes] | None = None, mute: list[tuple[int, int, int]] | None = None) -> None:
        n = scenario.robots
        remote = list(range(n)) if remote is None else sorted(set(remote))
        if not remote or not 0 <= remote[0] <= remote[-1] < n:
            raise InitError(f"sim bodies: the remote robots {[k + 1 for k in remote]} are not ids 1..{n} of the swarm")
        self.remote = remote
        self.local = sorted(set(range(n)) - set(remote))
        # Robots with their firmware here boot as in Simulation (every robot gets a HAL and a
        # controller, in robot order; the remote ones' are never stepped).
        super().__init__(scenario, stores=stores, firmware=bool(self.local))
        if len(links) != (1 if shared else len(remote)):
            raise InitError(f"sim bodies: {len(links)} link(s) for {len(remote)} remote robot(s) "
                            f"({'shared' if shared else 'one each'})")
        self.links = links
        self.shared = shared
        self.deadline_ms = deadline_ms
        self.hold_ms = hold_ms
        self.hold_timeout_s = hold_timeout_s
        self.radio.hold(remote)  # their bodies forward what they hear to their brains
        self.boards = [SimBoard(self, k) for k in remote]
        self.loops = [RemoteLoop(self.boards[i], links[0 if shared else i], k + 1, deadline_ms, hold_ms,
                                 neighbor_capacity=255) for i, k in enumerate(remote)]
        self.holding = hold_ms > 0
        self.hold_rounds = 0
        where = {k: i for i, k in enumerate(remote)}
        self.mute = []  # (loop, first tick, last tick)
        for k, first, last in mute or ():
            if k not in where or not 0 < first <= last:
                raise InitError(f"sim bodies: mute robot {k + 1} ticks {first}..{last}: not a body here, or not "
                                "ticks 1 <= first <= last")
            self.mute.append((self.loops[where[k]], first, last))
        self.muted = [0] * len(self.loops)  # ticks each body was silent
        self.active = list(self.loops)  # the bodies that speak this tick
        self._fds = {}
        if not shared:
            for loop in self.loops:
                stream = getattr(loop.link, "stream", None)
                if stream is None or not hasattr(stream, "fileno"):
                    raise InitError("sim bodies: a link of its own per robot must be serial_link(port) (a port with fileno())")
                self._fds[stream.fileno()] = loop

    def _dispatch(self, can_id: int, data: bytes | bytearray, n: int) -> None:
        for loop in self.active:
            loop.on_frame(can_id, data, n)

    def _send_round(self) -> None:
        for loop in self.active:
            if not loop.got:
                loop.send_readings()
                loop.send_sync()

    def _wait(self, limit_s: float) -> bool:
        """Poll until every body has its DRIVE or limit_s passed; True if all came."""
        loops = self.active
        end = time.monotonic() + limit_s
        while True:
            if all(loop.got for loop in loops):
                return True
            left = end - time.monotonic()
            if left <= 0:
                return False
            if self.shared:
                link = self.links[0]
                stream = getattr(link, "stream", None)  # a shared serial line: wait on its fd, not in a spin
                if stream is None:
                    link.poll(self._dispatch)
                elif stream.closed:
                    time.sleep(min(left, 0.01))
                elif select.select([stream.fileno()], [], [], min(left, 0.05))[0]:
                    link.poll(self._dispatch)
                continue
            live = [fd for fd, loop in self._fds.items()
                    if not loop.got and not loop.link.stream.closed and loop in loops]
            if not live:
                time.sleep(min(left, 0.01))
                continue
            for fd in select.select(live, [], [], min(left, 0.05))[0]:
                self._fds[fd].poll()

    def think(self) -> None:
        loops = self.loops
        tick = self.clock.tick
        self.active = [loop for loop in loops if not any(m is loop and first <= tick <= last
                                                         for m, first, last in self.mute)]
        for i, loop in enumerate(loops):
            self.muted[i] += loop not in self.active
        if self.holding:
            t_end = time.monotonic() + self.hold_timeout_s
            while True:
                self._send_round()
                if self._wait(self.hold_ms / 1000.0):
                    break
                self.hold_rounds += 1
                for loop in self.active:
                    loop.repeats += not loop.got
                if time.monotonic() > t_end:
                    silent = ", ".join(str(loop.node_id) for loop in self.active if not loop.got)
                    raise LinkTimeout(f"sim bodies: no DRIVE from the brain(s) of robot(s) {silent} in "
                                      f"{self.hold_timeout_s:g} s: is each one started, with its robot id, on the "
                                      "same line or bus?")
            self.holding = False
        else:
            self._send_round()
            self._wait(self.deadline_ms / 1000.0)
        self._think_here()
        for k, loop in zip(self.remote, loops):
            if loop.apply():
                self.state[k] = loop.state  # (a stopped robot keeps showing its last state)
            loop.advance()

    def _think_here(self) -> None:
        """One step() of every robot whose firmware runs here; a firmware exception stops that robot only."""
        controllers = self.controllers
        for k in self.local:
            if self.state[k] == FAULT_STATE:
                continue
            try:
                controllers[k].step()
            except Exception as exc:  # firmware bug: as in Simulation.think
                self._fault(k, exc)

    def states(self) -> list[int]:
        controllers = self.controllers
        for k in self.local:
            if self.state[k] != FAULT_STATE:
                self.state[k] = getattr(controllers[k], "state", 0)
        return self.state

    def body_summary(self) -> dict:
        """Per robot: ticks answered, watchdog stops, late DRIVEs, hold rounds, muted ticks, refused frames."""
        out = []
        for loop, muted in zip(self.loops, self.muted):
            refused = getattr(loop.link, "refused", None)
            out.append({"robot": loop.node_id, "answered": loop.answered, "missed": loop.missed, "late": loop.late,
                        "repeats": loop.repeats, "bad_readings": loop.bad_readings, "muted": muted,
                        "refused": refused() if callable(refused) else 0})
        return {"hold_rounds": self.hold_rounds, "per_robot": out,
                "answered": sum(r["answered"] for r in out), "missed": sum(r["missed"] for r in out)}

    def close(self) -> None:
        """Close every link's stream or transport."""
        for link in self.links:
            inner = getattr(link, "stream", None) or getattr(link, "transport", None)
            if inner is not None and hasattr(inner, "close"):
                inner.close()
