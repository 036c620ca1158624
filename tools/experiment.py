"""`lcn experiment`: a grid of (controller row x trial seed x parameter values), resumable, parallel.

    lcn experiment paper --trials 10 --jobs 2 --out runs/paper
    lcn experiment my-experiment.toml --out runs/mine

An experiment is a list of rows, each a controller with its options, run for trials seeds
0..trials-1 (`first_seed` moves them). A TOML file:

    name = "lr-sweep"
    trials = 10
    ticks = 10000
    scenario = "base.toml"        # optional, relative to this file
    record_every = 10

    [[rows]]
    label = "hrsf-rl trained"     # optional; default: the controller's name
    controller = "hrsf-rl"
    qtable = "../tables/hrsf-rl/hrsf-rl.qt"   # optional: every robot boots from it
    frozen = false
    [rows.vary]                   # optional: one row per value (a grid of parameter values)
    learning_rate = [0.05, 0.1, 0.2]

`paper` is built in: the four controllers (RL learning online from their default tables, as in
the paper) plus both RL controllers starting from the tables of `tables/` (trained by `lcn train`,
see tables/*/training.csv), 10 trials of 10,000 ticks, 8 robots.

Each trial writes the `lcn run` outputs (no PNG) into <out>/<row>/trial-<seed>/, through a
temporary folder renamed when complete, so a rerun skips complete trials and redoes a
half-written one. A trial's result depends only on its scenario and seed, never on --jobs.
After the grid: aggregate.csv and summary.json per row, figures and report.md (tools/report.py).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware import CONTROLLERS
from simhost.scenario import Scenario, ScenarioError, load_scenario, tomllib
from simhost.sim import Simulation
from tools.progress import ProgressBar
from tools.run import write_outputs

ROOT = Path(__file__).resolve().parents[1]
VARYING = ("learning_rate", "discount", "epsilon", "decision_ticks", "coverage_radius_mm", "robots")
_ROW_KEYS = {"label", "controller", "qtable", "frozen", "greedy", "vary"}
_TOP_KEYS = {"name", "trials", "ticks", "scenario", "record_every", "first_seed", "rows"}


@dataclass(frozen=True)
class Row:
    """One line of the experiment: a controller and its options (one value of each varied key)."""

    label: str
    controller: str
    qtable: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()

    @property
    def slug(self) -> str:
        return re.sub(r"[^A-Za-z0-9._-]+", "_", self.label).strip("_")

    @property
    def learns(self) -> bool:
        return hasattr(CONTROLLERS[self.controller], "RL_ACTIONS")


@dataclass
class Experiment:
    name: str
    rows: list[Row]
    trials: int = 10
    ticks: int = 10_000
    record_every: int = 10
    first_seed: int = 0
    base: Scenario = field(default_factory=Scenario)

    def scenario(self, row: Row, seed: int) -> Scenario:
        return self.base.with_overrides(controller=row.controller, ticks=self.ticks, seed=seed, **dict(row.overrides))

    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.trials)


def paper_experiment(trials: int = 10, ticks: int = 10_000) -> Experiment:
    rows = [Row(c, c) for c in ("lrsf-hardcoded", "lrsf-rl", "hrsf-hardcoded", "hrsf-rl")]
    for c in ("lrsf-rl", "hrsf-rl"):
        rows.append(Row(f"{c} trained", c, qtable=str(ROOT / "tables" / c / f"{c}.qt")))
    return Experiment("paper", rows, trials=trials, ticks=ticks)


def load_experiment(path: Path) -> Experiment:
    where = str(path)
    if not path.is_file():
        raise ScenarioError(f"experiment {where!r} is neither a built-in name (paper) nor a file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"experiment {where!r} is not valid TOML: {exc}") from exc
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ScenarioError(f"{where}: unknown key {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(_TOP_KEYS))}")
    base = load_scenario(path.parent / data["scenario"]) if "scenario" in data else Scenario()
    rows: list[Row] = []
    for k, r in enumerate(data.get("rows", [])):
        bad = set(r) - _ROW_KEYS
        if bad:
            raise ScenarioError(f"{where}: unknown key 'rows[{k}].{sorted(bad)[0]}'; allowed: {', '.join(sorted(_ROW_KEYS))}")
        ctrl = r.get("controller")
        if ctrl not in CONTROLLERS:
            raise ScenarioError(f"{where}: 'rows[{k}].controller' must be one of {', '.join(CONTROLLERS)}; got {ctrl!r}")
        qt = r.get("qtable", "")
        if qt and not Path(qt).is_absolute():
            qt = str((path.parent / qt).resolve())
        fixed: list[tuple[str, Any]] = []
        for key in ("frozen", "greedy"):
            if key in r:
                fixed.append((key, bool(r[key])))
        vary = r.get("vary", {})
        for key, values in vary.items():
            if key not in VARYING or not isinstance(values, list) or not values:
                raise ScenarioError(f"{where}: 'rows[{k}].vary.{key}' must be a non-empty list, and the key one of "
                                    f"{', '.join(VARYING)}")
        label = r.get("label", ctrl)
        combos: list[list[tuple[str, Any]]] = [[]]
        for key, values in vary.items():
            combos = [c + [(key, v)] for c in combos for v in values]
        for combo in combos:
            suffix = " ".join(f"{key}={v}" for key, v in combo)
            rows.append(Row(f"{label} {suffix}".strip(), ctrl, qt, tuple(fixed + combo)))
    if not rows:
        raise ScenarioError(f"{where}: no [[rows]]")
    exp = Experiment(data.get("name", path.stem), rows, int(data.get("trials", 10)), int(data.get("ticks", 10_000)),
                     int(data.get("record_every", 10)), int(data.get("first_seed", 0)), base)
    for row in rows:  # check every scenario now, not in a worker an hour later
        exp.scenario(row, exp.first_seed)
    return exp


# -- running ---------------------------------------------------------------------------


def trial_dir(out: Path, row: Row, seed: int) -> Path:
    return out / row.slug / f"trial-{seed}"


def trial_complete(d: Path, ticks: int) -> bool:
    """A trial's folder holds every output and its summary covers all ticks."""
    try:
        s = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return (s.get("ticks") == ticks and isinstance(s.get("trace_sha256"), str)
            and all((d / f).is_file() for f in ("metrics.csv", "trace.npz", "scenario.toml")))


