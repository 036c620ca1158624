"""Several trials stepped together in one process: `BatchSimulation`, K `Simulation`s of
scenarios that share the arena, field, obstacles, radii, robot count and length (seed,
controller, [params], radio and boot tables may differ), advanced tick by tick as one.

Per tick, in `simhost.sim`'s order:
1. one sensor computation over all K arenas (`simhost.batch_sensors`: K frames, each bit for bit
   the frame its trial alone would build), the radio's due messages delivered per trial;
2. the firmware of every live robot of every trial in one loop (a firmware exception stops that
   robot only, recorded in its trial's `faults`, as in `Simulation.think`);
3. metrics and invariants at the same ticks as `Simulation.run`; each trial's radio routes its
   messages; every trial's commands go into one array, every world's velocity records are
   written by one numpy call (`World.share_buffers`: each world's records are a block of one
   array), then each world takes its own pymunk step (`world.advance_all`: World.advance's calls
   for every world in one loop). One Space per trial, not
   one for all: Chipmunk's solver visits contacts in an order the other arenas' shapes change,
   and that changes the floats. Checked: four arenas in one Space (the same coordinates, shape
   filters keeping the arenas apart), driven with the commands their own Spaces got, part from
   them at tick 451 (0.13 mm); one arena alone in that set-up matches bit for bit.

Each trial's `RunResult` (trace_sha256, metrics, recordings, faults, radio totals) equals
`Simulation(sc).run()`'s; only `wall_s` differs (the batch's wall time, shared equally).
`tests/test_batch.py` checks that for mixed batches. A trial that fails (an `InvariantError`, or
another `LcnError` with what it had recorded as `exc.partial`, as `Simulation.run` keeps it)
leaves the batch at that tick; the others go on, and `run()` returns the error in its place.

`_Trial` below is `Simulation.run`'s recording (its `record` and `result`) for one trial of a
batch: the same arrays in the same order (the tests compare every one); the invariants are
checked, and x, y and the heading copied, once for the whole batch at each recorded tick.

Measured (CPU time, this 2-core Xeon shared with other work; 8 robots, 1,000 ticks, the four
controllers, median of 3 interleaved rounds, the trials alone = 1.00): per robot-step, batches of
1 1.61 (a lone arena's numpy frame was slower than the plain-Python frame a trial alone uses;
since, fewer than `batch_sensors.BATCH_FRAME_MIN` moving arenas build their own), 4 0.79, 16
0.64, 64 0.69. A tick of an arena standing still reuses its frame (`simhost.batch_sensors`), its
metrics with it, and leaves its HALs alone; the run freezes the built worlds for the garbage
collector (`simhost.gc_pause`), as `Simulation.run` does. In the paper's HRSF batch of 15 (ten
hard-coded trials, five RL; compiled firmware; 10,000 ticks, 2 interleaved rounds) a trial's
tick costs about 43 us (it was 47): sensors 14 (15.6-16.6), firmware 14, physics 9.6 (World.advance
is 7.6 of it, pymunk's own step 5.9: nothing left to trim around it), metrics and records 5.3
(7.4-7.8). The paper experiment's 60 trials in one process (interpreted firmware, 10,000 ticks,
2 interleaved rounds): 126,000 and 150,000 robot-steps per CPU second against 124,000 and 137,500.

Must not import tools.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from itertools import chain
from typing import Callable

import numpy as np

from hal.errors import InitError, LcnError
from simhost.batch_sensors import BatchSensors
from simhost.gc_pause import frozen_gc
from simhost.invariants import InvariantChecker, InvariantError
from simhost.scenario import Scenario
from simhost.sim import FAULT_STATE, RunResult, Simulation
from simhost.simhal import point, run_steps
from simhost.world import World, advance_all


def batch_key(sc: Scenario) -> tuple:
    """What trials must share to be stepped together: their geometry, field, obstacles, robot
    count and length (everything the batched sensor frame and the common clock assume)."""
    fd = replace(sc.field, kind=sc.field_kind, sampling=sc.field_sampling,
                 image=str(sc.image_path) if sc.field_kind == "image" else "")
    return (sc.robots, sc.ticks, float(sc.arena_width_mm), float(sc.arena_height_mm), float(sc.robot_radius_mm),
            float(sc.coverage_radius_mm), fd, sc.obstacles)


class _Trial:
    """One trial's recording, as `Simulation.run` keeps it."""

    __slots__ = ("sim", "checker", "rows", "tick", "x", "y", "h", "led", "state")

    def __init__(self, sim: Simulation) -> None:
        sc = sim.scenario
        self.sim = sim
        self.checker = InvariantChecker(sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, sc.v_limit_mm_s,
                                        sc.w_limit_mrad_s * 1e-3)
        self.rows: list[tuple] = []
        self.tick: list[int] = []
        self.x: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.h: list[np.ndarray] = []
        self.led: list[np.ndarray] = []
        self.state: list[np.ndarray] = []

    def record(self, frame, x: np.ndarray, y: np.ndarray, h: np.ndarray) -> None:
        """`Simulation.run`'s record() after the invariants were checked: x, y and the heading
        mod 2 pi are this trial's rows of arrays made for the whole batch (the same values)."""
        sim = self.sim
        self.rows.append(sim.metrics_row(frame))
        self.tick.append(sim.clock.tick)
        self.x.append(x)
        self.y.append(y)
        self.h.append(h)
        self.led.append(np.array(sim.cmd_led, dtype=np.uint8))
        self.state.append(np.array(sim.states(), dtype=np.uint8))

    def result(self, wall_s: float) -> RunResult:
        sim = self.sim
        return RunResult(
            scenario=sim.scenario,
            metrics=self.rows,
            tick=np.array(self.tick, dtype=np.int64),
            x=np.array(self.x),
            y=np.array(self.y),
            heading=np.array(self.h),
            led=np.array(self.led, dtype=np.uint8),
            state=np.array(self.state, dtype=np.uint8),
            trace_sha256=sim._hash.hexdigest(),
            wall_s=wall_s,
            faults=list(sim.faults),
            radio=sim.radio.summary() if sim.radio.sent else None,
        )


