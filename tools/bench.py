"""`lcn bench`: how fast the closed loop runs, where its time goes, and how it compares with
pymunk alone.

    lcn bench                              # 8, 64, 512 and 4,096 robots, median of 3
    lcn bench --robots 8,512 --repeat 5 --json bench.json
    lcn bench --quick --json -             # a few seconds in all; JSON on stdout

For each swarm size N: the default scenario with HRSF hard-coded robots, the arena scaled so
the density stays the paper's (8 robots in 900 x 900 mm: side = 900 sqrt(N / 8) mm), run from
tick 0 for T ticks by `Simulation.run` (metrics every 10 ticks, as `lcn run`). Reported:

- ticks/s and robot-steps/s (N x ticks / s), the median of --repeat runs;
- the split of that run's wall time into sensors (`sense`), firmware (`think`: every robot's
  step() through its HAL), physics (`act`: commands into pymunk, one step, state back) and
  metrics (`metrics_row`), the rest (loop, trace recording) as other; in the JSON also `gc_s`, the
  time the cyclic garbage collector took, wherever it interrupted (within the stages' times);
- a bare pymunk loop over the same bodies (the same world, placed the same way) that only sets
  velocities and steps, and the closed loop's speed as a fraction of it;
- the peak resident memory of the process (resource.getrusage), in MB;
- "hil": CAN frames per second of `lcn run --host can` in lockstep, 8 robots, on the virtual
  bus and over the socketcand hub with the nodes in another process (`hil_bench`);
- "experiment": the wall time of the paper experiment's trials (four controllers x 10 trials x
  10,000 ticks x 8 robots) with 1 and 2 worker processes, and the speed-up (`experiment_bench`;
  `--no-experiment` skips it); a one-job run under MIN_SPEEDUP_S (10 s, so any --quick run) gets
  no speed-up figure, and a `speedup_note` saying why. These trials run one at a time (`--batch 1`),
  the figure earlier releases gave; beside it, "experiment.batched": the whole paper experiment
  (its six rows, the two trained ones included: 60 trials) as `lcn experiment paper` runs it,
  trials stepped together (`--batch` BATCH_TRIALS, simhost.batch), with 1 and 2 jobs, in
  robot-steps/s (trials x ticks x robots / wall s).
- "dask": the same 60 trials through the local pool (--jobs W) and through Dask (--scheduler
  local:W) at W = 1 and 2, interleaved rounds, wall and CPU seconds (client, workers) per trial;
  the client's cost of one more trial (a trial-sized task, stored); a projection of trials per hour at 16, 64 and
  256 workers (`dask_bench`; `--no-dask` or `--no-experiment` skips it).

Machine info (CPU, cores, Python, numpy, pymunk) and the firmware path that ran (interpreted,
or compiled by mypyc: simhost/firmware_path.py; the JSON's "firmware") head the table. `--json FILE` writes every
number (`--json -`: to stdout, the table then goes to stderr). Progress is drawn on stderr.

Why one module of about 500 lines: the closed loop, the bare pymunk loop and the HIL and
experiment figures are measured on the same scaled scenarios and printed as one table; split, one
measurement's definition would be spread over several files.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import resource
import statistics
import sys
import time
from dataclasses import replace
from typing import Any, Callable

import numpy as np
import pymunk
import pymunk.batch as pbatch

from hal.errors import LcnError
from simhost.firmware_path import describe
from simhost.placement import place_robots
from simhost.scenario import Scenario
from simhost.sim import Simulation
from simhost.world import World, batch_layout
from tools.progress import ProgressBar
from tools.provenance import provenance

DEFAULT_ROBOTS = (8, 64, 512, 4096)
QUICK_ROBOTS = (8, 64)
#: Ticks per size by default: a few seconds each on a laptop core.
DEFAULT_TICKS = {8: 10_000, 64: 2_000, 512: 400, 4096: 50}
QUICK_TICKS = {8: 300, 64: 60}
#: The paper's density: 8 robots in a 900 x 900 mm arena.
PAPER_ROBOTS = 8
PAPER_SIDE_MM = 900.0
RECORD_EVERY = 10
STAGES = ("sensors", "firmware", "physics", "metrics")
#: Simulation methods timed for each stage.
_STAGE_METHODS = (("sensors", "sense"), ("firmware", "think"), ("physics", "act"), ("metrics", "metrics_row"))


class BenchError(LcnError):
    """A bad --robots, --ticks or --repeat."""


def scaled_scenario(robots: int, ticks: int, controller: str = "hrsf-hardcoded", seed: int = 0) -> Scenario:
    """The default scenario with `robots` robots in a square arena of the paper's density.

    Built without the scenario file's checks: 4,096 robots need a 20.4 m arena, beyond the
    16 m a scenario file may ask for (a limit on what the LRSF firmware's integers hold; the
    HRSF controllers never read the arena's size).
    """
    side = PAPER_SIDE_MM * math.sqrt(robots / PAPER_ROBOTS)
    return replace(Scenario(), robots=robots, ticks=ticks, controller=controller, seed=seed,
                   arena_width_mm=side, arena_height_mm=side)


def default_ticks(robots: int) -> int:
    """Ticks for a size without a table entry: about 80,000 robot-steps, 20..10,000 ticks."""
    return DEFAULT_TICKS.get(robots, max(20, min(10_000, round(80_000 / robots))))


# -- one measurement ----------------------------------------------------------------------


def closed_loop(sc: Scenario) -> dict[str, Any]:
    """Run `sc` once through Simulation.run; wall time and the time of each stage, seconds."""
    sim = Simulation(sc)
    spent = {stage: 0.0 for stage in STAGES}
    clock = time.perf_counter
    for stage, name in _STAGE_METHODS:  # instance attributes shadow the methods run() calls
        method = getattr(sim, name)

        def timed(*args, _method=method, _stage=stage):
            t0 = clock()
            out = _method(*args)
            spent[_stage] += clock() - t0
            return out

        setattr(sim, name, timed)
    # The cyclic collector's own time, inside whichever stage it interrupted (so not in the split).
    gc_s = [0.0, 0.0]  # total, start of the collection under way

    def on_gc(phase: str, _info: dict) -> None:
        if phase == "start":
            gc_s[1] = clock()
        else:
            gc_s[0] += clock() - gc_s[1]

    gc.callbacks.append(on_gc)
    try:
        t0 = clock()
        sim.run(record_every=RECORD_EVERY)
        wall = clock() - t0
    finally:
        gc.callbacks.remove(on_gc)
    return {"wall_s": wall, "split_s": spent, "gc_s": gc_s[0], "faults": len(sim.faults)}


def bare_pymunk(sc: Scenario) -> float:
    """Wall time of `sc.ticks` steps of the same bodies with no sensors, firmware or metrics:
    each tick only writes every body's velocity (pymunk.batch, one buffer made once) and steps."""
    xy, heading = place_robots(sc.robots, sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, sc.seed,
                               sc.obstacles)
    world = World(sc.arena_width_mm, sc.arena_height_mm, sc.robot_radius_mm, xy, heading, sc.obstacles)
    n = sc.robots
    count = pbatch.Buffer()
    pbatch.get_space_bodies(world.space, pbatch.BodyFields.BODY_ID, count)
    bodies = len(count.int_buf()) // np.dtype(np.uintp).itemsize  # robots, control bodies, static body
    fields = pbatch.BodyFields.VELOCITY | pbatch.BodyFields.ANGULAR_VELOCITY
    offsets, stride = batch_layout(fields)  # the layout this pymunk packs (World checked it)
    ov, ow = offsets[pbatch.BodyFields.VELOCITY], offsets[pbatch.BodyFields.ANGULAR_VELOCITY]
    vel = np.zeros((bodies, stride), dtype=np.float64)
    v = sc.forward_mm_per_tick * 30.0
    vel[n : 2 * n, ov] = v * np.cos(heading)  # the control bodies: straight ahead, turning gently
    vel[n : 2 * n, ov + 1] = v * np.sin(heading)
    vel[n : 2 * n, ow] = 0.3
    buf = pbatch.Buffer()
    buf.set_float_buf(vel.reshape(-1))
    space = world.space
    dt = world.dt
    t0 = time.perf_counter()
    for _ in range(sc.ticks):
        pbatch.set_space_bodies(space, fields, buf)
        space.step(dt)
    return time.perf_counter() - t0


#: HIL runs: 8 robots (the paper's swarm), this many ticks; frames counted both ways on the bus.
HIL_TICKS = 2_000
QUICK_HIL_TICKS = 200


def _hil_frames_per_s(sc: Scenario, plant_bus, node_bus=None, deadline_s: float = 5.0) -> float:
    """Frames on the bus (both directions) per wall second of the lockstep run, boot excluded."""
    from simhost.plant import BusPlant

    plant = BusPlant(sc, plant_bus, local_transport=node_bus, deadline_s=deadline_s, boot_timeout_s=60.0)
    try:
        booted = plant.bus.frames
        t0 = time.perf_counter()
        plant.run(record_every=RECORD_EVERY)
        wall = time.perf_counter() - t0
        frames = plant.bus.frames - booted
        missed = sum(s.missed for s in plant.nodes)
        plant.finish()
    finally:
        plant.close()
    if missed:
        raise BenchError(f"HIL bench: {missed} deadlines missed over {plant_bus.name}; the figure would not be "
                         "a lockstep run's (is the machine busy?)")
    return frames / wall


def hil_bench(quick: bool) -> dict[str, float | None]:
    """CAN frames per second of the hardware-in-the-loop path (`lcn run --host can`), 8 robots.

    virtual: python-can's virtual bus, every node in this process (the default of `--host can`).
    socketcand: an in-process `SocketcandHub`, the 8 nodes in one `lcn node --node-id 1-8`
    process, the plant here over python-can's socketcand client: the cross-process path.
    Frames are every frame the plant sent or received after boot, over the run's wall time.
    """
    import subprocess
    import uuid

    from simhost.socketcand import SocketcandHub
    from simhost.transport import open_can

    ticks = QUICK_HIL_TICKS if quick else HIL_TICKS
    sc = scaled_scenario(PAPER_ROBOTS, ticks)
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    virtual = _hil_frames_per_s(sc, open_can("virtual", channel), open_can("virtual", channel))
    with SocketcandHub() as hub:
        node = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "node", "--node-id", f"1-{PAPER_ROBOTS}", "--controller",
             sc.controller, "--quiet", "--can-interface", "socketcand", "--can-option", f"port={hub.port}",
             "--timeout", "120"],
            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            hub_rate = _hil_frames_per_s(sc, open_can("socketcand", "can0", host="127.0.0.1", port=hub.port,
                                                      tcp_tune=True))
            _, err = node.communicate(timeout=60)
        finally:
            node.kill()
        if node.returncode != 0:
            raise BenchError(f"HIL bench: the `lcn node` process failed ({node.returncode}): "
                             f"{err.strip().splitlines()[-1] if err.strip() else 'no message'}")
    return {"virtual_frames_per_s": round(virtual, 1), "socketcand_frames_per_s": round(hub_rate, 1),
            "ticks": ticks, "robots": PAPER_ROBOTS}


