"""`lcn sweep FILE.toml`: parameter grids too large to list as rows, run by lcn experiment's runner.

    lcn sweep scenarios/sweeps/hrsf-hardcoded-rc-robots.toml --jobs 2 --out runs/sweep-rc

A sweep file names a base (a scenario, a controller and its fixed options) and, in [sweep], the
values of each parameter to vary, as a list or a range:

    name = "lr-discount"
    scenario = "base.toml"        # optional base scenario, relative to this file
    controller = "hrsf-rl"        # optional: default the base scenario's controller
    qtable = "../tables/hrsf-rl/hrsf-rl.qt"   # optional (learning controllers), as in an experiment row
    frozen = false                # optional; so are greedy, [params] and [radio] (the row's keys)
    seeds = 10                    # trial seeds first_seed .. first_seed + seeds - 1 at every point
    first_seed = 0
    ticks = 10000
    record_every = 10
    grid = "product"              # "product" (default): every combination; "axes": one
                                  # parameter at a time, the others at the base's value
    [sweep]
    learning_rate = [0.05, 0.1, 0.2]                   # a list
    discount = { start = 0.5, stop = 0.9, step = 0.2 } # 0.5, 0.7, 0.9: stop included when a step lands on it
    epsilon = { start = 0.0, stop = 0.2, count = 3 }   # 0.0, 0.1, 0.2: count values, both ends included
    controller = ["hrsf-hardcoded", "hrsf-rl"]         # controllers: a list of names only

The keys [sweep] takes are the keys an experiment row can vary (tools.experiment.VARY_TYPES:
learning_rate, discount, epsilon, decision_ticks, coverage_radius_mm, robots, radio_loss,
radio_latency_ticks and every [params] key) plus controller. A learning key (learning_rate,
discount, epsilon, decision_ticks) means nothing to a hard-coded controller: swept in a full
product together with a controller that does not learn, it is refused (use grid = "axes", or a
sweep per controller) instead of running the same trial once per value.

Every grid point is an experiment row (`Point`, a tools.experiment.Row) whose folder name says
its values, so a point keeps its trials when values are added to the sweep; the sweep is an
`Experiment` run by `run_trials` (the local pool, --jobs, --batch; resume skips complete trials
made for the same scenario, table and record_every; the out-folder lock), then summarised by
tools.sweep_report. Each value is checked before anything runs by the scenario's own validation
(the base with that one value), each error one line naming the sweep key; the number of trials is
printed first, and a sweep of more than SWEEP_ASK_TRIALS trials runs only with --yes.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware import CONTROLLERS
from firmware.params import Params
from simhost.scenario import Scenario, ScenarioError, _check_keys, load_scenario
from tools.experiment import (VARY_TYPES, Experiment, ExperimentError, Row, _table_overrides, _vary_value,
                              add_scheduler_arguments, check_count, check_rows, check_scheduler, out_lock,
                              read_counts, read_toml, row_tables, run_trials, slug_of)
from tools.options import BATCH_TRIALS, SWEEP_ASK_TRIALS, add_quiet, learns

#: What [sweep] may vary, with the type of its values.
SWEEP_TYPES: dict[str, type] = {**VARY_TYPES, "controller": str}
#: The scenario's [learning] keys: meaningless for a controller that does not learn.
LEARNING_KEYS = ("learning_rate", "discount", "epsilon", "decision_ticks")
GRIDS = ("product", "axes")
_TOP_KEYS: dict[str, type] = {"name": str, "scenario": str, "controller": str, "qtable": str, "frozen": bool,
                              "greedy": bool, "params": dict, "radio": dict, "seeds": int, "first_seed": int,
                              "ticks": int, "record_every": int, "grid": str, "sweep": dict}
_RANGE_KEYS = ("start", "stop", "step", "count")
#: Values of one key, and trials of a whole sweep (every job is planned in memory before the first runs).
MAX_VALUES = 10_000
MAX_SWEEP_TRIALS = 1_000_000
MAX_SEEDS = 10_000
MAX_TICKS = 10**9
#: A point's folder name longer than this is cut and ends with a digest of its label (still unique).
_FOLDER_MAX = 60
#: --dry-run lists this many points.
DRY_RUN_LIST = 50


class SweepError(ExperimentError):
    """A sweep file's keys, values or size are refused."""


