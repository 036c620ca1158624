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
    twin = "hrsf-hardcoded"       # optional role: the hard-coded row this learner is judged against
    # ablation_of = "hrsf-rl trained"  # optional role (an ablation row): the trained row it must be worse than
    [rows.params]                 # optional: the scenario's [params], over the base scenario's
    tracker = 0
    [rows.radio]                  # optional: the scenario's [radio]
    latency_ticks = 1
    [rows.learning]               # optional: the scenario's [learning] (learning_rate, discount,
    decision_ticks = 300          #   epsilon, decision_ticks), e.g. the period a table was trained with
    [rows.vary]                   # optional: one row per value (a grid of parameter values)
    learning_rate = [0.05, 0.1, 0.2]
    radio_loss = [0.0, 0.1]       # also radio_latency_ticks and every [params] key (VARY_TYPES)

`paper` is built in: the four controllers (RL learning online from their default tables, as in
the paper) plus both RL controllers starting from the tables of `tables/` (trained by `lcn train`,
see tables/<name>/<name>.training.csv), 10 trials of 10,000 ticks, 8 robots.

Each trial writes the `lcn run` outputs (no PNG) into <out>/<row>/trial-<seed>/, through a
temporary folder renamed when complete, with trial.json: the SHA-256 of the resolved scenario
TOML, of the Q-table the robots booted from, and record_every. A rerun reuses a complete trial
only when its trial.json equals what the row asks for now; it redoes a half-written one and one
made for another scenario (and the report counts those). A trial's result depends only on its
scenario, table and seed, never on --jobs or --batch. Each worker steps up to --batch trials
together (`simhost.batch`: trials that share a `batch_key`, in the grid's order, cut into equal
batches, more of them when there are fewer than --jobs); --batch 1 runs each alone. With
--scheduler ADDRESS|local:N the batches go to a Dask cluster instead (tools/cluster.py), planned
for its worker threads. Either way a worker returns its trials' files and this process writes
them (`store_trial`): workers need no access to --out. After the grid: aggregate.csv and
summary.json per row, figures and report.md (tools/report.py).

A row's folder is its label's slug: lower case, [a-z0-9._-] only, no leading dot (so never `.`,
`..` or a path); two rows whose slugs are equal are refused, as are the report's own names
(figures, report.md). Nothing is ever deleted outside --out. While an experiment runs, <out>/.lock
holds its pid: a second experiment into the same folder is refused; a lock whose process is gone
(a killed run) is taken over with a warning.

Roles (report only, they change no trial): `twin` on a learner row names the label of the row it
is judged against, `ablation_of` on an ablation row (the same controller, another table) names the
trained row it must be clearly worse than; tools.report's "Learners against their twins" applies
the rule to them. A role naming no row, the row itself, a row of another controller (ablation_of),
or a varied row is refused in one line. A row's table with a training record (NAME.train.json,
tools.sidecar) whose training or evaluation seeds meet the experiment's seeds is refused too.

An experiment file's keys are type-checked (`trials = "abc"`, `rows = [1]` or
`vary.learning_rate = ["0.1"]` are one-line errors), and every row's Q-table is read and checked
against its controller before anything runs: a refused table fails the experiment in one line,
never runs the row from a default table.

Why one module of about 750 lines: the grid (rows, seeds, `vary`), its file format and the
resumable parallel runner share the trial key and the folder layout; the report and the figures
are tools.report and tools.figures.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware import CONTROLLERS
from firmware.params import Params
from hal.errors import LcnError
from simhost.batch import BatchSimulation, batch_key
from simhost.qtfile import QTableError, read_qt
from simhost.scenario import Scenario, ScenarioError, _check_keys, load_scenario, tomllib
from simhost.sim import Simulation
from tools.options import BATCH_TRIALS, SCHEDULER_TIMEOUT_S, SNAPSHOTS, add_quiet
from tools.progress import ProgressBar
from tools.run import run_files
from tools.sidecar import check_disjoint, read_seeds

ROOT = Path(__file__).resolve().parents[1]
#: A row's [rows.radio] keys and the scenario fields they set (as the scenario's own [radio] table).
RADIO_FIELDS: dict[str, str] = {"loss": "radio_loss", "latency_ticks": "radio_latency_ticks"}
#: A row's [rows.learning] keys (the scenario's own [learning] table's, by the same names): e.g. the
#: decision period a table was trained with (tables/hrsf-pace/train.toml), fixed for one row.
LEARNING_FIELDS = ("learning_rate", "discount", "epsilon", "decision_ticks")
#: The keys a row may vary, with the type each value must have: scenario fields, the radio's, and
#: the controllers' integer [params] (firmware.params.Params.TUNABLE, e.g. tracker = [1, 0]).
VARY_TYPES: dict[str, type] = {"learning_rate": float, "discount": float, "epsilon": float, "decision_ticks": int,
                               "coverage_radius_mm": int, "robots": int, "radio_loss": float,
                               "radio_latency_ticks": int, **{name: int for name in Params.TUNABLE}}