#: The paper experiment's trials (the four controllers, RL ones learning online), for the
#: --jobs speed-up: the grid `lcn experiment paper` runs first, without its two trained rows.
EXPERIMENT_TRIALS, EXPERIMENT_TICKS = 10, 10_000
QUICK_EXPERIMENT_TRIALS, QUICK_EXPERIMENT_TICKS = 2, 200
#: The least one-job wall time (s) whose speed-up is reported (see experiment_bench).
MIN_SPEEDUP_S = 10.0


def _grid_walls(exp, jobs: tuple[int, ...], quick: bool, batch: int) -> dict[str, float]:
    """Wall seconds of `exp`'s trials with each number of jobs (outputs to a temporary folder)."""
    import shutil
    import tempfile
    from pathlib import Path

    from tools.experiment import run_grid

    walls: dict[str, float] = {}
    for j in jobs:
        out = Path(tempfile.mkdtemp(prefix="lcn-bench-exp-"))
        try:
            _, _, wall = run_grid(exp, out, j, quiet=quick, batch=batch)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        walls[str(j)] = round(wall, 3)
    return walls


def experiment_bench(quick: bool, jobs: tuple[int, ...] = (1, 2)) -> dict[str, Any]:
    """Wall time of the paper experiment's four controller rows x trials x ticks (8 robots) with
    each number of worker processes in `jobs`, through `tools.experiment.run_grid` (the same
    pool `lcn experiment --jobs N` uses; trial outputs written to a temporary folder, the report
    and figures not made), one trial at a time, and the speed-up over one job; then "batched":
    all six rows as `lcn experiment paper` runs them, trials stepped together."""
    from tools.experiment import paper_experiment
    from tools.options import BATCH_TRIALS

    trials = QUICK_EXPERIMENT_TRIALS if quick else EXPERIMENT_TRIALS
    ticks = QUICK_EXPERIMENT_TICKS if quick else EXPERIMENT_TICKS
    exp = paper_experiment(trials=trials, ticks=ticks)
    full_rows = list(exp.rows)
    exp.rows = [r for r in exp.rows if not r.qtable]
    walls = _grid_walls(exp, jobs, quick, batch=1)
    steps = len(exp.rows) * trials * ticks * exp.base.robots
    one = walls.get("1")
    # A pool's start-up (a worker imports numpy, pymunk and the firmware: about a second) is paid
    # once per run whatever its length: below MIN_SPEEDUP_S of one-job work it is most of what is
    # timed, and the ratio says nothing about the trials (--quick: x0.4). Left out then, and said.
    measurable = one is not None and one >= MIN_SPEEDUP_S
    exp.rows = full_rows
    bwalls = _grid_walls(exp, jobs, quick, batch=BATCH_TRIALS)
    bsteps = len(exp.rows) * trials * ticks * exp.base.robots
    return {
        "rows": [r.label for r in full_rows if not r.qtable],
        "trials": trials,
        "ticks": ticks,
        "robots": exp.base.robots,
        "wall_s": walls,
        "robot_steps_per_s": {k: round(steps / v) for k, v in walls.items() if v > 0},
        "speedup": {k: round(one / v, 3) for k, v in walls.items()} if measurable else {},
        "speedup_note": None if measurable else (f"speed-up not given: the 1-job run took {one:.1f} s, under the "
                                                 f"{MIN_SPEEDUP_S:g} s it takes to measure one (worker start-up "
                                                 "dominates); run lcn bench without --quick"),
        "batched": {
            "rows": [r.label for r in full_rows],
            "trials": trials,
            "batch": BATCH_TRIALS,
            "wall_s": bwalls,
            "robot_steps_per_s": {k: round(bsteps / v) for k, v in bwalls.items() if v > 0},
        },
    }


