"""The closed loop of one simulated trial: sensors -> every robot's firmware -> physics.

Tick t, in this fixed order:
1. the sensor model reads every robot's state (positions at tick t) into one `SensorFrame`;
2. every robot's controller `step()`s, in robot order, through its own `SimHal`;
3. the radio routes the messages sent in step 2 with step 1's neighbour pairs (simhost.radio),
   due at t + 1 (+ the scenario's radio latency); the world applies all commands at once and
   steps physics by 1 / TICK_HZ; t += 1. The next tick's step 1 puts due messages in the inboxes.
Metrics are taken at ticks 0, K, 2K, ... (K = record_every) from the frame of step 1, and at
the last tick. A command takes effect in the physics step after it (Chipmunk integrates
positions before it solves velocities): one tick of actuation latency, as on a real robot.

A firmware exception stops that robot only: it is shown in LED_FAULT with state FAULT_STATE,
drives nothing from then on, and the fault (robot, tick, exception, file:line) is kept in
`faults`; the run goes on.

Physical invariants (simhost/invariants.py: inside the arena, finite, no faster than the motors
allow) are checked at every recorded tick; a violation raises `InvariantError` and no result.

Determinism: one thread, fixed order, fixed dt, seeded placement and rand(): the same scenario
gives the same `trace_sha256` (SHA-256 of the float64 x, y of every robot at every tick) in
every process.

`run()` keeps the garbage collector off the built world's objects (`simhost.gc_pause`: frozen
for the run, the caller's gc state given back after it, whatever the way out).

Must not import tools.
"""

from __future__ import annotations

import hashlib
import math
import struct
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from firmware import CONTROLLERS
from hal.errors import InitError, LcnError
from hal.palette import LED_FAULT
from simhost.field import Field
from simhost.gc_pause import frozen_gc
from simhost.invariants import InvariantChecker, InvariantError
from simhost.metrics import METRIC_COLUMNS, time_to_one_cluster, time_to_stable_cluster
from simhost.placement import place_robots
from simhost.radio import Radio
from simhost.recording import RecordingSimHal, write_recording
from simhost.scenario import Scenario
from simhost.sensors import SensorModel
from simhost.simhal import SimClock, SimHal, point, run_steps
from simhost.world import World

FAULT_STATE = 255


def int64_of(n: int) -> Callable[[list[int]], np.ndarray]:
    """A function that makes a command list of `n` ints a read-only int64 array (the same values
    as np.array(values, dtype=int64)).

    struct.pack into n native int64s, then np.frombuffer: CPU time, best of 7 x 3,000 calls, 2.97
    against 8.74 us for np.fromiter with the count at 512 robots (np.array 14.4); 0.42 against
    0.40 at 8. (np.fromiter was already the best of np.array and array("q"): 7.2 against 8.4
    and 9.3 us at 512, 54 against 65 and 68 at 4,096.) A value that is not an int is refused
    (struct.error); the HALs store only ints."""
    pack = struct.Struct(f"{n}q").pack

    def as_int64(values: list[int]) -> np.ndarray:
        return np.frombuffer(pack(*values), np.int64)

    return as_int64


@dataclass
class Fault:
    robot: int
    tick: int
    error: str
    where: str

    def line(self) -> str:
        return f"robot {self.robot} faulted at tick {self.tick}: {self.error} ({self.where}); it is stopped, the run goes on"


@dataclass
class RunResult:
    """What one trial produced. Arrays are [T] or [T, N] over the recorded ticks."""

    scenario: Scenario
    metrics: list[tuple]  # rows in METRIC_COLUMNS order
    tick: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    led: np.ndarray
    state: np.ndarray
    trace_sha256: str
    wall_s: float
    faults: list[Fault] = field(default_factory=list)
    #: The radio's totals (`simhost.radio.Radio.summary`), when the firmware sent a message.
    radio: dict | None = None

    def column(self, name: str) -> np.ndarray:
        k = METRIC_COLUMNS.index(name)
        return np.array([row[k] for row in self.metrics])

    def summary(self) -> dict[str, Any]:
        last = dict(zip(METRIC_COLUMNS, self.metrics[-1]))
        ticks = self.column("tick")
        clusters = self.column("clusters")
        n = self.scenario.robots
        steps = n * self.scenario.ticks
        return {
            "controller": self.scenario.controller,
            "seed": self.scenario.seed,
            "robots": n,
            "ticks": self.scenario.ticks,
            "final": last,
            "time_to_one_cluster": time_to_one_cluster(ticks, clusters),
            "time_to_stable_cluster": time_to_stable_cluster(ticks, clusters),
            "best_union_mm2": n * math.pi * self.scenario.coverage_radius_mm**2,
            "faults": [f.__dict__ for f in self.faults],
            "wall_s": round(self.wall_s, 3),
            "robot_steps_per_s": round(steps / self.wall_s, 1) if self.wall_s > 0 else None,
            "trace_sha256": self.trace_sha256,
            **({"radio": self.radio} if self.radio else {}),
        }