VARYING = tuple(VARY_TYPES)
_ROW_KEYS: dict[str, type] = {"label": str, "controller": str, "qtable": str, "frozen": bool, "greedy": bool,
                              "params": dict, "radio": dict, "learning": dict, "vary": dict, "twin": str,
                              "ablation_of": str}
_TOP_KEYS: dict[str, type] = {"name": str, "trials": int, "ticks": int, "scenario": str, "record_every": int,
                              "first_seed": int, "rows": list}
#: Bounds that keep a grid's job list in memory (every job is planned before the first runs).
MAX_TRIALS = 10_000
MAX_ROWS = 1_000
MAX_TICKS = 10**9
#: The paper's set-up (section 3): a report judges its claims only for this.
PAPER_TRIALS, PAPER_TICKS, PAPER_ROBOTS = 10, 10_000, 8
#: Names the report writes into --out; a row's folder must not take one.
RESERVED = ("figures", "report.md")
LOCK_NAME = ".lock"
TRIAL_KEY = "trial.json"
_SLUG_MAX = 80


class ExperimentError(LcnError):
    """An experiment's file, rows, tables or output folder are refused."""


def slug_of(label: str) -> str:
    """A row label's folder name: lower case, runs of other characters as one "_", no leading dot."""
    s = re.sub(r"[^a-z0-9._-]+", "_", label.lower()).lstrip("._-")
    return s[:_SLUG_MAX].rstrip("_")


@dataclass(frozen=True)
class Row:
    """One line of the experiment: a controller and its options (one value of each varied key)."""

    label: str
    controller: str
    qtable: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()
    #: Roles for the report (tools.report, "Learners against their twins"); no trial depends on them.
    #: twin: the label of the (hard-coded) row this learner row is judged against.
    twin: str = ""
    #: ablation_of: the label of the trained row this ablation row (another table) must be worse than.
    ablation_of: str = ""

    @property
    def slug(self) -> str:
        return slug_of(self.label)

    @property
    def learns(self) -> bool:
        return hasattr(CONTROLLERS[self.controller], "RL_ACTIONS")


def check_rows(rows: list[Row]) -> None:
    """Every row gets a folder of its own inside --out, or one line says which labels clash."""
    seen: dict[str, str] = {}
    for row in rows:
        slug = row.slug
        if not slug:
            raise ExperimentError(f"row label {row.label!r} gives no folder name (it needs a letter or a digit)")
        if slug in RESERVED:
            raise ExperimentError(f"row label {row.label!r} would write into {slug!r}, which the report uses; "
                                  "give the row another label")
        if slug in seen:
            raise ExperimentError(f"rows {seen[slug]!r} and {row.label!r} would share the folder {slug!r}; "
                                  "give one of them another label")
        seen[slug] = row.label


def check_roles(rows: list[Row], where: str) -> None:
    """Every role names another row that can take it, or one line says which and why."""
    by_label = {row.label: row for row in rows}
    for row in rows:
        if row.twin and row.ablation_of:
            raise ExperimentError(f"{where}: row {row.label!r} has both 'twin' and 'ablation_of'; a row is either a "
                                  "learner judged against its twin or an ablation of a learner row")
        for key in ("twin", "ablation_of"):
            target = getattr(row, key)
            if not target:
                continue
            if target == row.label:
                raise ExperimentError(f"{where}: row {row.label!r}: '{key}' names the row itself")
            if target not in by_label:
                raise ExperimentError(f"{where}: row {row.label!r}: '{key}' = {target!r} names no row; the labels "
                                      f"are: {', '.join(repr(r.label) for r in rows)}")
        if row.ablation_of:
            of = by_label[row.ablation_of]
            if of.controller != row.controller:
                raise ExperimentError(f"{where}: row {row.label!r} ({row.controller}) is 'ablation_of' "
                                      f"{of.label!r} ({of.controller}); an ablation is the same controller "
                                      "with another table")
            if not of.twin:
                raise ExperimentError(f"{where}: row {row.label!r}: 'ablation_of' = {of.label!r}, which has no "
                                      "'twin' (an ablation is judged against a learner row judged against its twin)")
            if not row.learns:
                raise ExperimentError(f"{where}: row {row.label!r}: 'ablation_of' needs a learning controller, "
                                      f"not {row.controller!r}")