def _run_trial(job: tuple[Scenario, str, str, int]) -> str:
    sc, qtable, dest, record_every = job
    d = Path(dest)
    tmp = d.with_name(d.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    stores = Path(qtable).read_bytes() if qtable else None
    sim = Simulation(sc, stores=stores)
    result = sim.run(record_every=record_every)
    write_outputs(tmp, result, sim, png=False)
    shutil.rmtree(d, ignore_errors=True)
    tmp.rename(d)
    return dest


def run_grid(exp: Experiment, out: Path, jobs: int, quiet: bool = False) -> tuple[int, int, float]:
    """Run every missing trial; return (trials run, trials skipped, wall seconds)."""
    todo: list[tuple[Scenario, str, str, int]] = []
    skipped = 0
    for row in exp.rows:
        if row.qtable and not Path(row.qtable).is_file():
            raise ScenarioError(f"row {row.label!r}: Q-table {row.qtable!r} does not exist (make one with lcn train)")
        for seed in exp.seeds():
            d = trial_dir(out, row, seed)
            if trial_complete(d, exp.ticks):
                skipped += 1
                continue
            todo.append((exp.scenario(row, seed), row.qtable, str(d), exp.record_every))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bar = ProgressBar(len(todo), f"experiment {exp.name}", unit="trials", enabled=False if quiet else None)
    done = 0
    if todo:
        if jobs <= 1:
            for job in todo:
                _run_trial(job)
                done += 1
                bar.update(done)
        else:
            ctx = multiprocessing.get_context("spawn")  # no forked numpy/pymunk state
            with ctx.Pool(jobs) as pool:
                for _ in pool.imap_unordered(_run_trial, todo):
                    done += 1
                    bar.update(done)
        bar.close()
    return len(todo), skipped, time.perf_counter() - t0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", metavar="NAME|FILE", help="a built-in experiment (paper) or an experiment TOML")
    p.add_argument("--trials", type=int, metavar="N", help="trials per row (seeds 0..N-1)")
    p.add_argument("--ticks", type=int, metavar="T", help="ticks per trial")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help=f"worker processes (default: all cores, {os.cpu_count()})")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/experiment-<name>/)")
    p.add_argument("--snapshots", default="1,1000,3000,10000", metavar="T,T,...",
                   help="ticks of the snapshot strips (default 1,1000,3000,10000)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from tools.report import write_report

    if args.experiment == "paper":
        exp = paper_experiment()
    else:
        exp = load_experiment(Path(args.experiment))
    if args.trials is not None:
        if args.trials < 1:
            raise ScenarioError(f"--trials must be >= 1, got {args.trials}")
        exp.trials = args.trials
    if args.ticks is not None:
        if args.ticks < 1:
            raise ScenarioError(f"--ticks must be >= 1, got {args.ticks}")
        exp.ticks = args.ticks
    if args.jobs < 1:
        raise ScenarioError(f"--jobs must be >= 1, got {args.jobs}")
    try:
        snaps = sorted({int(t) for t in args.snapshots.split(",") if t.strip()})
    except ValueError:
        raise ScenarioError(f"--snapshots takes ticks separated by commas, got {args.snapshots!r}") from None
    out = Path(args.out) if args.out else Path("runs") / f"experiment-{exp.name}"
    ran, skipped, wall = run_grid(exp, out, args.jobs, args.quiet)
    total = len(exp.rows) * exp.trials
    print(f"experiment {exp.name}: {len(exp.rows)} rows x {exp.trials} trials x {exp.ticks} ticks: ran {ran}, "
          f"skipped {skipped} complete, in {wall:.1f} s with {args.jobs} job(s)")
    paths = write_report(exp, out, snaps, wall_s=wall, jobs=args.jobs, ran=ran, total=total)
    print("wrote " + ", ".join(str(p.relative_to(out)) for p in paths) + f" in {out}/")
    return 0