def build_field(sc: Scenario) -> Field:
    kind = sc.field_kind
    w, h = sc.arena_width_mm, sc.arena_height_mm
    if kind == "cone":
        return Field.cone(w, h, sc.field.resolution, sc.field_sampling)
    if kind == "quadrants":
        return Field.quadrants(w, h, sc.field_sampling)
    if kind == "image":
        return Field.image(sc.image_path, w, h, sc.field_sampling)
    return Field.uniform(w, h, sc.field.value)


class Simulation:
    """One trial of `scenario`, advanced with `step()` or run to the end with `run()`.

    :param controller_cls: a controller class to use instead of the scenario's (tests use it
        to run a scripted or deliberately broken controller).
    :param stores: each robot's non-volatile store at boot (a Q-table blob, say): one bytes for
        every robot, or a list with one per robot.
    :param shared_table: learning controllers share robot 0's Q-table (a training mode: on
        real robots every table is a robot's own).
    :param record_io: record every robot's HAL traffic (`simhost.recording`), for `save_recording`.
    :param firmware: False builds the world, sensors and parameters only, with no HAL and no
        controller: a host whose firmware runs elsewhere (`simhost.plant`, over a bus)
        overrides `think()` and `states()`.
    """

    def __init__(
        self,
        scenario: Scenario,
        controller_cls: type | None = None,
        stores: bytes | list[bytes] | None = None,
        shared_table: bool = False,
        record_io: bool = False,
        firmware: bool = True,
    ) -> None:
        sc = scenario
        self.scenario = sc
        n = sc.robots
        self.field = build_field(sc)
        xy, heading = place_robots(n, sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, sc.seed, sc.obstacles)
        self.world = World(sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, xy, heading, sc.obstacles)
        self.sensors = SensorModel(
            self.field, sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm,
            sc.coverage_radius_mm, n, sc.obstacles,
        )
        self.tau_floor = self.field.wall_band_max(float(sc.coverage_radius_mm))
        self.params = sc.firmware_params(self.tau_floor)
        self.clock = SimClock()
        self.cmd_v = [0] * n
        self.cmd_w = [0] * n
        self._w_rad = np.zeros(n, dtype=np.float64)  # act()'s turn rates, rad/s
        self._as_int64 = int64_of(n)
        #: A numpy-path swarm's sensor frame and physics step share the headings' cos and sin
        #: (`World.heading_trig`): (tick, world refresh count, cos, sin) as sense() made them.
        self._share_trig = n > self.sensors.python_max
        self._trig: tuple | None = None
        self.cmd_led = [0] * n
        self.radio = Radio(n, sc.seed, sc.radio_loss, sc.radio_latency_ticks)
        if stores is None or isinstance(stores, (bytes, bytearray)):
            stores = [bytes(stores or b"")] * n
        if len(stores) != n:
            raise InitError(f"stores: {len(stores)} given for {n} robots")
        self.stores = [bytes(b) for b in stores]  # each robot's store at boot, for hosts that ship it
        self.hals: list = []
        self.controllers: list = []
        self.record_io = record_io
        if firmware:
            self._boot_firmware(controller_cls, stores, shared_table)
        self.state = [0] * n
        self.faults: list[Fault] = []
        self._active = list(range(n))
        self._hash = hashlib.sha256()
        self._hash.update(np.ascontiguousarray(self.world.xy).tobytes())
        self.frame = None
        #: Physical robots following reported poses (`simhost.mixed.attach`); None: all simulated.
        self.mixed = None

    def _boot_firmware(self, controller_cls, stores, shared_table) -> None:
        """One HAL and one controller per robot, booted in robot order."""
        sc = self.scenario
        n = sc.robots
        hal_cls = RecordingSimHal if self.record_io else SimHal
        self.hals = [
            hal_cls(k, self.clock, self.cmd_v, self.cmd_w, self.cmd_led, sc.v_limit_mm_s, sc.w_limit_mrad_s, sc.seed,
                   store=bytearray(stores[k]), radio=self.radio)
            for k in range(n)
        ]
        cls = controller_cls if controller_cls is not None else CONTROLLERS[sc.controller]
        for hal in self.hals:
            try:
                self.controllers.append(cls(hal, self.params))
            except InitError:
                raise
            except Exception as exc:  # a controller that cannot boot is a set-up error, not a fault
                raise InitError(f"controller {sc.controller!r} failed to start: {type(exc).__name__}: {exc}") from exc
        if shared_table:
            learners = self.learners()
            if not learners:
                raise InitError(f"shared_table: controller {sc.controller!r} does not learn")
            for learner in learners[1:]:
                learner.q.values = learners[0].q.values

    @property
    def tick(self) -> int:
        return self.clock.tick

    def learners(self) -> list:
        """Each robot's `firmware.learner.Learner`, or [] for a controller that does not learn."""
        return [c.learner for c in self.controllers if getattr(c, "learner", None) is not None]

    def save_recording(self, path) -> "Path":
        """Write the HAL traffic recorded so far (needs record_io=True)."""
        if not self.record_io:
            raise InitError("save_recording: this simulation was not started with record_io=True")
        return write_recording(path, self.scenario.controller, self.clock.tick, self.params, self.hals)

    def state_bytes(self) -> int:
        """The controller's state in bytes per robot (its own `nbytes()`), 0 if it does not say."""
        c = self.controllers[0] if self.controllers else None
        return int(c.nbytes()) if c is not None and hasattr(c, "nbytes") else 0

    def sense(self):
        """Step 1: compute this tick's readings for every robot."""
        w = self.world
        if self._share_trig:
            trig = w.heading_trig()
            self._trig = (self.clock.tick, w.refreshes, trig)
            frame = self.sensors.frame(w.xy, w.heading, None, trig)
        else:
            frame = self.sensors.frame(w.xy, w.heading)
        if frame is not self.frame:  # (the same frame again for a swarm standing still)
            point(self.hals, frame)
            self.frame = frame
        if self.radio.pending:
            self.radio.deliver(self.clock.tick)
        return frame

    def think(self) -> None:
        """Step 2: every live robot's firmware runs once."""
        if self.record_io:
            tick = self.clock.tick
            for k in self._active:
                self.hals[k].begin_tick(tick)
        cache = getattr(self, "_steps", None)  # (the live robots, their bound step methods)
        if cache is None or cache[0] is not self._active:
            controllers = self.controllers
            cache = self._steps = (self._active, [controllers[k].step for k in self._active])
        steps = cache[1]
        # One native loop over pre-bound methods (`simhost.simhal.run_steps`); a firmware
        # exception stops that robot only, and the loop goes on with the next one.
        dead = False
        start = 0
        raised: list = []
        while True:
            k = run_steps(steps, start, raised)
            if k < 0:
                break
            self._fault(self._active[k], raised.pop())  # firmware bug: stop this robot, keep the run going
            dead = True
            start = k + 1
        if dead:
            self._active = [k for k in self._active if self.state[k] != FAULT_STATE]

    def act(self) -> None:
        """Step 3: route this tick's messages, apply every command and step physics one tick."""
        if self.radio.out_src:
            self.radio.collect(self.frame, self.clock.tick)
        # As int64 arrays, which numpy converts exactly: v in the world's multiply by the
        # heading's cosine, w here into a buffer made once (the same floats as astype(float64)
        # then * 1e-3 gave).
        world = self.world
        if self.mixed is not None:  # the physical robots' commands out, their next poses in (simhost.mixed)
            self.mixed.follow(self.clock.tick, self.cmd_v, self.cmd_w, self.frame)
        as_int64 = self._as_int64
        v = as_int64(self.cmd_v)
        w = np.multiply(as_int64(self.cmd_w), 1e-3, out=self._w_rad)
        shared = self._trig
        if shared is not None and shared[0] == self.clock.tick and shared[1] == world.refreshes and self.mixed is None:
            # The headings sense() took their cos and sin of, this tick, not moved since.
            world.step(v, w, shared[2])
        else:
            world.step(v, w)
        self._trig = None
        self._hash.update(world.xy_contiguous())
        self.clock.tick += 1

    def step(self) -> None:
        self.sense()
        self.think()
        self.act()

    def _fault(self, k: int, exc: BaseException) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
        self.faults.append(Fault(k, self.clock.tick, f"{type(exc).__name__}: {exc}", where))
        self.state[k] = FAULT_STATE
        self.cmd_v[k] = 0
        self.cmd_w[k] = 0
        self.cmd_led[k] = LED_FAULT

    def states(self) -> list[int]:
        """Every robot's controller state (FAULT_STATE for a faulted one)."""
        out = self.state
        controllers = self.controllers
        for k in self._active:
            out[k] = getattr(controllers[k], "state", 0)
        if self.mixed is not None:
            self.mixed.mark(out)
        return out

    def metrics_row(self, frame=None) -> tuple:
        """This tick's metrics (METRIC_COLUMNS order), reusing the frame's neighbour pairs (and
        its union shares, when the tracker computed the coverage this tick)."""
        w = self.world
        if frame is None:
            frame = self.sensors.frame(w.xy, w.heading)
        m = frame.metrics(float(self.scenario.coverage_radius_mm))
        return (self.clock.tick,) + tuple(m[c] for c in METRIC_COLUMNS[1:])

    def run(self, record_every: int = 10, progress: Callable[[int, int], None] | None = None) -> RunResult:
        """Run to scenario.ticks; record metrics and the trace every `record_every` ticks."""
        if record_every < 1:
            raise ValueError("record_every must be >= 1")
        total = self.scenario.ticks
        rows: list[tuple] = []
        rec_tick: list[int] = []
        rec_x, rec_y, rec_h, rec_led, rec_state = [], [], [], [], []
        world = self.world
        sc = self.scenario
        checker = InvariantChecker(sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, sc.v_limit_mm_s,
                                   sc.w_limit_mrad_s * 1e-3)

        def record(frame) -> None:
            checker.check(world.state, self.clock.tick)  # a broken world stops here, before any number is kept
            rows.append(self.metrics_row(frame))
            rec_tick.append(self.clock.tick)
            xy = world.xy
            rec_x.append(xy[:, 0].copy())
            rec_y.append(xy[:, 1].copy())
            rec_h.append(np.mod(world.heading, 2.0 * math.pi))
            # numpy, not lists: thousands of long-lived list items slow every full GC pass. Through
            # bytes (which refuses a value past 255, as the uint8 array did): 2-3 against 8-10 us
            # for np.array of 512 ints.
            rec_led.append(np.frombuffer(bytes(self.cmd_led), dtype=np.uint8))
            rec_state.append(np.frombuffer(bytes(self.states()), dtype=np.uint8))

        t0 = time.perf_counter()
        every = max(1, total // 200)
        clock = self.clock
        sense, think, act = self.sense, self.think, self.act

        def result() -> RunResult:
            return RunResult(
                scenario=self.scenario,
                metrics=rows,
                tick=np.array(rec_tick, dtype=np.int64),
                x=np.array(rec_x),
                y=np.array(rec_y),
                heading=np.array(rec_h),
                led=np.array(rec_led, dtype=np.uint8),
                state=np.array(rec_state, dtype=np.uint8),
                trace_sha256=self._hash.hexdigest(),
                wall_s=time.perf_counter() - t0,
                faults=list(self.faults),
                radio=self.radio.summary() if self.radio.sent else None,
            )

        try:
            with frozen_gc():  # the built world out of every collection's walk (simhost.gc_pause)
                while clock.tick < total:
                    frame = sense()
                    think()
                    if clock.tick % record_every == 0:
                        record(frame)
                    act()
                    if progress is not None and (clock.tick % every == 0 or clock.tick == total):
                        progress(clock.tick, total)
                # The final state: the last tick's metrics, with the LEDs the robots showed last.
                record(self.sense())
        except LcnError as exc:
            # A lost link or a reading that does not fit its frame (HIL) ends the run, but what was
            # recorded up to it is sound and is kept for the caller (`exc.partial`) to write out.
            # A broken invariant keeps nothing: those numbers are not to be trusted.
            if not isinstance(exc, InvariantError) and rec_tick:
                exc.partial = result()  # type: ignore[attr-defined]
            raise
        return result()