@dataclass
class Experiment:
    name: str
    rows: list[Row]
    trials: int = 10
    ticks: int = 10_000
    record_every: int = 10
    first_seed: int = 0
    base: Scenario = field(default_factory=Scenario)
    #: The built-in `paper` grid (not a file): the only one whose claims the report judges.
    builtin: bool = False

    def __post_init__(self) -> None:
        check_rows(self.rows)

    def scenario(self, row: Row, seed: int) -> Scenario:
        # A row's [params] values (fixed or varied) go over the base scenario's [params], name by name.
        over = dict(row.overrides)
        params = dict(self.base.params)
        for name in Params.TUNABLE:
            if name in over:
                params[name] = over.pop(name)
        return self.base.with_overrides(controller=row.controller, ticks=self.ticks, seed=seed,
                                        params=tuple(sorted(params.items())), **over)

    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.trials)

    def trial_dir(self, out: Path, row: Row, seed: int) -> Path:
        """Where the trial of `row` with `seed` lives inside --out (the report reads it there)."""
        return out / row.slug / f"trial-{seed}"

    def differences_from_paper(self) -> list[str]:
        """How this grid differs from the paper's set-up; empty when it is the paper's."""
        out = []
        if not self.builtin:
            out.append("a custom grid (the paper's set-up is the built-in `paper` experiment)")
        if self.trials < PAPER_TRIALS:
            out.append(f"{self.trials} trial(s) per row (the paper: {PAPER_TRIALS})")
        if self.ticks != PAPER_TICKS:
            out.append(f"{self.ticks:,} ticks per trial (the paper: {PAPER_TICKS:,})")
        robots = sorted({self.scenario(r, self.first_seed).robots for r in self.rows})
        if robots != [PAPER_ROBOTS]:
            out.append(f"{', '.join(map(str, robots))} robots (the paper: {PAPER_ROBOTS})")
        return out


def paper_experiment(trials: int = 10, ticks: int = 10_000) -> Experiment:
    rows = [Row(c, c) for c in ("lrsf-hardcoded", "lrsf-rl", "hrsf-hardcoded", "hrsf-rl")]
    for c in ("lrsf-rl", "hrsf-rl"):
        rows.append(Row(f"{c} trained", c, qtable=str(ROOT / "tables" / c / f"{c}.qt")))
    return Experiment("paper", rows, trials=trials, ticks=ticks, builtin=True)


def check_count(value: int, name: str, lo: int, hi: int) -> int:
    """An integer setting within [lo, hi], or one line naming it."""
    if type(value) is not int or not lo <= value <= hi:
        raise ExperimentError(f"{name} must be an integer {lo}..{hi:,}, got {value!r}")
    return value


def _vary_value(value: Any, want: type, where: str) -> Any:
    ok = isinstance(value, (int, float)) if want is float else isinstance(value, int)
    if not ok or isinstance(value, bool):
        word = "numbers" if want is float else "integers"
        raise ExperimentError(f"{where} must hold {word}, got {value!r} ({type(value).__name__})")
    if want is float:
        value = float(value)
        if not math.isfinite(value):
            raise ExperimentError(f"{where} must hold finite numbers, got {value!r}")
    return value


def _table_overrides(r: dict[str, Any], k: int, where: str, prefix: str | None = None) -> list[tuple[str, Any]]:
    """A row's [rows.params], [rows.radio] and [rows.learning] tables as (key, value) overrides, type-checked here
    (their ranges are the scenario's, checked when the row's scenario is built). `prefix` names
    the table in errors (default "rows[k]."; lcn sweep's fixed options: "")."""
    at = f"rows[{k}]." if prefix is None else prefix
    out: list[tuple[str, Any]] = []
    params = r.get("params", {})
    _check_keys(params, {name: int for name in Params.TUNABLE}, f"{at}params.", where)
    out += list(params.items())  # integers (checked above); ranges when the row's scenario is built
    radio = r.get("radio", {})
    _check_keys(radio, {key: VARY_TYPES[f] for key, f in RADIO_FIELDS.items()}, f"{at}radio.", where)
    for key, value in radio.items():  # loss as a float (TOML's 0 is an int), finite
        f = RADIO_FIELDS[key]
        out.append((f, _vary_value(value, VARY_TYPES[f], f"{where}: '{at}radio.{key}'")))
    learning = r.get("learning", {})
    _check_keys(learning, {key: VARY_TYPES[key] for key in LEARNING_FIELDS}, f"{at}learning.", where)
    for key, value in learning.items():
        out.append((key, _vary_value(value, VARY_TYPES[key], f"{where}: '{at}learning.{key}'")))
    return out