class BatchSimulation:
    """K trials stepped together; `run()` gives each one's `RunResult` (or its error).

    :param sims: freshly built `Simulation`s (tick 0, firmware booted) whose scenarios share
        `batch_key`.
    :raises InitError: the trials do not share a `batch_key`, or one has already stepped.
    """

    def __init__(self, sims: list[Simulation]) -> None:
        if not sims:
            raise InitError("BatchSimulation: no trials")
        keys = {batch_key(s.scenario) for s in sims}
        if len(keys) != 1:
            raise InitError("BatchSimulation: the trials differ in arena, field, obstacles, robots or ticks; "
                            "group them with simhost.batch.batch_key")
        if any(s.tick != 0 or not s.hals for s in sims):
            raise InitError("BatchSimulation: every trial must be new (tick 0) and run its firmware in process")
        self.sims = list(sims)
        self.n = sims[0].scenario.robots
        self._bind(list(range(len(sims))))

    def _bind(self, live: list[int]) -> None:
        """Put the live trials' worlds into one state array and one velocity array (their current
        values copied in) and make the batched sensors for them."""
        self.live = live
        sims = [self.sims[k] for k in live]
        self._live_sims = sims  # (act's, made once per set of live trials, not per tick)
        self._worlds = [s.world for s in sims]
        self._recording = [s for s in sims if s.record_io]  # (think's: their HALs start each tick)
        # A world whose advance() is not World's own (a test's fault injection, a subclass) steps
        # through it; the others in one loop (`world.advance_all`: the same calls, fewer of them).
        self._own_advance = all(type(w).advance is World.advance and "advance" not in vars(w) for w in self._worlds)
        self._cmd_v = [s.cmd_v for s in sims]  # (the HALs write into these very lists)
        self._cmd_w = [s.cmd_w for s in sims]
        n = self.n
        k = len(sims)
        w0 = sims[0].world
        self.state = np.zeros((k, n, 6), dtype=np.float64)
        self.vel = np.zeros((k,) + w0._vel.shape, dtype=np.float64)
        for m, sim in enumerate(sims):
            sim.world.share_buffers(self.state[m], self.vel[m])
        flat = self.state.reshape(k * n, 6)
        self._flat_state = flat
        self._state_cols = w0._state_cols
        self._xy = flat[:, 0:2]
        self._heading = flat[:, 2]
        self._state_vel = self.state[:, :, 3:6]
        wv, ww = w0._vel_cols
        self._vel_robots = self.vel[:, :n, wv : wv + 3] if ww == wv + 2 else None
        self._robot_cols = [wv, wv + 1, ww]  # (where vx, vy, w are not one block)
        self._vel_cx = self.vel[:, n : 2 * n, wv]
        self._vel_cy = self.vel[:, n : 2 * n, wv + 1]
        self._vel_cw = self.vel[:, n : 2 * n, ww]
        self._xy_buf = np.zeros((k, n, 2), dtype=np.float64)
        self._state_xy = self.state[:, :, 0:2]
        #: Each trial's trace-hash update, its clock and its row of _xy_buf (act's last loop).
        self._after = [(s._hash.update, s.clock, self._xy_buf[m]) for m, s in enumerate(sims)]
        self.sensors = BatchSensors([s.sensors for s in sims], n)
        self._steps: list | None = None

    # -- one tick ------------------------------------------------------------------------

    def sense(self) -> list:
        """Step 1 for every live trial: its frame into its HALs, its due messages delivered."""
        frames = self.sensors.frames(self._xy, self._heading)
        for sim, frame in zip(self._live_sims, frames):
            if frame is not sim.frame:  # (an arena standing still has its last frame again)
                point(sim.hals, frame)
                sim.frame = frame
            if sim.radio.pending:
                sim.radio.deliver(sim.clock.tick)
        return frames

    def think(self) -> None:
        """Step 2: every live robot of every live trial, in trial then robot order."""
        sims = self.sims
        if self._steps is None:
            steps, owner = [], []
            for k in self.live:
                sim = sims[k]
                for r in sim._active:
                    steps.append(sim.controllers[r].step)
                    owner.append((k, r))
            self._steps = steps
            self._owner = owner
        for sim in self._recording:
            for r in sim._active:
                sim.hals[r].begin_tick(sim.clock.tick)
        steps = self._steps
        dead = False
        start = 0
        raised: list = []
        while True:  # Simulation.think's loop (`simhost.simhal.run_steps`)
            m = run_steps(steps, start, raised)
            if m < 0:
                break
            k, r = self._owner[m]
            sims[k]._fault(r, raised.pop())  # firmware bug: stop this robot, keep the run going
            dead = True
            start = m + 1
        if dead:
            for k in self.live:
                sim = sims[k]
                sim._active = [r for r in sim._active if sim.state[r] != FAULT_STATE]
            self._steps = None

    def act(self, frames: list) -> None:
        """Step 3: each trial's radio routes; every command applied; every world steps once."""
        sims = self._live_sims
        for sim, frame in zip(sims, frames):
            radio = sim.radio
            if radio.out_src:
                radio.collect(frame, sim.clock.tick)
        # Simulation.act's conversion, over every trial's commands at once (the same values: int64
        # arrays, which numpy converts exactly in the multiplies, as World.step's).
        count = len(sims) * self.n
        shape = self._vel_cx.shape
        v = np.fromiter(chain.from_iterable(self._cmd_v), np.int64, count).reshape(shape)
        w = np.fromiter(chain.from_iterable(self._cmd_w), np.int64, count).reshape(shape)
        heading = self._heading
        # World.step's writes, for every world at once: the robots' own velocities back unchanged,
        # the control bodies' from the commands.
        if self._vel_robots is not None:
            self._vel_robots[...] = self._state_vel
        else:
            self.vel[:, : self.n, self._robot_cols] = self._state_vel
        np.multiply(v, np.cos(heading).reshape(shape), out=self._vel_cx)
        np.multiply(v, np.sin(heading).reshape(shape), out=self._vel_cy)
        np.multiply(w, 1e-3, out=self._vel_cw)
        # Each world steps; their records are gathered into every state in one call (what
        # World.refresh does world by world).
        if self._own_advance:
            records = np.concatenate(advance_all(self._worlds))
        else:
            records = np.concatenate([world.advance(refresh=False) for world in self._worlds])
        records.take(self._state_cols, 1, self._flat_state)
        np.copyto(self._xy_buf, self._state_xy)
        for update, clock, row in self._after:
            update(row)
            clock.tick += 1

    # -- the whole run -------------------------------------------------------------------

    def run(self, record_every: int = 10,
            progress: Callable[[int, int, int], None] | None = None) -> list[RunResult | LcnError]:
        """Run every trial to its end; record as `Simulation.run` does. Returns, per trial in the
        order given, its RunResult or the LcnError that ended it. `progress(trial, tick, total)`
        is called at the ticks `Simulation.run` calls its own."""
        if record_every < 1:
            raise ValueError("record_every must be >= 1")
        total = self.sims[0].scenario.ticks
        trials = [_Trial(s) for s in self.sims]
        out: list[RunResult | LcnError | None] = [None] * len(self.sims)
        every = max(1, total // 200)
        t0 = time.perf_counter()

        # One check of every trial's state, with the strictest motor limits among them (one arena:
        # batch_key): passed, every trial passes its own; failed, each is checked with its own.
        sc0 = self.sims[0].scenario
        checker = InvariantChecker(sc0.arena_width_mm, sc0.arena_height_mm, sc0.robot_radius_mm,
                                   min(s.scenario.v_limit_mm_s for s in self.sims),
                                   min(s.scenario.w_limit_mrad_s for s in self.sims) * 1e-3)

        def record_all(frames) -> None:
            state = self.state
            failed = []
            try:  # every trial at once; only when something is broken, trial by trial to say which
                checker.check(state.reshape(-1, 6), 0)
            except InvariantError:
                for m, k in enumerate(self.live):
                    try:
                        trials[k].checker.check(state[m], self.sims[k].clock.tick)
                    except InvariantError as exc:
                        out[k] = exc
                        failed.append(m)
            x = state[:, :, 0].copy()
            y = state[:, :, 1].copy()
            h = np.mod(state[:, :, 2], 2.0 * math.pi)
            for m, k in enumerate(self.live):
                if m in failed:
                    continue
                try:
                    trials[k].record(frames[m], x[m], y[m], h[m])
                except LcnError as exc:
                    if not isinstance(exc, InvariantError) and trials[k].tick:
                        exc.partial = trials[k].result(time.perf_counter() - t0)  # type: ignore[attr-defined]
                    out[k] = exc
                    failed.append(m)
            if failed:
                keep = [m for m in range(len(self.live)) if m not in failed]
                frames[:] = [frames[m] for m in keep]
                live = [self.live[m] for m in keep]
                if live:
                    self._bind(live)
                else:
                    self.live = []

        tick = 0
        with frozen_gc():  # the built worlds out of every collection's walk, as in Simulation.run
            while tick < total and self.live:
                frames = self.sense()
                self.think()
                if tick % record_every == 0:
                    record_all(frames)
                    if not self.live:
                        break
                self.act(frames)
                tick += 1
                if progress is not None and (tick % every == 0 or tick == total):
                    for k in self.live:
                        progress(k, tick, total)
            if self.live:
                record_all(self.sense())  # the final state, with the LEDs the robots showed last
        wall = (time.perf_counter() - t0) / len(self.sims)
        for k in self.live:
            out[k] = trials[k].result(wall)
        return out  # type: ignore[return-value]
