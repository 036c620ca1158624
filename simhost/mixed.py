"""Mixed swarms: some robots' bodies are real, their poses reported, the rest simulated.

`PhysicalBodies` turns the robots named physical (0-based indexes) of a `simhost.world.World`
into bodies that follow a `PoseSource` instead of their motors: each such body loses its
traction joints and becomes very heavy (`PHYSICAL_MASS`), so the simulated robots bump into it
and are stopped by it as by a wall, and it is not pushed (the real robot is not pushed by a
simulated one); each tick it is put where its pose report says, with zero velocity. This is
the issue's "kinematic body driven to the reported pose" built from a dynamic body: turning a
pymunk body KINEMATIC moves it into Chipmunk's list of other bodies and would reorder the
batch records simhost.world reads every robot from (robots first, then the control bodies).
A pose lands within about 1e-9 mm of the report (the contact solver's share on a 1e12 mass).

Every sensor (floor, contacts, neighbours E, the tracker's cluster values, the radio's
neighbour pairs) and every metric reads the world's positions, so they cover all robots.

Tick t (`follow`, called in `Simulation.act` before the physics step): the source is told the
commands of tick t (`PoseSource.drive`: the in-process stand-in integrates them; a real robot
or a stand-in across the line drives its own motors and ignores this), then asked for the
poses of tick t + 1 (`PoseSource.poses`, waiting up to `deadline_s`). A robot without one in
time is late (counted) and stays where it was last seen; `lost_after` late ticks in a row make
it lost (counted, shown as LOST_STATE in the recorded states: the trace) until a pose comes
again. Before tick 0 (`start`) every physical robot's first pose is waited for (`start_s`).

Pose sources:
- `StandIn`: the physical robots' bodies as a world of their own in this process, the plant's
  mirrored: there the physical robots are dynamic robots dragged by their DRIVE commands (as in
  simhost.world) and every other robot is a heavy body held at the pose of its POSE reading (what
  a robot on the bus hears), so a stand-in robot meets walls, obstacles and the simulated robots
  as a simulated one would. Its report is its pose after the physics step, plus optional noise
  (Gaussian, mm and rad, seeded per robot from (trial seed, robot id)) and jitter (a report's
  delay, uniform in 0..jitter_ms; in process, one past the deadline is late). The same model runs
  behind a command (simhost.stand_in, `lcn stand-in`) across a CAN bus and the tracker input
  below, and gives the same poses.
- `UdpPoseInput`: the tracker input (a camera tracker, or robots' odometry): UDP datagrams of text
  lines ``tick id x y heading`` (tick: the tick the pose is for, the plant's tick counter; id: the
  robot id 1..N; x, y in mm from the arena's top-left corner, y down; heading in radians from +x
  towards +y), any number of lines per datagram. `repr` floats round-trip exactly.
  A camera knows no tick: its lines are unstamped, ``- id x y heading`` or ``id x y heading``
  (four fields). For tick t the plant takes robot k's newest unstamped pose read by the time it
  asks, if it was read no more than the deadline before it asked; otherwise it waits up to the
  deadline for one, and without one robot k is late for t (counted in `too_old`). One camera frame
  may serve two ticks (counted in `reused`): "late" is the pose's age, not the lack of a new one.
  (Age counts from when the plant read the datagram: it reads the socket each tick, so a pose
  waiting in the socket is up to one tick older than counted.) A pose stamped for the very tick
  wins over an unstamped one. With `lcn run --realtime` (simhost.pacing) tick t is t / TICK_HZ of
  wall time, so the newest pose is the pose of now.

What equals what (tests/test_mixed.py): with no noise and no jitter, a physical robot of the
stand-in moves exactly as the simulated robot would until it touches a simulated robot (there the
heavy bodies differ from two dynamic ones: neither side is pushed), so a run without such a
contact has the all-simulated `trace_sha256` (seeds 0 and 3 over 10,000 ticks, robots 3 and 5,
did); and the same mixed run across processes (`lcn node`, `lcn stand-in` on a socketcand hub, the
UDP input) has the in-process mixed run's hash whatever the contacts: the line adds nothing.

Must not import tools.
"""

from __future__ import annotations

import math
import socket
import time
from typing import Callable, Protocol

import numpy as np

from hal.errors import InitError
from simhost.placement import place_robots
from simhost.scenario import Scenario
from simhost.world import World

