"""`lcn run`: one simulated trial of a scenario, and the files it writes.

Writes into the output folder (default ``runs/<controller>-<seed>/``):

- ``scenario.toml``: the fully resolved scenario (every default explicit; `lcn run --scenario`
  on it reproduces the run);
- ``metrics.csv``: one row per recorded tick: tick, clusters, largest, union_largest,
  union_all, aabb_largest (mm^2), max_overlap (fraction), pairs_over_2pct, lcn_ratio;
- ``trace.npz``: tick [T], x, y (mm), heading (rad, [0, 2 pi)), led, state [T, N];
- ``summary.json``: final metrics, time_to_one_cluster, time_to_stable_cluster, wall_s,
  robot_steps_per_s, faults, trace_sha256 (SHA-256 of every tick's float64 positions);
- ``final.png``: the arena at the last tick: field, coverage discs, robots coloured by LED;
- ``qtables/robot-<k>.qt`` (learning controllers): each robot's table at the end of the run;
- ``run.gif`` (with ``--gif``): an animation of the recorded frames.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from firmware import CONTROLLERS
from simhost.metrics import METRIC_COLUMNS
from simhost.qtfile import QTableError, QTableFile, decode_blob, write_qt
from simhost.scenario import Scenario, ScenarioError, load_scenario
from simhost.sim import RunResult, Simulation
from tools.plot import save_final_png, save_gif
from tools.progress import ProgressBar


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's set-up)")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), help="controller (default: hrsf-hardcoded)")
    p.add_argument("--robots", type=int, metavar="N", help="robots in the swarm, TR (default 8)")
    p.add_argument("--ticks", type=int, metavar="T", help="control ticks to run (default 10000)")
    p.add_argument("--seed", type=int, metavar="S", help="trial seed (default 0)")
    p.add_argument("--coverage-radius", type=int, metavar="MM", help="coverage radius r_c in mm (default 75)")
    p.add_argument("--record-every", type=int, default=10, metavar="K",
                   help="record metrics and the trace every K ticks (default 10)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<controller>-<seed>/)")
    p.add_argument("--qtable", metavar="FILE.qt", help="learning controllers: every robot boots from this table")
    p.add_argument("--frozen", action="store_true",
                   help="learning controllers: the table does not learn (evaluate a table as it is)")
    p.add_argument("--greedy", action="store_true",
                   help="learning controllers: never explore (epsilon = 0), always a best action")
    p.add_argument("--verbose", action="store_true", help="also print each robot's controller state size")
    p.add_argument("--record-io", metavar="FILE",
                   help="record every HAL reading and actuator call of every robot (for replay under MicroPython)")
    p.add_argument("--gif", action="store_true", help="also write run.gif, an animation of the recorded frames")
    p.add_argument("--no-png", action="store_true", help="skip final.png (faster for batch runs)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolve_scenario(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    return sc.with_overrides(
        controller=args.controller, robots=args.robots, ticks=args.ticks, seed=args.seed,
        coverage_radius_mm=args.coverage_radius, frozen=True if args.frozen else None, greedy=True if args.greedy else None,
    )


def boot_table(sc: Scenario, path: str | None) -> bytes | None:
    """The blob every robot's store holds at boot, from --qtable; warns when it will be refused.

    The robots get the file's bytes as they are and check them themselves (firmware.learner); the
    host checks them the same way first, so that a refusal is said in one line, and the robots
    start from their default table.
    """
    if path is None:
        return None
    cls = CONTROLLERS[sc.controller]
    if not hasattr(cls, "RL_ACTIONS"):
        learners = ", ".join(sorted(n for n, c in CONTROLLERS.items() if hasattr(c, "RL_ACTIONS")))
        raise ScenarioError(f"--qtable needs a learning controller ({learners}), not {sc.controller!r}")
    p = Path(path)
    if not p.is_file():
        raise QTableError(f"Q-table file {str(p)!r} does not exist")
    data = p.read_bytes()
    try:
        decode_blob(data, str(p), sc.controller, len(cls.RL_STATES), len(cls.RL_ACTIONS))
    except QTableError as exc:
        print(f"lcn run: warning: {exc}; the robots start from their default table", file=sys.stderr)
    return data


def write_tables(out: Path, sim: Simulation) -> list[Path]:
    """Each learning robot's final table as qtables/robot-<k>.qt."""
    paths = []
    name = sim.scenario.controller
    for k, learner in enumerate(sim.learners()):
        q = learner.q
        paths.append(write_qt(out / "qtables" / f"robot-{k}.qt", QTableFile(name, q.states, q.actions, tuple(q.values))))
    return paths