#: lcn bench's Dask figure: interleaved rounds of (pool, Dask) at each worker count.
DASK_ROUNDS, QUICK_DASK_ROUNDS = 2, 1
#: Trial-sized tasks timed through the cluster for the engine's cost per trial (dask_task_cost).
DASK_NOOP_TASKS, QUICK_DASK_NOOP_TASKS = 400, 40
#: Worker counts the projection is written for (trials per hour).
PROJECTED_WORKERS = (16, 64, 256)


def _cpu_s() -> tuple[float, float]:
    """(this process's CPU seconds, its finished children's), user + system."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _timed_grid(exp, jobs: int, batch: int, scheduler: str | None) -> dict[str, float]:
    """One run of `exp` into a temporary folder: wall seconds and CPU seconds, of this process
    (client, scheduler, the store of every trial) and of the workers (processes that ended: the
    pool's, and a LocalCluster's, are joined before run_trials returns)."""
    import shutil
    import tempfile
    from pathlib import Path

    from tools.experiment import run_trials

    out = Path(tempfile.mkdtemp(prefix="lcn-bench-dask-"))
    try:
        me0, kids0 = _cpu_s()
        g = run_trials(exp, out, jobs, quiet=True, batch=batch, scheduler=scheduler)
        me1, kids1 = _cpu_s()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"wall_s": g.wall_s, "client_cpu_s": me1 - me0, "worker_cpu_s": kids1 - kids0}


#: A 10,000-tick trial's files at 8 robots, bytes (lrsf/hrsf, hard-coded/RL: trace.npz 57-179 kB).
TRIAL_FILE_BYTES = {"metrics.csv": 71_600, "trace.npz": 104_000, "summary.json": 1_120, "scenario.toml": 600,
                    "trial.json": 140}


def _trial_like(seed: int) -> dict[str, bytes]:
    """A task that returns what a trial's task returns (TRIAL_FILE_BYTES of incompressible bytes)."""
    rng = np.random.default_rng(seed)
    return {name: rng.bytes(n) for name, n in TRIAL_FILE_BYTES.items()}