def read_toml(path: Path, what: str, missing: str) -> dict[str, Any]:
    """A grid file's TOML (an experiment's, lcn sweep's), or one line: `missing` when it is no file."""
    if not path.is_file():
        raise ExperimentError(f"{what} {str(path)!r} {missing}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ExperimentError(f"{what} {str(path)!r} is not valid TOML: {exc}") from exc


def read_counts(data: dict[str, Any], where: str, count_key: str, max_count: int) -> tuple[int, int, int, int]:
    """A file's trials per point (under `count_key`), ticks, record_every and first_seed, each
    checked in one line (an experiment's `trials`, a sweep's `seeds`)."""
    count = check_count(data.get(count_key, 10), f"{where}: {count_key!r}", 1, max_count)
    ticks = check_count(data.get("ticks", 10_000), f"{where}: 'ticks'", 1, MAX_TICKS)
    record_every = check_count(data.get("record_every", 10), f"{where}: 'record_every'", 1, MAX_TICKS)
    first_seed = check_count(data.get("first_seed", 0), f"{where}: 'first_seed'", 0, 2**63 - 1 - max_count)
    return count, ticks, record_every, first_seed


def load_experiment(path: Path) -> Experiment:
    where = str(path)
    data = read_toml(path, "experiment", "is neither a built-in name (paper) nor a file")
    _check_keys(data, _TOP_KEYS, "", where)
    trials, ticks, record_every, first_seed = read_counts(data, where, "trials", MAX_TRIALS)
    base = load_scenario(path.parent / data["scenario"]) if "scenario" in data else Scenario()
    rows: list[Row] = []
    for k, r in enumerate(data.get("rows", [])):
        if not isinstance(r, dict):
            raise ExperimentError(f"{where}: 'rows[{k}]' must be a table ([[rows]] with controller = ...), got {r!r}")
        _check_keys(r, _ROW_KEYS, f"rows[{k}].", where)
        ctrl = r.get("controller")
        if ctrl not in CONTROLLERS:
            raise ExperimentError(f"{where}: 'rows[{k}].controller' must be one of {', '.join(CONTROLLERS)}; "
                                  f"got {ctrl!r}")
        qt = r.get("qtable", "")
        rl_only = [key for key in ("qtable", "frozen", "greedy") if r.get(key)]  # meaningless for a hard-coded one
        if rl_only and not hasattr(CONTROLLERS[ctrl], "RL_ACTIONS"):
            raise ExperimentError(f"{where}: 'rows[{k}].{rl_only[0]}' needs a learning controller, not {ctrl!r}")
        if qt and not Path(qt).is_absolute():
            qt = str((path.parent / qt).resolve())
        fixed: list[tuple[str, Any]] = [(key, r[key]) for key in ("frozen", "greedy") if key in r]
        fixed += _table_overrides(r, k, where)
        vary = r.get("vary", {})
        grid: list[tuple[str, list[Any]]] = []
        size = 1
        for key, values in vary.items():
            at = f"{where}: 'rows[{k}].vary.{key}'"
            if key not in VARY_TYPES:
                raise ExperimentError(f"{where}: unknown key 'rows[{k}].vary.{key}'; allowed here: {', '.join(VARYING)}")
            if not isinstance(values, list) or not values:
                raise ExperimentError(f"{at} must be a non-empty list of values, got {values!r}")
            grid.append((key, [_vary_value(v, VARY_TYPES[key], at) for v in values]))
            size *= len(values)
        if len(rows) + size > MAX_ROWS:
            raise ExperimentError(f"{where}: 'rows[{k}]' takes the grid past {MAX_ROWS:,} rows; vary fewer values")
        label = r.get("label", ctrl)
        roles = {key: r[key] for key in ("twin", "ablation_of") if key in r}
        if roles and grid:
            raise ExperimentError(f"{where}: 'rows[{k}].{next(iter(roles))}' cannot go with 'vary' (every varied row "
                                  "would claim the same role); write one row per value")
        combos: list[list[tuple[str, Any]]] = [[]]
        for key, values in grid:
            combos = [c + [(key, v)] for c in combos for v in values]
        for combo in combos:
            suffix = " ".join(f"{key}={v}" for key, v in combo)
            rows.append(Row(f"{label} {suffix}".strip(), ctrl, qt, tuple(fixed + combo), **roles))
    if not rows:
        raise ExperimentError(f"{where}: no [[rows]]")
    check_roles(rows, where)
    exp = Experiment(data.get("name", path.stem), rows, trials, ticks, record_every, first_seed, base)
    for row in rows:  # check every scenario now, not in a worker an hour later
        try:
            exp.scenario(row, exp.first_seed)
        except ScenarioError as exc:
            raise ExperimentError(f"{where}: row {row.label!r}: {str(exc).removeprefix('command line: ')}") from None
    return exp


# -- the rows' tables and the trials' keys -------------------------------------------------


def row_tables(exp: Experiment) -> dict[str, bytes | None]:
    """Each row's boot table (by slug), read and checked as its robots would check it.

    A table that is missing or refused (corrupt, another controller's, another shape) is an
    error naming the row: the row is never run from a default table under a "trained" label."""
    tables: dict[str, bytes | None] = {}
    for row in exp.rows:
        if not row.qtable:
            tables[row.slug] = None
            continue
        cls = CONTROLLERS[row.controller]
        try:
            table = read_qt(row.qtable, row.controller, len(cls.RL_STATES), len(cls.RL_ACTIONS))
        except QTableError as exc:
            raise ExperimentError(f"row {row.label!r}: {exc}; nothing was run (make the table with lcn train)") from None
        rec = read_seeds(row.qtable)  # a table is never tested on the seeds it was trained or evaluated on
        if rec is not None:
            check_disjoint(rec, exp.seeds(), row.label)
        tables[row.slug] = table.blob()
    return tables


def trial_key(sc: Scenario, table: bytes | None, record_every: int) -> dict[str, Any]:
    """What a trial's outputs depend on, as trial.json records it."""
    return {
        "scenario_sha256": hashlib.sha256(sc.to_toml().encode("utf-8")).hexdigest(),
        "qtable_sha256": hashlib.sha256(table).hexdigest() if table is not None else None,
        "record_every": record_every,
    }


def trial_complete(d: Path, ticks: int) -> bool:
    """A trial's folder holds every output and its summary covers all ticks."""
    try:
        s = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(s, dict) and s.get("ticks") == ticks and isinstance(s.get("trace_sha256"), str)
            and all((d / f).is_file() for f in ("metrics.csv", "trace.npz", "scenario.toml")))