#: A physical robot's body mass (and moment factor): nothing simulated can move it.
PHYSICAL_MASS = 1e12
#: The recorded state of a lost physical robot (the controllers' states stay below it).
LOST_STATE = 254


class PoseSource(Protocol):
    """Where the physical robots' poses come from (see the module docstring)."""

    def drive(self, k: int, v_mm_s: int, w_mrad_s: int, tick: int) -> None:
        """Robot k's command of `tick` (a source that drives nothing ignores it)."""

    def poses(self, tick: int, wanted: list[int], deadline_s: float) -> dict[int, tuple[float, float, float]]:
        """Poses (x mm, y mm, heading rad) for `tick` of every robot that came in time, waiting up to
        `deadline_s` for those in `wanted` (a lost robot's pose is taken when it is there, not waited for)."""
        ...

    def close(self) -> None:
        """Free what the source opened."""


def parse_ids(text: str, n: int) -> list[int]:
    """'3,5' or '2-4,7' (robot ids 1..n) as sorted 0-based indexes; InitError in one line."""
    out: set[int] = set()
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = part.split("-", 1)
                lo, hi = int(a), int(b)
            else:
                lo = hi = int(part)
            if lo > hi:
                raise ValueError
            out.update(range(lo, hi + 1))
    except ValueError:
        raise InitError(f"--physical {text!r}: want robot ids such as 3,5 or 2-4 (1..{n})") from None
    if not out or min(out) < 1 or max(out) > n:
        raise InitError(f"--physical {text!r}: robot ids are 1..{n} for this scenario's {n} robots")
    if len(out) == n:
        raise InitError(f"--physical {text!r}: every robot physical leaves nothing to simulate; name fewer ids")
    return sorted(k - 1 for k in out)


class StandIn:
    """The physical robots' bodies as a world of their own (see the module docstring).

    The stand-in's world is the plant's mirrored: the physical robots are its simulated robots
    (dynamic, dragged by their DRIVE commands as in `simhost.world`), every other robot is a heavy
    body held at the pose the plant's POSE readings give it (mm, mrad: what a robot on the bus
    hears; `observe`). So a physical robot meets walls, obstacles and the simulated robots as an
    all-simulated one would, one tick behind them; its pose for tick t + 1 is its place after the
    physics step of tick t, and what is reported is that pose plus the noise.

    :param physical: 0-based indexes; every robot starts at the scenario's placement.
    :param noise_mm, noise_rad: standard deviation of the reported pose's error (the true pose is kept).
    :param jitter_ms: each report is delayed by U(0, jitter_ms) ms: a stand-in across a line sleeps
        it (simhost.stand_in); in process a delay past the plant's deadline makes the pose late.
    """

    def __init__(self, sc: Scenario, physical: list[int], *, noise_mm: float = 0.0, noise_rad: float = 0.0,
                 jitter_ms: float = 0.0) -> None:
        if not all(math.isfinite(v) and v >= 0 for v in (noise_mm, noise_rad, jitter_ms)):
            raise InitError("stand-in: noise and jitter are finite and >= 0 (mm, rad, ms)")
        n = sc.robots
        xy, heading = place_robots(n, sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, sc.seed, sc.obstacles)
        self.world = World(sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, xy, heading, sc.obstacles)
        self.physical = sorted(set(physical))
        self.others = [k for k in range(n) if k not in self.physical]
        make_heavy(self.world, self.others)
        r = float(sc.robot_radius_mm)
        self.box = (r, float(sc.arena_width_mm) - r, r, float(sc.arena_height_mm) - r)
        self.noise_mm, self.noise_rad, self.jitter_ms = float(noise_mm), float(noise_rad), float(jitter_ms)
        self.cmd_v = [0] * n
        self.cmd_w = [0] * n
        self.seen: list | None = None  # the others' POSE readings (x mm, y mm, heading mrad) of this tick
        self.stepped = 0  # the tick the world is at
        # One stream per robot: (trial seed, robot id), as each robot's rand().
        self.rng = {k: np.random.default_rng([sc.seed, k + 1, 0x5057]) for k in self.physical}

    def observe(self, tick: int, poses) -> None:
        """The POSE readings of `tick` (every robot's, indexable by robot index)."""
        self.seen = [tuple(poses[k]) for k in range(self.world.n)]

    def drive(self, k: int, v_mm_s: int, w_mrad_s: int, tick: int) -> None:
        self.cmd_v[k] = v_mm_s
        self.cmd_w[k] = w_mrad_s

    def step(self) -> None:
        """One physics step: the others put at their readings, the physical robots driven."""
        w = self.world
        if self.seen is not None:
            for k in self.others:
                x, y, h = self.seen[k]
                hold_at(w, k, float(x), float(y), h * 1e-3)
        w.step(np.array(self.cmd_v, dtype=np.int64), np.multiply(np.array(self.cmd_w, dtype=np.int64), 1e-3))
        self.stepped += 1

    def true_pose(self, k: int) -> tuple[float, float, float]:
        x, y, h = self.world.state[k, 0:3]
        return float(x), float(y), float(h)

    def report(self, k: int) -> tuple[tuple[float, float, float], float]:
        """Robot k's reported pose now and its delay in ms (the draws of one report, in fixed order)."""
        x, y, h = self.true_pose(k)
        rng = self.rng[k]
        if self.noise_mm > 0 or self.noise_rad > 0:
            dx, dy, dh = rng.normal(0.0, 1.0, 3)
            lo_x, hi_x, lo_y, hi_y = self.box
            x = min(max(x + dx * self.noise_mm, lo_x), hi_x)
            y = min(max(y + dy * self.noise_mm, lo_y), hi_y)
            h = h + dh * self.noise_rad
        delay = float(rng.uniform(0.0, self.jitter_ms)) if self.jitter_ms > 0 else 0.0
        return (x, y, h), delay

    def poses(self, tick: int, wanted: list[int], deadline_s: float) -> dict[int, tuple[float, float, float]]:
        if tick == 0:  # the start: the placement itself (no draw; noise starts with the first move)
            return {k: self.true_pose(k) for k in self.physical}
        while self.stepped < tick:
            self.step()
        out = {}
        for k in self.physical:  # one report per robot and tick, waited for or not: the draws stay aligned
            pose, delay = self.report(k)
            if delay <= deadline_s * 1000.0:
                out[k] = pose
        return out

    def close(self) -> None:
        pass