def write_outputs(out: Path, result: RunResult, sim: Simulation, png: bool = True) -> list[Path]:
    """Write every output file of a run into `out`; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out / "scenario.toml"
    p.write_text(result.scenario.to_toml(), encoding="utf-8")
    paths.append(p)
    p = out / "metrics.csv"
    with p.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(METRIC_COLUMNS)
        for row in result.metrics:
            w.writerow([f"{v:.6f}" if isinstance(v, float) else v for v in row])
    paths.append(p)
    p = out / "trace.npz"
    np.savez_compressed(p, tick=result.tick, x=result.x, y=result.y, heading=result.heading,
                        led=result.led, state=result.state)
    paths.append(p)
    p = out / "summary.json"
    p.write_text(json.dumps(result.summary(), indent=2) + "\n", encoding="utf-8")
    paths.append(p)
    if png:
        s = result.summary()
        f = s["final"]
        title = (f"{result.scenario.controller}, seed {result.scenario.seed}, t = {result.tick[-1]}: "
                 f"{f['clusters']} cluster(s), max overlap {100 * f['max_overlap']:.1f}%")
        paths.append(save_final_png(out / "final.png", sim.field, result, title))
    return paths


def summary_line(result: RunResult, out: Path) -> str:
    s = result.summary()
    f = s["final"]
    one, stable = s["time_to_one_cluster"], s["time_to_stable_cluster"]
    when = "never one cluster" if one is None else f"one cluster at t={one}"
    if one is not None:
        when += f", stable from t={stable}" if stable is not None else ", not stable at the end"
    return (
        f"{s['controller']} seed {s['seed']}: {s['robots']} robots x {s['ticks']} ticks in {s['wall_s']:.1f} s "
        f"({s['robot_steps_per_s']:,.0f} robot-steps/s); final: {f['clusters']} cluster(s), "
        f"max overlap {100 * f['max_overlap']:.2f}%, {f['pairs_over_2pct']} pair(s) over 2%, "
        f"AABB {f['aabb_largest']:,.0f} mm2, LCN ratio {f['lcn_ratio']:.3f}; {when}; "
        f"{len(s['faults'])} fault(s) -> {out}/"
    )


def main(args: argparse.Namespace) -> int:
    sc = resolve_scenario(args)
    if args.record_every < 1:
        raise ScenarioError(f"--record-every must be >= 1, got {args.record_every}")
    out = Path(args.out) if args.out else Path("runs") / f"{sc.controller}-{sc.seed}"
    sim = Simulation(sc, stores=boot_table(sc, args.qtable), record_io=bool(args.record_io))
    if args.verbose:
        size = sim.state_bytes()
        learners = sim.learners()
        table = f" (Q-table {learners[0].q.nbytes()} B)" if learners else ""
        print(f"{sc.controller}: controller state {size} B of data per robot{table}, {sc.robots} robots "
              "(on MicroPython the objects holding it take more heap: make test prints the measured bytes)")
    bar = ProgressBar(sc.ticks, f"{sc.controller} seed {sc.seed}", unit="ticks", enabled=None if not args.quiet else False)
    result = sim.run(record_every=args.record_every, progress=lambda done, total: bar.update(done))
    bar.close()
    for fault in result.faults:
        print(fault.line(), file=sys.stderr)
    paths = write_outputs(out, result, sim, png=not args.no_png)
    if args.gif:
        paths.append(save_gif(out / "run.gif", sim.field, result, f"{sc.controller} seed {sc.seed}"))
    tables = write_tables(out, sim)
    if tables:
        paths.append(out / "qtables")
    if args.record_io:
        rec = sim.save_recording(args.record_io)
        print(f"recorded the HAL traffic of {sc.robots} robots x {sc.ticks} ticks: {rec} ({rec.stat().st_size:,} bytes)")
    print(summary_line(result, out))
    print("wrote " + ", ".join(p.name for p in paths) + f" in {out}/")
    return 0