def dask_task_cost(tasks: int) -> dict[str, float]:
    """The engine's own cost per trial: `tasks` tasks through a LocalCluster of 2 workers, each
    returning one trial's worth of files (TRIAL_FILE_BYTES) that this process stores into a
    temporary --out as an experiment does (tools.experiment.store_trial): the version check in
    every task, submit, schedule, the files back and written. Wall and this process's CPU
    (client, scheduler, store) per task, the cluster's start excluded: what each further trial
    costs the client, whatever the number of workers."""
    import shutil
    import tempfile
    from pathlib import Path

    from tools.cluster import Cluster
    from tools.experiment import store_trial

    out = Path(tempfile.mkdtemp(prefix="lcn-bench-task-"))
    try:
        with Cluster.connect("local:2", timeout_s=60) as c:
            want = c.check_workers()
            list(c.map_unordered(_trial_like, list(range(4)), want))  # warm: the workers import tools.bench
            me0, _ = _cpu_s()
            t0 = time.perf_counter()
            n = 0
            for files in c.map_unordered(_trial_like, list(range(tasks)), want):
                store_trial(out, str(out / "row" / f"trial-{n}"), files)
                n += 1
            wall = time.perf_counter() - t0
            me1, _ = _cpu_s()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"tasks": n, "bytes_per_task": sum(TRIAL_FILE_BYTES.values()), "wall_s_per_task": wall / n,
            "client_cpu_s_per_task": (me1 - me0) / n}