def trial_matches(d: Path, key: dict[str, Any]) -> bool:
    """The trial in `d` was made from exactly `key` (its trial.json)."""
    try:
        return json.loads((d / TRIAL_KEY).read_text()) == key
    except (OSError, ValueError):
        return False


def _inside(out: Path, d: Path) -> None:
    """Refuse to delete or replace anything that is not strictly below --out (links followed)."""
    base, target = out.resolve(), d.resolve()
    if target == base or base not in target.parents:
        raise ExperimentError(f"internal: {str(d)!r} is not inside --out {str(out)!r}; nothing was deleted")


# -- running ---------------------------------------------------------------------------


Job = tuple[Scenario, bytes | None, str, str, int, dict[str, Any]]
#: A finished trial as a worker hands it back: its folder (Job's dest) and {file name: content},
#: or the error that stopped it.
TrialFiles = tuple[str, "dict[str, bytes] | Exception"]


def trial_files(job: Job, result) -> dict[str, bytes]:
    """A finished trial's outputs as {file name: bytes}, trial.json included: what `lcn run`
    writes (tools.run.run_files, no PNG), made in memory (a worker of a Dask cluster may not
    see --out at all). The scenario names no file inside its folder (an experiment's robots
    boot from bytes, not from a qtable.qt copy), so its paths are written absolute wherever the
    files go, as from the temporary folder they were once written into and read back (the same
    bytes, without the folder's file-system work)."""
    files = run_files(result)
    files[TRIAL_KEY] = (json.dumps(job[5], indent=2) + "\n").encode("utf-8")
    return dict(sorted(files.items()))


def store_trial(out: Path, dest: str, files: dict[str, bytes]) -> str:
    """Write a trial's files into its folder (by the process that holds --out's lock, whoever ran
    it): into <trial>.partial, then renamed, so a folder named trial-<seed> is always complete."""
    d = Path(dest)
    tmp = d.with_name(d.name + ".partial")
    _inside(out, tmp)
    _inside(out, d)
    for name in files:
        if name != Path(name).name or name in ("", ".", ".."):  # a worker names files, never paths
            raise ExperimentError(f"internal: a worker returned the file name {name!r} for {dest!r}; nothing written")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    shutil.rmtree(d, ignore_errors=True)
    tmp.rename(d)
    return dest


def store_batch(out: Path, done: list[TrialFiles]) -> int:
    """Store a batch's finished trials; then raise the first failed trial's error, if one failed
    (the others are written first, as a trial alone would have been). Returns the count stored."""
    errors = [r for _d, r in done if isinstance(r, Exception)]
    for dest, files in done:
        if not isinstance(files, Exception):
            store_trial(out, dest, files)
    if errors:
        raise errors[0]
    return len(done)


#: Trial-ticks stepped so far in this run, summed over every worker (a shared counter the
#: parent's progress bar reads while it waits for batches), or None when no bar is drawn.
_TICKS: Any = None
#: Called after each count in the parent's own process (one job: it redraws the bar), or None.
_ON_TICK: Callable[[], None] | None = None


def _count_ticks(counter: Any, on_tick: Callable[[], None] | None = None) -> None:
    """A pool worker's initializer (and the parent's, with one job): where to count ticks."""
    global _TICKS, _ON_TICK
    _TICKS = counter
    _ON_TICK = on_tick


def _tick_counter(trials: int) -> Any:
    """A progress callback for `trials` trials that adds each one's new ticks to _TICKS."""
    counter = _TICKS
    if counter is None:
        return None
    hook = _ON_TICK
    last = [0] * trials

    def progress(k: int, tick: int, _total: int) -> None:
        with counter.get_lock():
            counter.value += tick - last[k]
        last[k] = tick
        if hook is not None:
            hook()

    return progress


def _run_trial(job: Job) -> TrialFiles:
    sc, table, _out, dest, record_every, _key = job
    sim = Simulation(sc, stores=table)
    one = _tick_counter(1)
    result = sim.run(record_every=record_every, progress=None if one is None else lambda t, n: one(0, t, n))
    return dest, trial_files(job, result)


def _run_batch(batch: list[Job]) -> list[TrialFiles]:
    """Trials that share a `simhost.batch.batch_key` and a record_every, stepped together
    (`BatchSimulation`), each made into the files `_run_trial` makes (the same bytes). A trial
    that failed comes back as its error, beside the others. This is what a worker runs, in the
    local pool and on a Dask cluster alike; it writes no file."""
    if len(batch) == 1:
        try:
            return [_run_trial(batch[0])]
        except Exception as exc:  # handed back like a batch's failed trial: the caller raises it
            return [(batch[0][3], exc)]
    sims = [Simulation(sc, stores=table) for sc, table, *_ in batch]
    results = BatchSimulation(sims).run(record_every=batch[0][4], progress=_tick_counter(len(sims)))
    return [(job[3], r if isinstance(r, Exception) else trial_files(job, r)) for job, r in zip(batch, results)]