@dataclass(frozen=True)
class Point(Row):
    """One grid point: an experiment row with the value of every swept key (`values`, file order)."""

    values: tuple[tuple[str, Any], ...] = ()

    @property
    def slug(self) -> str:
        s = slug_of(self.label)
        if len(s) <= _FOLDER_MAX:
            return s
        return s[:_FOLDER_MAX - 11].rstrip("_-.") + "-" + hashlib.sha256(self.label.encode()).hexdigest()[:10]


@dataclass
class Sweep:
    name: str
    grid: str
    #: Each swept key with its values, in the file's order.
    axes: list[tuple[str, list[Any]]]
    #: Each swept key's value at the base (what "axes" holds the other keys at).
    base: dict[str, Any]
    exp: Experiment
    where: str = "sweep"

    @property
    def points(self) -> list[Point]:
        return self.exp.rows  # type: ignore[return-value]

    @property
    def trials(self) -> int:
        return len(self.exp.rows) * self.exp.trials

    def describe(self) -> str:
        """The grid's size in one line (printed before anything runs)."""
        shape = " x ".join(f"{k} {len(v)}" for k, v in self.axes)
        how = f"product of {shape}" if self.grid == "product" else f"axes {shape}, the others at the base"
        return (f"sweep {self.name}: {len(self.points):,} points ({how}) x {self.exp.trials:,} seeds = "
                f"{self.trials:,} trials of {self.exp.ticks:,} ticks")


def _clean(x: float) -> float:
    """A float from arithmetic as it would be typed: 0.30000000000000004 -> 0.3."""
    return float(f"{x:.12g}")


def expand(key: str, spec: Any, where: str) -> list[Any]:
    """One [sweep] entry's values: a list, or a range table {start, stop, step | count}."""
    at = f"{where}: 'sweep.{key}'"
    want = SWEEP_TYPES[key]
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{at} is an empty list; give at least one value")
        if want is str:
            bad = [v for v in spec if not isinstance(v, str) or v not in CONTROLLERS]
            if bad:
                raise SweepError(f"{at} holds {bad[0]!r}; controllers are {', '.join(CONTROLLERS)}")
            values = list(spec)
        else:
            values = [_vary_value(v, want, at) for v in spec]
    elif isinstance(spec, dict):
        if want is str:
            raise SweepError(f"{at} must be a list of controller names, not a range")
        unknown = [k for k in spec if k not in _RANGE_KEYS]
        if unknown:
            raise SweepError(f"{at}: unknown range key {unknown[0]!r}; a range has start, stop and step or count")
        if "start" not in spec or "stop" not in spec or ("step" in spec) == ("count" in spec):
            raise SweepError(f"{at}: a range needs start, stop and exactly one of step and count, got {spec!r}")
        start, stop = _vary_value(spec["start"], want, f"{at}.start"), _vary_value(spec["stop"], want, f"{at}.stop")
        if stop < start:
            raise SweepError(f"{at} is an empty range: stop {stop!r} is below start {start!r}; swap them")
        if "step" in spec:
            step = _vary_value(spec["step"], want, f"{at}.step")
            if not step > 0:
                raise SweepError(f"{at}.step must be above 0, got {step!r}")
            n = math.floor((stop - start) / step * (1 + 1e-12) + 1e-9) + 1  # stop included when a step lands on it
            if n > MAX_VALUES:
                raise SweepError(f"{at} gives {n:,} values, more than {MAX_VALUES:,}; take a larger step")
            values = [start + i * step if want is int else _clean(start + i * step) for i in range(n)]
        else:
            count = spec["count"]
            if type(count) is not int or not 2 <= count <= MAX_VALUES:
                raise SweepError(f"{at}.count must be an integer 2..{MAX_VALUES:,} (both ends are values), got {count!r}")
            raw = [start + (stop - start) * i / (count - 1) for i in range(count)]
            if want is int:
                if any(x != round(x) for x in raw):
                    raise SweepError(f"{at}: count {count} from {start} to {stop} gives values that are not whole "
                                     f"(it is an integer key); use step, or a count that divides {stop - start}")
                values = [int(round(x)) for x in raw]
            else:
                values = [_clean(x) for x in raw]
    else:
        raise SweepError(f"{at} must be a list of values or a range table {{start, stop, step or count}}, got {spec!r}")
    if len(values) > MAX_VALUES:
        raise SweepError(f"{at} holds {len(values):,} values, more than {MAX_VALUES:,}")
    seen = set()
    for v in values:
        if v in seen:
            raise SweepError(f"{at} holds {v!r} twice; give each value once")
        seen.add(v)
    return values