def dask_bench(quick: bool, workers: tuple[int, ...] = (1, 2)) -> dict[str, Any]:
    """The paper experiment (all six rows: 60 trials, stepped together as `lcn experiment paper`
    runs them) through the local pool (--jobs W) and through Dask (--scheduler local:W), for each
    W in `workers`, in interleaved rounds (pool, Dask, pool, Dask, ...: a busy machine slows both
    alike). Per run: wall seconds, and CPU seconds of this process and of the workers (the noise
    of other processes on the machine does not enter CPU time). Then the cost of a task
    (`dask_task_cost`) and a projection of trials per hour at PROJECTED_WORKERS workers:
    min(W / worker CPU per trial, 1 / client CPU per trial): the first measured through Dask at
    the largest W (worker start-up included), the second the client's cost of one more trial
    (`dask_task_cost`: the client stores every trial and, here, hosts the scheduler, so its CPU
    per trial bounds the cluster however many workers it has)."""
    from tools.experiment import paper_experiment
    from tools.options import BATCH_TRIALS

    trials = QUICK_EXPERIMENT_TRIALS if quick else EXPERIMENT_TRIALS
    ticks = QUICK_EXPERIMENT_TICKS if quick else EXPERIMENT_TICKS
    exp = paper_experiment(trials=trials, ticks=ticks)
    n = len(exp.rows) * trials
    rounds = QUICK_DASK_ROUNDS if quick else DASK_ROUNDS
    runs: dict[str, dict[str, list[dict[str, float]]]] = {str(w): {"pool": [], "dask": []} for w in workers}
    for _ in range(rounds):
        for w in workers:
            runs[str(w)]["pool"].append(_timed_grid(exp, w, BATCH_TRIALS, None))
            runs[str(w)]["dask"].append(_timed_grid(exp, w, BATCH_TRIALS, f"local:{w}"))
    table: dict[str, dict[str, Any]] = {}
    for w, r in runs.items():
        row: dict[str, Any] = {}
        for engine in ("pool", "dask"):
            wall = statistics.median(x["wall_s"] for x in r[engine])
            row[engine] = {
                "wall_s": round(wall, 3),
                "wall_s_all": [round(x["wall_s"], 3) for x in r[engine]],
                "trials_per_hour": round(3600 * n / wall),
                "worker_cpu_s_per_trial": round(statistics.median(x["worker_cpu_s"] for x in r[engine]) / n, 4),
                "client_cpu_s_per_trial": round(statistics.median(x["client_cpu_s"] for x in r[engine]) / n, 4),
            }
        # Each round's Dask wall over the pool's just before it: the ratio the target is about.
        ratios = [d["wall_s"] / p["wall_s"] for p, d in zip(r["pool"], r["dask"]) if p["wall_s"] > 0]
        cpu = [(d["worker_cpu_s"] + d["client_cpu_s"]) / (p["worker_cpu_s"] + p["client_cpu_s"])
               for p, d in zip(r["pool"], r["dask"]) if p["worker_cpu_s"] + p["client_cpu_s"] > 0]
        row["dask_over_pool_wall"] = round(statistics.median(ratios), 3) if ratios else None
        row["dask_over_pool_cpu"] = round(statistics.median(cpu), 3) if cpu else None
        table[w] = row
    cost = dask_task_cost(QUICK_DASK_NOOP_TASKS if quick else DASK_NOOP_TASKS)
    per_trial = table[str(max(workers))]["dask"]["worker_cpu_s_per_trial"]
    client = max(cost["client_cpu_s_per_task"], 1e-9)  # a task per trial: an upper bound with --batch
    projection = {str(w): round(3600 * min(w / per_trial, 1 / client)) if per_trial > 0 else None
                  for w in PROJECTED_WORKERS}
    return {
        "rows": [r.label for r in exp.rows], "trials": n, "ticks": ticks, "batch": BATCH_TRIALS, "rounds": rounds,
        "workers": table, "task_cost": {k: round(v, 6) if isinstance(v, float) else v for k, v in cost.items()},
        "projection_trials_per_hour": projection,
        "projection_bound_workers": round(per_trial / client, 1) if per_trial > 0 else None,
    }


