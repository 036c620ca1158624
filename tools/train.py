"""`lcn train`: Q-tables learned in the simulator, over episodes, at one or more learning rates.

    lcn train --controller hrsf-rl --episodes 20 --ticks 10000 --seed 1000
    lcn train --controller lrsf-rl --learning-rates 0.05,0.1,0.3 --out runs/lrsf/lrsf-rl.qt

Writes NAME.qt (--out; default ``runs/train-<controller>/<controller>.qt``, never the
committed tables/: copy a table there by hand), the best learning rate's table; with several
rates also NAME-lr<rate>.qt for each; and NAME.training.csv beside it, named after the table so
that two tables trained into one folder keep their own logs (learning_rate, episode, seed,
mean_reward, ticks_to_one_cluster, final_lcn_ratio). The best rate is the one with the highest mean reward
over the last quarter of its episodes. Episodes use seeds S, S+1, ... (default S = 1000, apart
from the evaluation seeds 0-9 of the paper's experiments). The rates' episodes e run together
(`simhost.training.train_rates`); each rate's table and log are what it gives trained alone.

    lcn train --controller hrsf-rl --learning-rates 0.05,0.1,0.2,0.3 --jobs 2
    lcn train --controller hrsf-rl --learning-rates 0.05,0.1,0.2,0.3 --scheduler tcp://10.0.0.5:8786

With --jobs N (a local pool of spawned processes, as lcn experiment's) or --scheduler
ADDRESS|local:N (a Dask cluster, tools.cluster: its version check, its tick events) the work is
cut into tasks (`TrainTask`), planned for the workers (`plan_tasks`): a task of kind "chains" is
the chains of a group of rates (rate i of R into group i mod P, P = min(workers, R)), stepped
together as train_rates steps them, so every worker has a chain while there are rates enough. A
worker returns its rates' tables and rows; this process writes every file, so the .qt files and
the CSV are the same bytes whatever --jobs or --scheduler (tests/test_train_parallel.py). The
chains of one rate cannot be cut further (episode e+1 boots from episode e's table); issue 14's
episodes over many seeds and held-out evaluations are to come as further kinds of task
(TASK_KINDS), dealt out the same way.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from simhost.scenario import Scenario, ScenarioError, load_scenario
from simhost.qtfile import write_qt
from simhost.training import TRAINING_COLUMNS, TrainingOutcome, train_rates, training_csv_path
from tools.experiment import _count_ticks, _tick_counter, add_scheduler_arguments, check_count, check_scheduler
from tools.options import TRAIN_EPISODES, TRAIN_SEED, add_controller, add_quiet
from tools.progress import ProgressBar

#: The most worker processes --jobs starts (as lcn experiment's).
MAX_JOBS = 1024


@dataclass(frozen=True)
class TrainTask:
    """One unit of training work a worker runs (pickled to a pool process or a Dask worker).

    kind "chains": every episode of `rates` (stepped together, simhost.training.train_rates);
    `positions` says where each rate's outcome goes in the run's list of rates."""

    kind: str
    scenario: Scenario
    episodes: int
    rates: tuple[float, ...]
    positions: tuple[int, ...]
    shared: bool


#: What a worker returns for a task: (position in the run's rates, outcome) per rate.
TaskResult = list[tuple[int, TrainingOutcome]]


def plan_tasks(sc: Scenario, episodes: int, rates: list[float], shared: bool, workers: int) -> list[TrainTask]:
    """The rates' chains as min(workers, rates) tasks, rate i into task i mod P (as
    tools.experiment.plan_batches deals a group out), so the tasks hold equal numbers of rates."""
    p = max(1, min(workers, len(rates)))
    return [TrainTask("chains", sc, episodes, tuple(rates[i::p]), tuple(range(i, len(rates), p)), shared)
            for i in range(p)]


def _run_chains(task: TrainTask) -> TaskResult:
    one = _tick_counter(1)  # the pool's shared counter, or the Dask task's event counter (None: no bar)
    outcomes = train_rates(task.scenario, task.episodes, list(task.rates), shared=task.shared,
                           on_tick=None if one is None else (lambda ticks: one(0, ticks, 0)))
    return list(zip(task.positions, outcomes))


#: A task's kind -> what runs it (issue 14: "episodes" over seeds, "evaluation" on held-out seeds).
TASK_KINDS: dict[str, Callable[[TrainTask], TaskResult]] = {"chains": _run_chains}


def run_task(task: TrainTask) -> TaskResult:
    """What a worker runs, in the local pool and on a Dask cluster alike; it writes no file."""
    return TASK_KINDS[task.kind](task)


def _rates(text: str) -> list[float]:
    try:
        rates = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--learning-rates takes numbers separated by commas, got {text!r}")
    if not rates:
        raise argparse.ArgumentTypeError("--learning-rates needs at least one rate")
    return rates


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = Scenario()
    add_controller(p, learners_only=True, help="the learning controller to train")
    p.add_argument("--episodes", type=int, default=TRAIN_EPISODES, metavar="E", help="episodes per learning rate")
    p.add_argument("--ticks", type=int, metavar="T", help=f"ticks per episode (default: the scenario's; {d.ticks})")
    p.add_argument("--seed", type=int, default=TRAIN_SEED, metavar="S", help="first episode's seed")
    p.add_argument("--out", metavar="FILE.qt",
                   help="where to write the trained table (default runs/train-<controller>/<controller>.qt); "
                        "its log, NAME.training.csv for NAME.qt, goes beside it")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's set-up)")
    p.add_argument("--learning-rates", type=_rates, metavar="A[,A...]",
                   help=f"learning rates to try (default: the scenario's; {d.learning_rate:g})")
    p.add_argument("--per-robot", action="store_true",
                   help="each robot learns its own table (default: one table shared by all robots)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes the learning rates' chains are split over (default: all cores, here "
                        "%(default)s; 1, or one rate: all in this process); the files are the same")
    add_scheduler_arguments(p, "the learning rates' chains", "as --out and beside it")
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_overrides(controller=args.controller, ticks=args.ticks, seed=args.seed)
    if args.episodes < 1:
        raise ScenarioError(f"--episodes must be >= 1, got {args.episodes}")
    out = Path(args.out) if args.out else Path("runs") / f"train-{sc.controller}" / f"{sc.controller}.qt"
    if out.suffix != ".qt":
        raise ScenarioError(f"--out must name a .qt file, got {str(out)!r}")
    check_count(args.jobs, "--jobs", 1, MAX_JOBS)
    check_scheduler(args)
    rates = args.learning_rates or [sc.learning_rate]
    # Every rate's episode e runs together with the others' (simhost.training.train_rates): one bar.
    bar = ProgressBar(len(rates) * args.episodes * sc.ticks, f"{sc.controller} lr={','.join(f'{lr:g}' for lr in rates)}",
                      unit="ticks", enabled=False if args.quiet else None)

    def episode_done(row: tuple) -> None:
        bar.postfix = f"lr={row[0]:g} episode {row[1] + 1}: mean reward {row[3]:+.3f}"
        if not bar.enabled and not args.quiet:
            one = "never one cluster" if row[4] is None else f"one cluster at t={row[4]:,}"
            print(f"{sc.controller} lr={row[0]:g} episode {row[1] + 1}/{args.episodes} (seed {row[2]}): "
                  f"mean reward {row[3]:+.3f}, {one}, final LCN ratio {row[5]:.3f}")

    shared = not args.per_robot
    if args.scheduler is not None:
        outcomes, engine = _on_cluster(sc, args.episodes, rates, shared, bar, episode_done, args.scheduler,
                                       args.scheduler_timeout)
    elif args.jobs > 1 and len(rates) > 1:
        tasks = plan_tasks(sc, args.episodes, rates, shared, args.jobs)
        engine = f"{len(tasks)} job(s)"
        outcomes = _in_pool(tasks, len(rates), bar, episode_done)
    else:
        engine = "1 job"
        outcomes = train_rates(sc, args.episodes, rates, shared=shared, on_tick=bar.update, on_episode=episode_done)
    bar.close()
    best = max(outcomes, key=lambda o: o.score())
    written = [write_qt(out, best.table)]
    if len(outcomes) > 1:
        for o in outcomes:
            written.append(write_qt(out.with_name(f"{out.stem}-lr{o.learning_rate:g}.qt"), o.table))
    csv_path = training_csv_path(out)
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(TRAINING_COLUMNS)
        for o in outcomes:
            for row in o.rows:
                w.writerow([f"{v:.6f}" if isinstance(v, float) else ("" if v is None else v) for v in row])
    written.append(csv_path)
    mode = "per-robot tables" if args.per_robot else "one shared table"
    for o in outcomes:
        mark = "  <- best" if o is best else ""
        print(f"learning rate {o.learning_rate:g}: mean reward over the last quarter {o.score():+.3f}{mark}")
    print(f"{sc.controller}: {args.episodes} episodes x {sc.ticks:,} ticks per rate, {mode}, seeds {sc.seed}.."
          f"{sc.seed + args.episodes - 1}; best learning rate {best.learning_rate:g}; ran on {engine}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _collect(results: list[TrainingOutcome | None], got: TaskResult,
             episode_done: Callable[[tuple], None]) -> None:
    """A finished task's outcomes into their places, its rows reported (as each episode's, in one go)."""
    for i, o in got:
        results[i] = o
        for row in o.rows:
            episode_done(row)


def _in_pool(tasks: list[TrainTask], rates: int, bar: ProgressBar,
             episode_done: Callable[[tuple], None]) -> list[TrainingOutcome]:
    """The tasks in a pool of spawned processes (as lcn experiment's: no forked numpy/pymunk
    state), the bar fed by their shared tick counter (tools.experiment._count_ticks)."""
    ctx = multiprocessing.get_context("spawn")
    counter = ctx.Value("q", 0) if bar.enabled else None
    results: list[TrainingOutcome | None] = [None] * rates
    with ctx.Pool(len(tasks), initializer=_count_ticks, initargs=(counter,)) as pool:
        it = pool.imap_unordered(run_task, tasks)
        left = len(tasks)
        while left:
            try:
                got = it.next(timeout=0.5)
            except multiprocessing.TimeoutError:
                if counter is not None:
                    bar.update(counter.value)
                continue
            left -= 1
            _collect(results, got, episode_done)
            if counter is not None:
                bar.update(counter.value)
    return results  # type: ignore[return-value]


def _on_cluster(sc: Scenario, episodes: int, rates: list[float], shared: bool, bar: ProgressBar,
                episode_done: Callable[[tuple], None], scheduler: str,
                timeout_s: float) -> tuple[list[TrainingOutcome], str]:
    """The rates' chains on a Dask cluster (tools.cluster: every worker's environment checked
    before the first task), planned for its worker threads; the bar fed by the tasks' tick
    events. Returns the outcomes in the rates' order and where they ran."""
    from tools.cluster import Cluster

    with Cluster.connect(scheduler, timeout_s) as c:
        want = c.check_workers()
        slots, workers = c.slots(), c.workers()
        tasks = plan_tasks(sc, episodes, rates, shared, slots)
        results: list[TrainingOutcome | None] = [None] * len(rates)
        done = 0  # ticks of the finished tasks (those under way: their latest events, on_ticks)
        lock = threading.Lock()  # the bar is drawn from here and from Dask's event thread

        def on_ticks(ticks: dict[str, int]) -> None:
            with lock:
                bar.update(done + sum(ticks.values()))

        for got in c.map_unordered(run_task, tasks, want, init=_count_ticks if bar.enabled else None,
                                   on_ticks=on_ticks if bar.enabled else None):
            _collect(results, got, episode_done)
            with lock:
                done += len(got) * episodes * sc.ticks
                bar.update(done)
    return results, f"Dask {scheduler} ({workers} worker(s), {slots} thread(s))"  # type: ignore[return-value]