def base_value(sc: Scenario, key: str) -> Any:
    """A swept key's value in scenario `sc` (a [params] key not set there: the firmware's default)."""
    if key == "controller":
        return sc.controller
    if key in Params.TUNABLE:
        return dict(sc.params).get(key, getattr(Params(), key))
    return getattr(sc, key)


def _label(assignment: dict[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in assignment.items())


def load_sweep(path: Path) -> Sweep:
    where = str(path)
    data = read_toml(path, "sweep", "is not a file")
    _check_keys(data, _TOP_KEYS, "", where)
    seeds, ticks, record_every, first_seed = read_counts(data, where, "seeds", MAX_SEEDS)
    grid = data.get("grid", "product")
    if grid not in GRIDS:
        raise SweepError(f"{where}: 'grid' must be \"product\" (every combination) or \"axes\" (one key at a time), "
                         f"got {grid!r}")
    base_sc = load_scenario(path.parent / data["scenario"]) if "scenario" in data else Scenario()
    spec = data.get("sweep", {})
    swept = spec.get("controller") if isinstance(spec, dict) else None
    # The base controller: the file's, else the first swept one (the base must run), else the scenario's.
    ctrl = data.get("controller", swept[0] if isinstance(swept, list) and swept and swept[0] in CONTROLLERS
                    else base_sc.controller)
    if ctrl not in CONTROLLERS:
        raise SweepError(f"{where}: 'controller' must be one of {', '.join(CONTROLLERS)}; got {ctrl!r}")
    qt = data.get("qtable", "")
    if qt and not Path(qt).is_absolute():
        qt = str((path.parent / qt).resolve())
    fixed: list[tuple[str, Any]] = [(key, data[key]) for key in ("frozen", "greedy") if key in data]
    fixed += _table_overrides(data, 0, where, prefix="")
    if not spec:
        raise SweepError(f"{where}: no [sweep] table (or an empty one); name at least one key to vary, "
                         f"e.g. learning_rate = [0.05, 0.1]")
    for key in spec:
        if key not in SWEEP_TYPES:
            raise SweepError(f"{where}: unknown key 'sweep.{key}'; allowed here: {', '.join(SWEEP_TYPES)}")
    for key, _v in fixed:
        if key in spec:
            raise SweepError(f"{where}: '{key}' is both fixed and in [sweep]; set it in one place")
    if qt and "controller" in spec:
        raise SweepError(f"{where}: 'qtable' is one controller's table and cannot go with 'sweep.controller'; "
                         "sweep the controllers without it, or one sweep per controller")
    if qt and not learns(ctrl):
        raise SweepError(f"{where}: 'qtable' needs a learning controller, not {ctrl!r}")
    axes = [(key, expand(key, values, where)) for key, values in spec.items()]
    exp = Experiment(data.get("name", path.stem), [], seeds, ticks, record_every, first_seed, base_sc)
    try:
        at_base = exp.scenario(Row("base", ctrl, qt, tuple(fixed)), first_seed)
    except ScenarioError as exc:
        raise SweepError(f"{where}: the base point ({ctrl}): {str(exc).removeprefix('command line: ')}") from None
    base = {key: base_value(at_base, key) for key, _ in axes}
    # Every value on its own over the base, by the scenario's validation (a row's check).
    for key, values in axes:
        for v in values:
            row = Row("check", v, qt, tuple(fixed)) if key == "controller" else Row("check", ctrl, qt, tuple(fixed) + ((key, v),))
            try:
                exp.scenario(row, first_seed)
            except ScenarioError as exc:
                raise SweepError(f"{where}: 'sweep.{key}' value {v!r}: {str(exc).removeprefix('command line: ')}") from None
    learning = [k for k, _ in axes if k in LEARNING_KEYS]
    if learning:
        ctrls = dict(axes).get("controller", [ctrl]) if grid == "product" else [ctrl]
        idle = [c for c in ctrls if not learns(c)]
        if idle:
            raise SweepError(f"{where}: 'sweep.{learning[0]}' is a learning parameter, and {idle[0]} does not learn "
                             f"(every value would rerun the same trials); sweep learning controllers only, or use "
                             f"grid = \"axes\" with a learning base controller")
    size = math.prod(len(v) for _, v in axes) if grid == "product" else sum(len(v) for _, v in axes)
    if size * seeds > MAX_SWEEP_TRIALS:
        raise SweepError(f"{where}: {size:,} points x {seeds:,} seeds = {size * seeds:,} trials, more than "
                         f"{MAX_SWEEP_TRIALS:,} one sweep can plan; split it into several sweeps")
    assignments: list[dict[str, Any]] = []
    if grid == "product":
        assignments = [{}]
        for key, values in axes:
            assignments = [{**a, key: v} for a in assignments for v in values]
    else:
        seen: set[tuple] = set()
        for key, values in axes:
            for v in values:
                a = {**base, key: v}
                if tuple(a.items()) not in seen:  # the base point can lie on several axes: run it once
                    seen.add(tuple(a.items()))
                    assignments.append(a)
    points: list[Row] = []  # Points (a list of Row: what Experiment holds)
    for a in assignments:
        over = tuple(fixed) + tuple((k, v) for k, v in a.items() if k != "controller")
        points.append(Point(_label(a), a.get("controller", ctrl), qt, over, values=tuple(a.items())))
    check_rows(points)  # one folder per point
    exp.rows = points
    return Sweep(exp.name, grid, axes, base, exp, where)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", metavar="FILE", help="a sweep TOML (see the README's \"lcn sweep\")")
    p.add_argument("--seeds", type=int, metavar="N", help="trial seeds per point (default: the file's)")
    p.add_argument("--ticks", type=int, metavar="T", help="ticks per trial (default: the file's)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes (default: all cores, here %(default)s)")
    p.add_argument("--batch", type=int, default=BATCH_TRIALS, metavar="N",
                   help="the most trials one worker steps together (as lcn experiment --batch); the outputs are the same")
    add_scheduler_arguments(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/sweep-<name>/); one run at a time (<out>/.lock)")
    p.add_argument("--yes", action="store_true",
                   help=f"run a sweep of more than {SWEEP_ASK_TRIALS:,} trials (without it, such a sweep is refused)")
    p.add_argument("--dry-run", action="store_true", help="print the grid's size and points, run nothing")
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    from tools.sweep_report import write_sweep_report  # matplotlib, loaded only when a report is written

    sw = load_sweep(Path(args.sweep))
    if args.seeds is not None:
        sw.exp.trials = check_count(args.seeds, "--seeds", 1, MAX_SEEDS)
    if args.ticks is not None:
        sw.exp.ticks = check_count(args.ticks, "--ticks", 1, MAX_TICKS)
    check_count(args.jobs, "--jobs", 1, 1024)
    check_count(args.batch, "--batch", 1, MAX_SWEEP_TRIALS)
    check_scheduler(args)
    if sw.trials > MAX_SWEEP_TRIALS:
        raise SweepError(f"{sw.trials:,} trials, more than {MAX_SWEEP_TRIALS:,} one sweep can plan; use fewer --seeds")
    print(sw.describe(), flush=True)
    if args.dry_run:
        for pt in sw.points[:DRY_RUN_LIST]:
            print(f"  {pt.slug}/: {pt.label}" + (f" ({pt.controller})" if "controller" not in dict(sw.axes) else ""))
        if len(sw.points) > DRY_RUN_LIST:
            print(f"  ... and {len(sw.points) - DRY_RUN_LIST:,} more points")
        print("dry run: nothing was run")
        return 0
    if sw.trials > SWEEP_ASK_TRIALS and not args.yes:
        raise SweepError(f"{sw.trials:,} trials is more than {SWEEP_ASK_TRIALS:,}; rerun with --yes to run them "
                         "(or sweep fewer values or --seeds; --dry-run lists the points)")
    tables = row_tables(sw.exp)  # a refused table stops the sweep before anything runs
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{slug_of(sw.name) or 'unnamed'}"
    with out_lock(out):
        g = run_trials(sw.exp, out, args.jobs, args.quiet, tables, batch=args.batch, scheduler=args.scheduler,
                       scheduler_timeout_s=args.scheduler_timeout)
        redone = f" ({g.redone} redone: made for another scenario, Q-table or record_every)" if g.redone else ""
        print(f"sweep {sw.name}: ran {g.ran:,}{redone}, skipped {g.skipped:,} complete, in {g.wall_s:.1f} s "
              f"with {g.engine or f'{args.jobs} job(s)'}")
        paths = write_sweep_report(sw, out, wall_s=g.wall_s, ran=g.ran)
    print("wrote " + ", ".join(str(p.relative_to(out)) for p in paths) + f" in {out}/")
    return 0