def peak_rss_mb() -> float:
    """The process's peak resident memory so far, MB (ru_maxrss: kB on Linux, bytes on macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def bench_size(robots: int, ticks: int, repeat: int, tick: Callable[[], None] = lambda: None) -> dict[str, Any]:
    """Median of `repeat` closed-loop runs and of `repeat` bare loops for one size."""
    sc = scaled_scenario(robots, ticks)
    runs = []
    bare = []
    for _ in range(repeat):
        runs.append(closed_loop(sc))
        tick()
        bare.append(bare_pymunk(sc))
        tick()
    walls = [r["wall_s"] for r in runs]
    wall = statistics.median(walls)
    mid = min(runs, key=lambda r: abs(r["wall_s"] - wall))  # the median run (its own split)
    bare_wall = statistics.median(bare)
    split = {k: round(v, 6) for k, v in mid["split_s"].items()}
    tps = ticks / wall
    bare_tps = ticks / bare_wall
    return {
        "robots": robots,
        "arena_mm": round(sc.arena_width_mm, 1),
        "ticks": ticks,
        "repeat": repeat,
        "wall_s": round(mid["wall_s"], 6),
        "ticks_per_s": round(tps, 1),
        "robot_steps_per_s": round(tps * robots, 1),
        "bare_pymunk_ticks_per_s": round(bare_tps, 1),
        "fraction_of_bare": round(tps / bare_tps, 4),
        "split_s": split,
        "other_s": round(max(0.0, mid["wall_s"] - sum(mid["split_s"].values())), 6),
        "gc_s": round(mid["gc_s"], 6),
        "wall_s_all": [round(w, 6) for w in walls],
        "faults": mid["faults"],
    }


# -- report -------------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pymunk": pymunk.version,
        "platform": platform.platform(),
    }


def table(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [
        f"lcn bench: {m['cpu']}, {m['cores']} cores; Python {m['python']}, numpy {m['numpy']}, pymunk {m['pymunk']}",
        f"firmware: {result.get('firmware', '?')}",
        f"closed loop: HRSF hard-coded, default scenario, arena scaled to 8 robots per 900 x 900 mm; "
        f"median of {result['repeat']}; metrics every {RECORD_EVERY} ticks",
        "",
        f"{'robots':>7} {'arena m':>8} {'ticks':>6} {'ticks/s':>9} {'robot-steps/s':>14} {'bare/s':>9} {'of bare':>8}"
        f" | {'sensors':>8} {'firmware':>8} {'physics':>8} {'metrics':>8} {'other':>7}  (share of wall)",
    ]
    for r in result["closed_loop"]:
        wall = r["wall_s"] or 1.0
        shares = " ".join(f"{100 * r['split_s'][k] / wall:7.1f}%" for k in STAGES)
        lines.append(
            f"{r['robots']:>7,} {r['arena_mm'] / 1000:>8.2f} {r['ticks']:>6,} {r['ticks_per_s']:>9,.1f} "
            f"{r['robot_steps_per_s']:>14,.0f} {r['bare_pymunk_ticks_per_s']:>9,.1f} {100 * r['fraction_of_bare']:>7.1f}%"
            f" | {shares} {100 * r['other_s'] / wall:6.1f}%"
        )
    hil = result["hil"]
    fmt = lambda v: "not measured" if v is None else f"{v:,.0f} frames/s"  # noqa: E731
    ticks = hil.get("ticks")
    lines += ["", f"HIL ({hil.get('robots', PAPER_ROBOTS)} robots, {'?' if ticks is None else f'{ticks:,}'} ticks, lockstep): virtual bus "
              f"{fmt(hil['virtual_frames_per_s'])}; socketcand hub + one node process {fmt(hil['socketcand_frames_per_s'])}",
              f"peak RSS: {result['peak_rss_mb']:,.1f} MB; total {result['total_s']:.1f} s"]
    exp = result.get("experiment")
    if exp:
        speedup = exp["speedup"]
        runs = "; ".join(f"{j} job(s) {w:.1f} s" + (f" (x{speedup[j]:.2f})" if j in speedup else "")
                         for j, w in exp["wall_s"].items())
        note = f"; {exp['speedup_note']}" if exp.get("speedup_note") else ""
        lines.insert(-1, f"experiment paper, {len(exp['rows'])} controllers x {exp['trials']:,} trials x {exp['ticks']:,} ticks "
                         f"x {exp['robots']} robots: {runs}{note}")
        b = exp.get("batched")
        if b:
            rates = exp.get("robot_steps_per_s", {})
            lines.insert(-1, "  one trial at a time (--batch 1): " + "; ".join(
                f"{j} job(s) {rates[j]:,} robot-steps/s" for j in exp["wall_s"] if j in rates))
            lines.insert(-1, f"experiment paper, all {len(b['rows'])} rows x {b['trials']:,} trials, stepped together "
                             f"(--batch {b['batch']}): " + "; ".join(
                                 f"{j} job(s) {w:.1f} s, {b['robot_steps_per_s'].get(j, 0):,} robot-steps/s"
                                 for j, w in b["wall_s"].items()))
    d = result.get("dask")
    if d:
        lines.insert(-1, f"experiment paper through Dask, {d['trials']} trials x {d['ticks']:,} ticks (--batch {d['batch']}), "
                         f"median of {d['rounds']} interleaved round(s), pool | Dask:")
        for w, r in d["workers"].items():
            p, k = r["pool"], r["dask"]
            lines.insert(-1, f"  {w} worker(s): {p['wall_s']:.1f} s | {k['wall_s']:.1f} s wall, "
                             f"{p['trials_per_hour']:,} | {k['trials_per_hour']:,} trials/h (Dask/pool: wall x"
                             f"{r['dask_over_pool_wall']}, CPU x{r['dask_over_pool_cpu']}); worker CPU "
                             f"{p['worker_cpu_s_per_trial']:.3f} | {k['worker_cpu_s_per_trial']:.3f} s/trial, client CPU "
                             f"{p['client_cpu_s_per_trial']:.4f} | {k['client_cpu_s_per_trial']:.4f} s/trial")
        c = d["task_cost"]
        lines.insert(-1, f"  a task returning a trial's {c['bytes_per_task'] / 1000:.0f} kB, stored: {1000 * c['wall_s_per_task']:.2f} ms wall, "
                         f"{1000 * c['client_cpu_s_per_task']:.2f} ms client+scheduler CPU; projected trials/h: " + ", ".join(
                             f"{w} workers {v:,}" for w, v in d["projection_trials_per_hour"].items() if v is not None)
                         + f" (the client saturates near {d['projection_bound_workers']} workers)")
    return "\n".join(lines)


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--robots takes whole numbers separated by commas, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"--robots needs sizes >= 1, got {text!r}")
    return sizes


def _ticks(text: str) -> tuple[int, ...]:
    try:
        ticks = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ticks takes T or T1,T2,... (one per size), got {text!r}") from None
    if not ticks or min(ticks) < 1:
        raise argparse.ArgumentTypeError(f"--ticks needs ticks >= 1, got {text!r}")
    return ticks


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=_sizes, metavar="N[,N...]",
                   help="swarm sizes (default 8,64,512,4096; with --quick 8,64)")
    p.add_argument("--ticks", type=_ticks, metavar="T[,T...]",
                   help="ticks per run: one for every size, or one per size (default: a few seconds a size, "
                        "10000 ticks at 8 robots down to 50 at 4096)")
    p.add_argument("--repeat", type=int, metavar="R", help="runs per size; the median is reported (default 3; --quick 1)")
    p.add_argument("--quick", action="store_true", help="small sizes and few ticks (a few seconds in all; for tests)")
    p.add_argument("--no-experiment", action="store_true",
                   help="skip the paper experiment's --jobs 1 vs 2 timing (about 1.5 minutes on 2 cores)")
    p.add_argument("--no-dask", action="store_true",
                   help="skip the Dask figure (the paper experiment through the pool and through --scheduler local:W, "
                   "W = 1 and 2, interleaved: several minutes on 2 cores)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE ('-': stdout, the table to stderr)")


def main(args: argparse.Namespace) -> int:
    import scipy.spatial  # noqa: F401  (the k-d tree simhost.spatial imports on first use: not in the timings)

    sizes = args.robots or (QUICK_ROBOTS if args.quick else DEFAULT_ROBOTS)
    repeat = args.repeat if args.repeat is not None else (1 if args.quick else 3)
    if repeat < 1:
        raise BenchError(f"--repeat must be >= 1, got {repeat}")
    if args.ticks is None:
        ticks = [QUICK_TICKS.get(n, 20) if args.quick else default_ticks(n) for n in sizes]
    elif len(args.ticks) == 1:
        ticks = [args.ticks[0]] * len(sizes)
    elif len(args.ticks) == len(sizes):
        ticks = list(args.ticks)
    else:
        raise BenchError(f"--ticks gives {len(args.ticks)} values for {len(sizes)} sizes; give one, or one per size")
    t_start = time.perf_counter()
    bar = ProgressBar(2 * repeat * len(sizes), "bench", unit="runs")
    done = [0]

    def tick() -> None:
        done[0] += 1
        bar.update(done[0])

    rows: list = []
    result: dict[str, Any] = {
        "machine": machine_info(),
        "provenance": provenance(),
        "firmware": describe(),
        "repeat": repeat,
        "record_every": RECORD_EVERY,
        "closed_loop": rows,
        "hil": None,
        "experiment": None,
        "dask": None,
    }
    try:
        for n, t in zip(sizes, ticks):
            bar.label = f"bench: {n} robots x {t} ticks"
            rows.append(bench_size(n, t, repeat, tick))
        bar.close()
        result["hil"] = hil_bench(args.quick)
        result["experiment"] = None if args.no_experiment else experiment_bench(args.quick)
        result["dask"] = None if args.no_experiment or args.no_dask else dask_bench(args.quick)
    except LcnError as exc:
        # What was measured before the failure is kept: the JSON says where it stopped.
        bar.close()
        result["error"] = str(exc)
        if args.json and args.json != "-":
            _write_json(args.json, result)
            print(f"lcn bench: kept the {len(rows)} size(s) measured before the error in {args.json}", file=sys.stderr)
        elif args.json == "-":
            print(json.dumps(result, indent=2))
        raise
    result["peak_rss_mb"] = round(peak_rss_mb(), 1)
    result["total_s"] = round(time.perf_counter() - t_start, 3)
    text = table(result)
    if args.json == "-":
        print(text, file=sys.stderr)
        print(json.dumps(result, indent=2))
    else:
        print(text)
        if args.json:
            _write_json(args.json, result)
            print(f"wrote {args.json}")
    return 0


def _write_json(path: str, result: dict) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=2)
        fh.write("\n")