def make_heavy(world: World, robots: list[int]) -> None:
    """Robots of `world` as bodies put in place from outside: no traction joints, a mass nothing moves."""
    space = world.space
    for k in robots:
        body = world.bodies[k]
        for c in list(body.constraints):
            space.remove(c)
        body.mass = PHYSICAL_MASS
        body.moment = PHYSICAL_MASS * body.moment


def hold_at(world: World, k: int, x: float, y: float, heading: float) -> None:
    """Put heavy robot k at (x, y, heading) at rest (its velocity in `state` too: `World.step` writes it back)."""
    body = world.bodies[k]
    body.position = (x, y)
    body.angle = heading
    body.velocity = (0.0, 0.0)
    body.angular_velocity = 0.0
    world.state[k, 3:6] = 0.0


def pose_line(tick: int, robot_id: int, pose: tuple[float, float, float]) -> str:
    """One tracker line: ``tick id x y heading`` (repr floats: exact)."""
    return f"{tick} {robot_id} {pose[0]!r} {pose[1]!r} {pose[2]!r}\n"


class UdpPoseInput:
    """The tracker input on a UDP port (see the module docstring); `port` 0 picks a free one.

    Lines for an older tick than asked are stale (counted in `stale`) and dropped; a line that does
    not parse is counted in `bad` and dropped (a tracker's stray output must not stop a run).
    Unstamped lines (a camera's, see the module docstring) are counted in `unstamped`, the poses
    taken from them in `taken_unstamped` (`reused`: one taken again for a later tick), the ticks a
    wanted robot's newest one was older than the deadline in `too_old`.

    :param clock: seconds, monotonic: when a datagram was read, and the deadline's clock.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise InitError(f"pose input: cannot listen on udp {host}:{port} ({exc.strerror}); pick another "
                            "--pose-udp port") from None
        self.address = self.sock.getsockname()
        self.held: dict[int, tuple[int, tuple[float, float, float]]] = {}  # robot -> (tick, pose), newest
        self.stale = 0
        self.bad = 0
        self.lines = 0
        # Unstamped poses (a camera's): robot -> (clock when read, pose, taken already), the newest read.
        self.newest: dict[int, tuple[float, tuple[float, float, float], bool]] = {}
        self.unstamped = 0  # unstamped lines read
        self.taken_unstamped = 0  # ... poses taken from them (one per robot and tick at most)
        self.reused = 0  # ... of which a pose already taken for an earlier tick (no newer one came, not too old)
        self.too_old = 0  # ticks a wanted robot's newest unstamped pose was older than the deadline

    def drive(self, k: int, v_mm_s: int, w_mrad_s: int, tick: int) -> None:
        """Nothing: a real robot (or a stand-in across the line) drives its own motors."""

    def _take(self, data: bytes) -> None:
        now = self.clock()
        for line in data.decode("ascii", "replace").splitlines():
            parts = line.split()
            if not parts:
                continue
            # ``tick id x y heading``, or unstamped ``- id x y heading`` / ``id x y heading`` (a camera's)
            unstamped = len(parts) == 4 or parts[0] == "-"
            if len(parts) == 4:
                parts = ["-", *parts]
            try:
                t = -1 if unstamped else int(parts[0])
                rid = int(parts[1])
                pose = (float(parts[2]), float(parts[3]), float(parts[4]))
                if len(parts) != 5 or not all(math.isfinite(v) for v in pose) or (unstamped and rid < 1):
                    raise ValueError
            except (ValueError, IndexError):
                self.bad += 1
                continue
            self.lines += 1
            if unstamped:
                self.unstamped += 1
                self.newest[rid - 1] = (now, pose, False)
                continue
            old = self.held.get(rid - 1)
            if old is None or t >= old[0]:
                self.held[rid - 1] = (t, pose)

    def _ready(self, k: int, tick: int, cutoff: float) -> bool:
        """Robot k has a pose for `tick`: a stamped one for it (or later), or an unstamped one read
        at or after `cutoff`."""
        h = self.held.get(k)
        if h is not None and h[0] >= tick:
            return True
        u = self.newest.get(k)
        return u is not None and u[0] >= cutoff

    def poses(self, tick: int, wanted: list[int], deadline_s: float) -> dict[int, tuple[float, float, float]]:
        clock = self.clock
        start = clock()
        end = start + deadline_s
        cutoff = start - deadline_s  # an unstamped pose read before this is too old for this tick
        held = self.held
        self._drain()  # what came since the last tick first: the newest unstamped pose is the one taken
        while True:
            if all(self._ready(k, tick, cutoff) for k in wanted):
                break
            left = end - clock()
            if left <= 0:
                break
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except (socket.timeout, TimeoutError):
                break
            self._take(data)
        self._drain()
        out = {}
        for k, (t, pose) in held.items():
            if t == tick:
                out[k] = pose
            elif t < tick and k in wanted and k not in self.newest:
                self.stale += 1
        for k, (read, pose, taken) in self.newest.items():
            if k in out:
                continue  # a pose stamped for this very tick wins over a camera's
            if read < cutoff:
                if k in wanted:
                    self.too_old += 1
                continue
            out[k] = pose
            self.taken_unstamped += 1
            if taken:
                self.reused += 1
            else:
                self.newest[k] = (read, pose, True)
        return out

    def _drain(self) -> None:
        """Take whatever datagrams are already there, without waiting."""
        self.sock.setblocking(False)
        try:
            while True:
                self._take(self.sock.recv(65536))
        except (BlockingIOError, InterruptedError):
            pass

    def close(self) -> None:
        self.sock.close()


class PhysicalBodies:
    """The physical robots of `world` following `source` (see the module docstring)."""

    def __init__(self, world, physical: list[int], source: PoseSource, *, deadline_s: float = 0.05,
                 lost_after: int = 3, start_s: float = 10.0) -> None:
        if not physical or not 0 <= min(physical) <= max(physical) < world.n:
            raise InitError(f"physical robots {[k + 1 for k in physical]}: not ids 1..{world.n} of the swarm")
        self.world = world
        self.physical = sorted(set(physical))
        self.source = source
        self.deadline_s = float(deadline_s)
        self.lost_after = int(lost_after)
        self.start_s = float(start_s)
        make_heavy(world, self.physical)
        n = len(self.physical)
        self.reports = [0] * n  # poses taken
        self.late = [0] * n  # ticks without a pose in time
        self.lost_events = [0] * n
        self.lost_ticks = [0] * n
        self.lost_spans: list[list[list[int]]] = [[] for _ in range(n)]  # [first, last] tick of each loss
        self._streak = [0] * n
        self.lost = [False] * n
        self.max_jump_mm = 0.0
        # A pose off the arena floor (a tracker's glitch, a robot lifted off) is clamped onto it, and
        # counted: the world's invariants (inside the arena) hold for the bodies the plant places.
        r = world.robot_radius_mm
        self.box = (r, world.width_mm - r, r, world.height_mm - r)
        self.clamped = 0

    def start(self) -> None:
        """Put every physical robot at its pose of tick 0 (InitError if one never comes)."""
        got = self.source.poses(0, self.physical, self.start_s)
        missing = [k + 1 for k in self.physical if k not in got]
        if missing:
            raise InitError(f"physical robot(s) {missing}: no pose for tick 0 in {self.start_s:g} s; is the tracker "
                            "(or the stand-in) sending to the plant's pose input?")
        self._place(got)
        self.world.refresh()

    def _place(self, got: dict[int, tuple[float, float, float]]) -> None:
        w = self.world
        lo_x, hi_x, lo_y, hi_y = self.box
        for k, (x, y, h) in got.items():
            if not (lo_x <= x <= hi_x and lo_y <= y <= hi_y):
                self.clamped += 1
                x, y = min(max(x, lo_x), hi_x), min(max(y, lo_y), hi_y)
            body = w.bodies[k]
            self.max_jump_mm = max(self.max_jump_mm, math.hypot(x - body.position.x, y - body.position.y))
            hold_at(w, k, x, y, h)

    def follow(self, tick: int, cmd_v: list[int], cmd_w: list[int], frame=None) -> None:
        """Before the physics step of `tick`: the readings and commands to the source, the poses of
        tick + 1 in place. `frame`: the tick's SensorFrame (its POSE readings go to a source that
        observes them, the in-process stand-in; one across the bus reads them off the bus)."""
        src = self.source
        observe = getattr(src, "observe", None)
        if observe is not None and frame is not None:
            observe(tick, frame.pose)
        for k in self.physical:
            src.drive(k, cmd_v[k], cmd_w[k], tick)
        wanted = [k for i, k in enumerate(self.physical) if not self.lost[i]]
        # A lost robot is not waited for, but a pose of it that is there is taken (it rejoins).
        got = src.poses(tick + 1, wanted, self.deadline_s)
        got = {k: p for k, p in got.items() if k in self.physical}
        self._place(got)
        state = self.world.state
        for i, k in enumerate(self.physical):
            state[k, 3:6] = 0.0  # world.step writes these back: the body stays where it was put
            if k in got:
                self.reports[i] += 1
                self._streak[i] = 0
                self.lost[i] = False
                continue
            self.late[i] += 1
            self._streak[i] += 1
            if self._streak[i] == self.lost_after:
                self.lost[i] = True
                self.lost_events[i] += 1
                self.lost_spans[i].append([tick + 1, tick + 1])
            if self.lost[i]:
                self.lost_ticks[i] += 1
                self.lost_spans[i][-1][1] = tick + 1

    def mark(self, states: list[int]) -> None:
        """Show lost physical robots as LOST_STATE in the recorded states."""
        for i, k in enumerate(self.physical):
            if self.lost[i]:
                states[k] = LOST_STATE

    def summary(self) -> dict:
        per = [{"robot": k + 1, "poses": self.reports[i], "late": self.late[i], "lost_events": self.lost_events[i],
                "lost_ticks": self.lost_ticks[i], "lost_spans": self.lost_spans[i], "lost_at_end": self.lost[i]}
               for i, k in enumerate(self.physical)]
        out = {"robots": [k + 1 for k in self.physical], "deadline_s": self.deadline_s, "lost_after": self.lost_after,
               "late_poses": sum(self.late), "lost_events": sum(self.lost_events),
               "max_jump_mm": round(self.max_jump_mm, 3), "clamped_poses": self.clamped, "per_robot": per}
        for name in ("stale", "bad", "lines", "unstamped", "taken_unstamped", "reused", "too_old"):
            if hasattr(self.source, name):
                out[f"input_{name}"] = getattr(self.source, name)
        return out


def attach(sim, physical: list[int], source: PoseSource, **options) -> PhysicalBodies:
    """Make robots `physical` of simulation `sim` (any host's) follow `source` from tick 0 on."""
    if sim.clock.tick != 0:
        raise InitError("physical robots: attach them before the run's first tick")
    bodies = PhysicalBodies(sim.world, physical, source, **options)
    bodies.start()
    sim.mixed = bodies
    return bodies