#: Set in the pool's environment, unless the user set them, before its processes import numpy:
#: OpenBLAS's thread pool (nothing in a trial calls BLAS; each worker's idle pool spun ~0.04 CPU s
#: after the import, beside the other workers), and so no thread in the fork server when it forks.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1"}


@contextmanager
def _worker_env() -> Iterator[None]:
    """WORKER_ENV in os.environ while the pool starts and runs (this process imported numpy
    long before: only the children see it); the previous environment afterwards."""
    added = [k for k in WORKER_ENV if k not in os.environ]
    os.environ.update({k: WORKER_ENV[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _pool_context() -> Any:
    """Where the pool's workers come from: never a fork of this process (its numpy, pymunk and
    threads, a half-built world or a held lock, stay here), always a fresh interpreter's state.
    On Linux, forked from multiprocessing's fork server: a fresh process that has imported this
    module (and so simhost, the firmware, numpy, pymunk) once and nothing else; each worker starts
    with the imports done. At 2 jobs that took 0.5-1 s off the wall (the spawned workers imported
    at once, on both cores; load average 8-11) and 0.22-0.25 CPU s (one import instead of two) of
    each run; a trial's result depends only on its scenario, table and seed, either way. Elsewhere (macOS, whose
    system libraries may start threads a fork does not copy: Python spawns there by default;
    Windows), and on a Python whose fork server cannot be stopped (`_server_stopped`), spawned,
    each importing it."""
    from multiprocessing import forkserver

    if sys.platform.startswith("linux") and callable(getattr(getattr(forkserver, "_forkserver", None), "_stop", None)):
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return multiprocessing.get_context("spawn")


@contextmanager
def _server_stopped(ctx: Any) -> Iterator[None]:
    """Stop the fork server after the pool (a fork-server context): it is this process's child
    and its workers are its children, so only when it ends do their CPU seconds count among this
    process's children's, as a spawned pool's do when it closes (lcn bench reads them there).
    The next pool starts a new server (the import again, once)."""
    try:
        yield
    finally:
        if ctx.get_start_method() == "forkserver":
            from multiprocessing import forkserver

            forkserver._forkserver._stop()


def plan_batches(todo: list[Job], size: int, jobs: int = 1) -> list[list[Job]]:
    """The trials in batches of at most `size` that can be stepped together (the same
    `batch_key` and record_every), in the grid's order within each; a group is cut into equal
    batches, and further while there are fewer batches than `jobs`, so every worker has one.
    A group is dealt out in turn (trial t of p batches into batch t mod p), so every batch
    holds the same mix of the group's rows: cut in runs, the paper's LRSF group gave one batch
    of ten hard-coded and five RL trials and one of fifteen RL trials (7.9 against 10.7 CPU s),
    and with two workers one waited for the other."""
    groups: dict[tuple, list[Job]] = {}
    for job in todo:
        groups.setdefault((batch_key(job[0]), job[4]), []).append(job)
    parts = {key: max(1, math.ceil(len(g) / max(1, size))) for key, g in groups.items()}
    while sum(parts.values()) < jobs:
        key = max(groups, key=lambda k: len(groups[k]) / parts[k])
        if len(groups[key]) <= parts[key]:
            break
        parts[key] += 1
    out: list[list[Job]] = []
    for key, g in groups.items():
        p = min(parts[key], len(g))
        out += [g[i::p] for i in range(p)]
    return out


@dataclass(frozen=True)
class GridResult:
    ran: int
    skipped: int
    #: Of `ran`: trials whose folder held a complete trial made for another scenario, table or record_every.
    redone: int
    wall_s: float
    #: Worker processes (threads, on Dask) the trials were dealt to: --jobs, or the cluster's.
    slots: int = 1
    #: Where they ran, for the summary line: "2 job(s)", or "Dask local:2 (2 workers)".
    engine: str = ""


def run_trials(exp: Experiment, out: Path, jobs: int, quiet: bool = False,
               tables: dict[str, bytes | None] | None = None, batch: int = BATCH_TRIALS,
               scheduler: str | None = None, scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S) -> GridResult:
    """Run every trial that is missing, half-written or made for something else; reuse the others.
    `batch`: the most trials stepped together in one worker (1: each alone). `scheduler`: run
    them on that Dask cluster (tcp://HOST:PORT or local:N, tools.cluster) instead of a local pool
    of `jobs` processes; either way this process writes every trial into `out` (store_trial)."""
    tables = row_tables(exp) if tables is None else tables
    if scheduler is not None:
        from tools.cluster import parse_scheduler

        parse_scheduler(scheduler)  # a malformed address is refused before anything is planned
    todo: list[Job] = []
    skipped = redone = 0
    for row in exp.rows:
        table = tables[row.slug]
        for seed in exp.seeds():
            d = exp.trial_dir(out, row, seed)
            sc = exp.scenario(row, seed)
            key = trial_key(sc, table, exp.record_every)
            if trial_complete(d, exp.ticks):
                if trial_matches(d, key):
                    skipped += 1
                    continue
                redone += 1
            todo.append((sc, table, str(out), str(d), exp.record_every, key))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bar = ProgressBar(len(todo), f"experiment {exp.name}", unit="trials", enabled=False if quiet else None)
    done = 0
    slots, engine = jobs, f"{jobs} job(s)" if scheduler is None else f"Dask {scheduler} (not started: nothing to run)"
    if todo and scheduler is not None:
        slots, engine = _run_on_cluster(exp, out, todo, batch, bar, scheduler, scheduler_timeout_s)
    elif todo:
        batches = plan_batches(todo, batch, jobs) if batch > 1 else [[job] for job in todo]
        ctx = _pool_context()
        # The bar moves with the trials' ticks, as the workers step them (a batch of 16 is a
        # quarter of the paper's grid: by finished trials alone it would jump four times).
        counter = ctx.Value("q", 0) if bar.enabled else None

        def show(finished: int) -> None:
            ticks = counter.value if counter is not None else 0
            bar.update(max(finished, min(len(todo), ticks // max(1, exp.ticks))))

        if jobs <= 1:
            _count_ticks(counter, lambda: show(done))
            try:
                for b in batches:
                    done += store_batch(out, _run_batch(b))
                    show(done)
            finally:
                _count_ticks(None)
        else:
            with _worker_env(), _server_stopped(ctx), \
                    ctx.Pool(min(jobs, len(batches)), initializer=_count_ticks, initargs=(counter,)) as pool:
                it = pool.imap_unordered(_run_batch, batches)
                while done < len(todo):
                    try:
                        finished = it.next(timeout=0.5 if counter is not None else None)
                    except multiprocessing.TimeoutError:
                        show(done)
                        continue
                    except StopIteration:
                        break
                    done += store_batch(out, finished)
                    show(done)
        bar.close()
    return GridResult(len(todo), skipped, redone, time.perf_counter() - t0, slots, engine)


def _run_on_cluster(exp: Experiment, out: Path, todo: list[Job], batch: int, bar: ProgressBar, scheduler: str,
                    timeout_s: float) -> tuple[int, str]:
    """The trials of `todo` on a Dask cluster, a task per batch (planned for the cluster's
    worker threads as for a pool's jobs), each task's trials stored here as it finishes.
    Returns (worker threads, a description for the summary line)."""
    import threading

    from tools.cluster import Cluster

    with Cluster.connect(scheduler, timeout_s) as c:
        want = c.check_workers()  # before any trial runs: every worker in this environment, or one line
        slots, workers = c.slots(), c.workers()
        batches = plan_batches(todo, batch, slots) if batch > 1 else [[job] for job in todo]
        done = 0
        running = 0  # ticks of the tasks under way (their latest events)
        lock = threading.Lock()  # the bar is drawn from here and from Dask's event thread

        def show() -> None:
            # Below the end until the last trial is stored: a dead worker's last count stays in
            # `running` until its task, rerun elsewhere, reports again.
            with lock:
                left = len(todo) - done
                bar.update(done + min(max(0, left - 1), running // max(1, exp.ticks)) if left else done)

        def on_ticks(ticks: dict[str, int]) -> None:
            nonlocal running
            running = sum(ticks.values())
            show()

        results = c.map_unordered(_run_batch, batches, want, init=_count_ticks if bar.enabled else None,
                                  on_ticks=on_ticks if bar.enabled else None)
        for finished in results:
            n = store_batch(out, finished)
            with lock:
                done += n
            show()
        bar.close()
        return slots, f"Dask {scheduler} ({workers} worker(s), {slots} thread(s))"


def run_grid(exp: Experiment, out: Path, jobs: int, quiet: bool = False,
             batch: int = BATCH_TRIALS) -> tuple[int, int, float]:
    """Run every missing trial; return (trials run, trials skipped, wall seconds)."""
    g = run_trials(exp, out, jobs, quiet, batch=batch)
    return g.ran, g.skipped, g.wall_s


# -- one experiment per output folder ----------------------------------------------------------


def _lock_pid(lock: Path) -> int | None:
    """The pid in a lock file; None when it holds none (being written, or not ours); -1 when gone."""
    try:
        text = lock.read_text(encoding="ascii", errors="replace").strip()
    except FileNotFoundError:
        return -1
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


@contextmanager
def out_lock(out: Path) -> Iterator[Path]:
    """Hold <out>/.lock (our pid) while the block runs; removed at the end, also on an error."""
    out.mkdir(parents=True, exist_ok=True)
    lock = out / LOCK_NAME
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = _lock_pid(lock)
            if pid == -1:  # released between our two looks: try again
                continue
            if pid is None or _alive(pid):
                who = f"pid {pid}" if pid is not None else "a process that wrote no pid"
                raise ExperimentError(f"--out {str(out)!r} is in use by another lcn experiment ({who}, lock file "
                                      f"{str(lock)!r}); wait for it to end, or use another --out") from None
            print(f"lcn experiment: warning: {str(lock)!r} was left by pid {pid}, which no longer runs; "
                  "taking it over (its half-written trials are redone)", file=sys.stderr)
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w", encoding="ascii") as fh:
            fh.write(f"{os.getpid()}\n")
        break
    else:
        raise ExperimentError(f"could not take the lock {str(lock)!r} (other experiments keep taking it)")
    try:
        yield lock
    finally:
        if _lock_pid(lock) == os.getpid():
            lock.unlink(missing_ok=True)


def add_scheduler_arguments(p: argparse.ArgumentParser, work: str = "the trials", into: str = "into --out") -> None:
    """--scheduler and --scheduler-timeout, as lcn experiment, lcn sweep and lcn train take them
    (`work`: what runs there; `into`: where this process writes the results)."""
    p.add_argument("--scheduler", metavar="ADDRESS|local:N",
                   help=f"run {work} on a Dask cluster: tcp://HOST:PORT of a running `dask scheduler`, or local:N "
                   "for N worker processes on this machine (default: a local pool of --jobs processes); the results "
                   f"are written here, {into}, by this process")
    p.add_argument("--scheduler-timeout", type=float, default=SCHEDULER_TIMEOUT_S, metavar="S",
                   help="seconds to wait for the scheduler to answer, then for its first worker")


def check_scheduler(args: argparse.Namespace) -> None:
    """--scheduler and its timeout refused in one line before anything is read or locked."""
    if args.scheduler is not None:
        from tools.cluster import parse_scheduler

        parse_scheduler(args.scheduler)  # refused in one line before anything is read or locked
        if not (math.isfinite(args.scheduler_timeout) and 0 < args.scheduler_timeout <= 3600):
            raise ExperimentError(f"--scheduler-timeout must be 0..3600 seconds, got {args.scheduler_timeout:g}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", metavar="NAME|FILE", help="a built-in experiment (paper) or an experiment TOML")
    p.add_argument("--trials", type=int, metavar="N",
                   help="trials per row, seeds 0..N-1 (default: the experiment's; paper: 10)")
    p.add_argument("--ticks", type=int, metavar="T", help="ticks per trial (default: the experiment's; paper: 10000)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes (default: all cores, here %(default)s)")
    p.add_argument("--batch", type=int, default=BATCH_TRIALS, metavar="N",
                   help="the most trials one worker steps together (same arena, field and ticks; 1: each alone); "
                   "the outputs are the same")
    add_scheduler_arguments(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/experiment-<name>/); one experiment at a "
                   "time (<out>/.lock)")
    p.add_argument("--snapshots", default=SNAPSHOTS, metavar="T,T,...",
                   help="ticks of the snapshot strips, each shown at the recorded frame nearest it")
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    from tools.report import write_report  # matplotlib, loaded only when a report is written

    if args.experiment == "paper":
        exp = paper_experiment()
    else:
        exp = load_experiment(Path(args.experiment))
    if args.trials is not None:
        exp.trials = check_count(args.trials, "--trials", 1, MAX_TRIALS)
    if args.ticks is not None:
        exp.ticks = check_count(args.ticks, "--ticks", 1, MAX_TICKS)
    check_count(args.jobs, "--jobs", 1, 1024)
    check_count(args.batch, "--batch", 1, MAX_TRIALS)
    check_scheduler(args)
    try:
        snaps = sorted({int(t) for t in args.snapshots.split(",") if t.strip()})
    except ValueError:
        raise ExperimentError(f"--snapshots takes ticks separated by commas, got {args.snapshots!r}") from None
    tables = row_tables(exp)  # every row's table checked before anything runs or is locked
    out = Path(args.out) if args.out else Path("runs") / f"experiment-{slug_of(exp.name) or 'unnamed'}"
    with out_lock(out):
        g = run_trials(exp, out, args.jobs, args.quiet, tables, batch=args.batch, scheduler=args.scheduler,
                       scheduler_timeout_s=args.scheduler_timeout)
        total = len(exp.rows) * exp.trials
        redone = f" ({g.redone} redone: made for another scenario, Q-table or record_every)" if g.redone else ""
        where = g.engine if g.engine else f"{args.jobs} job(s)"
        print(f"experiment {exp.name}: {len(exp.rows)} rows x {exp.trials:,} trials x {exp.ticks:,} ticks: ran {g.ran:,}"
              f"{redone}, skipped {g.skipped} complete, in {g.wall_s:.1f} s with {where}")
        paths = write_report(exp, out, snaps, wall_s=g.wall_s, jobs=g.slots, ran=g.ran, total=total,
                             redone=g.redone)
    print("wrote " + ", ".join(str(p.relative_to(out)) for p in paths) + f" in {out}/")
    return 0
