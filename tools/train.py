"""`lcn train`: Q-tables learned in the simulator, over episodes, with held-out evaluation.

    lcn train --controller hrsf-rl --episodes 40 --episodes-per-round 4 --epsilon 0.3:0.02 \
        --learning-rate-schedule 0.3:0.05 --eval-every 8 --eval-seeds 200-219
    lcn train --controller lrsf-rl --learning-rates 0.05,0.1,0.3 --out runs/lrsf/lrsf-rl.qt

Two modes.

**Rounds** (one learning rate or a schedule; the default): the episodes run in rounds of R
(--episodes-per-round, default 1): every episode of a round boots from the round's table on its
own seed (episode e: seed S + e), with the schedules' epsilon and learning rate at e
(simhost.schedule), one table shared by the robots; the round's new table is the merge of its
episodes' tables (simhost.rounds.merge_tables: start + the mean of the deltas). R = 1 is the
chain of episodes, each booting from the one before: the default, because it is what `lcn
train` always did (the same table and log, byte for byte) and what learning online on a robot
is; R > 1 spreads one round over R seeds and R workers. Every K episodes (--eval-every; K a
multiple of R) the table is evaluated frozen and greedy on the held-out seeds (--eval-seeds),
and the best evaluation (simhost.rounds.held_out_score: more trials ending as one cluster, then a
larger union / bound, then a shorter time to a stable cluster; --best-by speed: the union counts
only up to 97%, then the faster table wins) is the table written as NAME.qt;
the last table is NAME-last.qt (with no evaluation both are the last). Writes NAME.qt,
NAME-last.qt, NAME.training.csv (learning_rate, episode, seed, mean_reward, ticks_to_one_cluster,
final_lcn_ratio), NAME.curve.csv and NAME.curve.png (training reward and held-out metrics
against episodes) and NAME.train.json (how the table was made: tools.train_files). A checkpoint,
NAME.checkpoint/, is written after every round and every evaluation: the same command run again
after an interruption continues from it and writes the files an uninterrupted run writes; a
different command is refused while it is there; it is removed when the run is done.

**Rate sweep** (--learning-rates with two or more rates, or --per-robot): the chains of
simhost.training.train_rates, one per rate, episode e of every rate stepped together; the best
rate is the one whose last table has the highest held-out score on --eval-seeds when they are
given, else the one with the highest mean training reward over the last quarter of its episodes;
writes NAME.qt (that rate's), NAME-lr<rate>.qt for each, NAME.training.csv and NAME.train.json.
No schedules, rounds or --eval-every there: train the chosen rate alone for those.

Seeds: training S .. S+E-1 (default S = 1000), evaluation (default 200-219) and the final test
seeds (tools.options.TEST_SEEDS, 100-129) must be disjoint: one line otherwise.

    lcn train --controller hrsf-rl --learning-rates 0.05,0.1,0.2,0.3 --jobs 2
    lcn train --controller hrsf-rl --episodes 40 --episodes-per-round 4 --scheduler tcp://10.0.0.5:8786

With --jobs N (a local pool of spawned processes, as lcn experiment's) or --scheduler
ADDRESS|local:N (a Dask cluster, tools.cluster: its version check, its tick events) the work is
cut into tasks (`TrainTask`, `TASK_KINDS`): "chains" (a group of rates' chains, rate i of R into
group i mod P, `plan_tasks`), "episodes" (some episodes of one round, episode i into task i mod P,
`plan_episodes`) and "evaluation" (one table on some held-out seeds, `plan_evaluation`). A
worker returns rows, tables and metrics; this process merges them in the episodes' and seeds'
order and writes every file, so every file but the PNG is the same bytes whatever --jobs or
--scheduler (tests/test_train_parallel.py, tests/test_train_rounds.py).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import multiprocessing
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.errors import LcnError
from simhost.qtfile import QTableFile, sha256_hex, write_qt
from simhost.rounds import (BEST_BY, SPEED_UNION, EpisodeSpec, best_evaluation, evaluate, merge_tables, run_episodes,
                            summarize, table_shape)
from simhost.scenario import Scenario, ScenarioError, load_scenario
from simhost.schedule import Schedule
from simhost.training import TRAINING_COLUMNS, TrainingOutcome, train_rates, training_csv_path
from tools.experiment import _count_ticks, _tick_counter, add_scheduler_arguments, check_count, check_scheduler
from tools.options import (EPISODES_PER_ROUND, EVAL_EVERY, EVAL_SEEDS, RECORD_EVERY, TEST_SEEDS, TRAIN_EPISODES,
                           TRAIN_SEED, add_controller, add_quiet, check_disjoint_seeds, given, parse_seeds, seeds_text)
from tools.progress import ProgressBar
from tools.train_files import (Checkpoint, checkpoint_dir, curve_csv, curve_paths, curve_rows, dump_json,
                               sidecar_path, write_curve_png, write_text)

#: The most worker processes --jobs starts (as lcn experiment's).
MAX_JOBS = 1024
#: The most episodes one run trains (a checkpoint row each).
MAX_EPISODES = 100_000


class TrainInterrupted(LcnError):
    """Ctrl-C (or a signal) during training: the checkpoint keeps what was done."""

    exit_code = 130


@dataclass(frozen=True)
class TrainTask:
    """One unit of training work a worker runs (pickled to a pool process or a Dask worker).

    kind "chains": every episode of `rates` (stepped together, simhost.training.train_rates);
    `positions` says where each rate's outcome goes in the run's list of rates.
    kind "episodes": the episodes `specs` of one round, each booting from `start` (None: the
    controller's default table; simhost.rounds.run_episodes).
    kind "evaluation": the table `start`, frozen and greedy, on the held-out `seeds`
    (simhost.rounds.evaluate). `positions`: where each spec's or seed's result goes."""

    kind: str
    scenario: Scenario
    episodes: int
    rates: tuple[float, ...]
    positions: tuple[int, ...]
    shared: bool
    start: tuple[int, ...] | None = None
    specs: tuple[EpisodeSpec, ...] = ()
    seeds: tuple[int, ...] = ()
    record_every: int = RECORD_EVERY

    def ticks(self) -> int:
        """The ticks this task runs (what the progress bar counts for it)."""
        trials = len(self.specs) if self.kind == "episodes" else len(self.seeds) if self.kind == "evaluation" \
            else len(self.rates) * self.episodes
        return trials * self.scenario.ticks


#: What a worker returns for a task: (position, result) per rate, episode or seed.
TaskResult = list[tuple[int, Any]]


def plan_tasks(sc: Scenario, episodes: int, rates: list[float], shared: bool, workers: int) -> list[TrainTask]:
    """The rates' chains as min(workers, rates) tasks, rate i into task i mod P (as
    tools.experiment.plan_batches deals a group out), so the tasks hold equal numbers of rates."""
    p = max(1, min(workers, len(rates)))
    return [TrainTask("chains", sc, episodes, tuple(rates[i::p]), tuple(range(i, len(rates), p)), shared)
            for i in range(p)]


def plan_episodes(sc: Scenario, start: tuple[int, ...] | None, specs: list[EpisodeSpec],
                  workers: int) -> list[TrainTask]:
    """A round's episodes as min(workers, episodes) tasks, episode i into task i mod P."""
    p = max(1, min(workers, len(specs)))
    return [TrainTask("episodes", sc, len(specs), (), tuple(range(i, len(specs), p)), True, start=start,
                      specs=tuple(specs[i::p])) for i in range(p)]


def plan_evaluation(sc: Scenario, table: tuple[int, ...], seeds: list[int], workers: int) -> list[TrainTask]:
    """One evaluation's seeds as min(workers, seeds) tasks, seed i into task i mod P."""
    p = max(1, min(workers, len(seeds)))
    return [TrainTask("evaluation", sc, 0, (), tuple(range(i, len(seeds), p)), True, start=table,
                      seeds=tuple(seeds[i::p])) for i in range(p)]


def _run_chains(task: TrainTask) -> TaskResult:
    one = _tick_counter(1)  # the pool's shared counter, or the Dask task's event counter (None: no bar)
    outcomes = train_rates(task.scenario, task.episodes, list(task.rates), shared=task.shared,
                           on_tick=None if one is None else (lambda ticks: one(0, ticks, 0)))
    return list(zip(task.positions, outcomes))


def _run_episodes(task: TrainTask) -> TaskResult:
    got = run_episodes(task.scenario, task.start, list(task.specs), task.record_every, _tick_counter(len(task.specs)))
    return list(zip(task.positions, got))


def _run_evaluation(task: TrainTask) -> TaskResult:
    assert task.start is not None
    got = evaluate(task.scenario, task.start, list(task.seeds), task.record_every, _tick_counter(len(task.seeds)))
    return list(zip(task.positions, got))


#: A task's kind -> what runs it.
TASK_KINDS: dict[str, Callable[[TrainTask], TaskResult]] = {
    "chains": _run_chains, "episodes": _run_episodes, "evaluation": _run_evaluation}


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
    p.add_argument("--episodes", type=int, default=TRAIN_EPISODES, metavar="E", help="episodes (per learning rate)")
    p.add_argument("--ticks", type=int, metavar="T", help=f"ticks per episode (default: the scenario's; {d.ticks})")
    p.add_argument("--seed", type=int, default=TRAIN_SEED, metavar="S",
                   help="first episode's seed; episode e runs on seed S+e")
    p.add_argument("--out", metavar="FILE.qt",
                   help="where to write the trained table (default runs/train-<controller>/<controller>.qt); "
                        "its log, curve, sidecar and checkpoint go beside it, named after it")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's set-up)")
    p.add_argument("--learning-rates", type=_rates, metavar="A[,A...]",
                   help=f"learning rates to try (default: the scenario's; {d.learning_rate:g}); two or more: a rate "
                        "sweep, the best rate by the held-out score of its last table when --eval-seeds is given, "
                        "else by training reward")
    p.add_argument("--learning-rate-schedule", metavar="START[:END[:exp]]",
                   help="the learning rate over the episodes, linear from START at the first to END at the last "
                        "(:exp: exponential); default: the scenario's, constant")
    p.add_argument("--epsilon", metavar="START[:END[:exp]]",
                   help=f"exploration over the episodes, as --learning-rate-schedule (default: the scenario's; "
                        f"{d.epsilon:g}, constant)")
    p.add_argument("--episodes-per-round", type=int, default=EPISODES_PER_ROUND, metavar="R",
                   help="episodes per round: each boots from the round's table on its own seed, the round's table "
                        "is their merge; 1: each episode boots from the one before")
    p.add_argument("--eval-every", type=int, default=EVAL_EVERY, metavar="K",
                   help="evaluate the table frozen and greedy on --eval-seeds every K episodes (a multiple of R) "
                        "and after the last; NAME.qt is the best evaluation's table (0: no evaluation, NAME.qt is "
                        "the last)")
    p.add_argument("--eval-seeds", default=EVAL_SEEDS, metavar="A-B",
                   help=f"held-out seeds of the evaluations (A-B or A,B,C-D), apart from the training seeds and "
                        f"the test seeds {seeds_text(TEST_SEEDS)}")
    p.add_argument("--best-by", choices=sorted(BEST_BY), default="coverage",
                   help="how the best evaluation is chosen: coverage (one cluster, then union / bound, then time to "
                        f"a stable cluster) or speed (one cluster, then union / bound up to {SPEED_UNION * 100:.0f}%%, then "
                        "time to a stable cluster) (default: %(default)s)")
    p.add_argument("--per-robot", action="store_true",
                   help="each robot learns its own table (a rate sweep's chains; default: one table shared by all "
                        "robots)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes the episodes, evaluations or rates are split over (default: all cores, "
                        "here %(default)s; 1: all in this process); the files are the same")
    add_scheduler_arguments(p, "the episodes, evaluations or rates", "as --out and beside it")
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_overrides(controller=args.controller, ticks=args.ticks, seed=args.seed)
    check_count(args.episodes, "--episodes", 1, MAX_EPISODES)
    out = Path(args.out) if args.out else Path("runs") / f"train-{sc.controller}" / f"{sc.controller}.qt"
    if out.suffix != ".qt":
        raise ScenarioError(f"--out must name a .qt file, got {str(out)!r}")
    check_count(args.jobs, "--jobs", 1, MAX_JOBS)
    check_scheduler(args)
    table_shape(sc)  # a controller that does not learn: one line before anything runs
    rates = args.learning_rates or [sc.learning_rate]
    if len(rates) > 1 or args.per_robot:
        return _sweep(args, sc, out, rates)
    return _rounds(args, sc, out, rates[0])


# -- rounds ---------------------------------------------------------------------------------


def _schedules(args: argparse.Namespace, sc: Scenario, rate: float) -> tuple[Schedule, Schedule]:
    if args.learning_rate_schedule is not None and given(args, "learning_rates"):
        raise ScenarioError("give either --learning-rates A or --learning-rate-schedule START:END, not both")
    lr = (Schedule.parse(args.learning_rate_schedule, "--learning-rate-schedule", lo_open=True)
          if args.learning_rate_schedule is not None else Schedule.constant(rate))
    eps = Schedule.parse(args.epsilon, "--epsilon") if args.epsilon is not None else Schedule.constant(sc.epsilon)
    # Both ends through the scenario's own range checks (every value lies between them).
    sc.with_overrides(learning_rate=lr.start, epsilon=eps.start)
    sc.with_overrides(learning_rate=lr.end, epsilon=eps.end)
    return eps, lr


def _scenario_text(sc: Scenario) -> str:
    return sc.to_toml()


def _rounds(args: argparse.Namespace, sc: Scenario, out: Path, rate: float) -> int:
    E = args.episodes
    R = check_count(args.episodes_per_round, "--episodes-per-round", 1, E)
    K = check_count(args.eval_every, "--eval-every", 0, E)
    if K and K % R:
        raise ScenarioError(f"--eval-every {K} must be a multiple of --episodes-per-round {R}: the table is "
                            "evaluated between rounds")
    eps, lr = _schedules(args, sc, rate)
    train_seeds = list(range(sc.seed, sc.seed + E))
    eval_seeds = parse_seeds(args.eval_seeds, "--eval-seeds") if K else []
    check_disjoint_seeds({"the training seeds": train_seeds, "--eval-seeds": eval_seeds,
                          "the test seeds": list(TEST_SEEDS)})
    from tools.provenance import provenance

    made_with = provenance()
    toml = _scenario_text(sc)
    config = {"controller": sc.controller, "episodes": E, "episodes_per_round": R, "ticks": sc.ticks,
              "first_seed": sc.seed, "epsilon": eps.text(), "learning_rate": lr.text(), "eval_every": K,
              "eval_seeds": seeds_text(eval_seeds), "record_every": RECORD_EVERY,
              "git_commit": made_with["git_commit"],
              "scenario_sha256": hashlib.sha256(toml.encode("utf-8")).hexdigest()}
    cp, resumed = Checkpoint.open(checkpoint_dir(out), config)
    epsilons = eps.values(E)
    specs = [EpisodeSpec(e, sc.seed + e, epsilons[e], lr.value(e, E)) for e in range(E)]
    due = [n for n in range(R, E + 1, R) if K and (n % K == 0)] + ([E] if K and E % K else [])
    total = (E + len(due) * len(eval_seeds)) * sc.ticks
    done = (cp.episodes_done + len(cp.evaluations) * len(eval_seeds)) * sc.ticks
    bar = ProgressBar(total, f"{sc.controller} {E} episodes", unit="ticks", enabled=False if args.quiet else None)
    talk = not bar.enabled and not args.quiet
    if resumed:
        print(f"resuming from {cp.folder}: {cp.episodes_done} of {E} episodes and {len(cp.evaluations)} "
              "evaluation(s) done")
    try:
        with _Workers(args, bar, done, max(R, len(eval_seeds))) as workers:
            while True:
                n = cp.episodes_done
                if n in due and (not cp.evaluations or cp.evaluations[-1]["episodes"] != n):
                    table = tuple(cp.table)  # type: ignore[arg-type]
                    got = workers.run(plan_evaluation(sc, table, eval_seeds, workers.slots))
                    summary = summarize(got)
                    cp.evaluations.append({"episodes": n, **summary, "table": list(table)})
                    cp.save()
                    bar.postfix = f"held-out after {n}: {_eval_line(summary, len(eval_seeds))}"
                    if talk:
                        print(f"{sc.controller} evaluation after {n}/{E} episodes (seeds "
                              f"{seeds_text(eval_seeds)}): {_eval_line(summary, len(eval_seeds))}")
                if n >= E:
                    break
                batch = specs[n:n + R]
                start = None if cp.table is None else tuple(cp.table)
                results = workers.run(plan_episodes(sc, start, batch, workers.slots))
                cp.table = list(merge_tables(results[0].start, [r.end for r in results]))
                cp.rows.extend(list(r.row) for r in results)
                cp.save()
                last = results[-1].row
                bar.postfix = f"episode {n + len(batch)}/{E}: mean reward {last[3]:+.3f}"
                if talk:
                    for r in results:
                        _say_episode(sc.controller, r.row, E)
            engine = workers.engine()
    except KeyboardInterrupt:
        bar.close()
        raise TrainInterrupted(f"interrupted after {cp.episodes_done} of {E} episodes; {cp.folder} keeps them "
                               "(and the evaluations): run the same command again to continue") from None
    bar.close()
    return _write_rounds(sc, out, cp, config, toml, eps, lr, epsilons, train_seeds, eval_seeds, made_with, engine,
                         resumed, args.best_by)


def _eval_line(s: dict[str, float], seeds: int) -> str:
    return (f"{round(s['one_cluster'] * seeds)}/{seeds} one cluster, union/bound {100 * s['union_over_bound']:.1f}%, "
            f"max overlap {s['max_overlap']:.3f}, time to stable {s['time_to_stable']:,.0f}, "
            f"reward {s['reward']:+.3f}")


def _say_episode(controller: str, row: tuple, episodes: int) -> None:
    one = "never one cluster" if row[4] is None else f"one cluster at t={row[4]:,}"
    print(f"{controller} lr={row[0]:g} episode {row[1] + 1}/{episodes} (seed {row[2]}): "
          f"mean reward {row[3]:+.3f}, {one}, final LCN ratio {row[5]:.3f}")


def _write_training_csv(path: Path, rows: list) -> Path:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(TRAINING_COLUMNS)
        for row in rows:
            w.writerow([f"{v:.6f}" if isinstance(v, float) else ("" if v is None else v) for v in row])
    return path


def _write_rounds(sc: Scenario, out: Path, cp: Checkpoint, config: dict, toml: str, eps: Schedule, lr: Schedule,
                  epsilons: list[float], train_seeds: list[int], eval_seeds: list[int], made_with: dict,
                  engine: str, resumed: bool, best_by: str) -> int:
    states, actions = table_shape(sc)
    last = QTableFile(sc.controller, states, actions, tuple(cp.table))  # type: ignore[arg-type]
    evals = [{k: v for k, v in e.items() if k != "table"} for e in cp.evaluations]
    best_k = best_evaluation(evals, best_by) if evals else None
    best = last if best_k is None else QTableFile(sc.controller, states, actions,
                                                  tuple(cp.evaluations[best_k]["table"]))
    last_path = out.with_name(f"{out.stem}-last.qt")
    written = [write_qt(out, best), write_qt(last_path, last)]
    written.append(_write_training_csv(training_csv_path(out), cp.rows))
    csv_path, png_path = curve_paths(out)
    rows = curve_rows(cp.rows, evals, best_k, epsilons)
    written.append(write_text(csv_path, curve_csv(rows)))
    title = (f"{sc.controller}: {len(cp.rows)} episodes x {sc.ticks:,} ticks, rounds of {config['episodes_per_round']}, "
             f"epsilon {eps.text()}, learning rate {lr.text()}")
    written.append(write_curve_png(png_path, title, rows, sc.ticks))
    best_info: dict[str, Any]
    if best_k is None:
        best_info = {"episodes": len(cp.rows), "evaluation": None,
                     "why": "no held-out evaluation (--eval-every 0): NAME.qt is the last table"}
    else:
        best_info = {"episodes": evals[best_k]["episodes"], "evaluation": evals[best_k],
                     "best_by": best_by, "why": BEST_BY[best_by]}
    sidecar = {
        "made_by": "lcn train (rounds)",
        "controller": sc.controller,
        "table_shape": [states, actions],
        "scenario_sha256": config["scenario_sha256"],
        "scenario_toml": toml,
        "episodes": len(cp.rows),
        "episodes_per_round": config["episodes_per_round"],
        "ticks": sc.ticks,
        "robots": sc.robots,
        "shared_table": True,
        "merge": "start + mean of the episodes' deltas, rounded half away from zero, saturated to int16",
        "epsilon": _schedule_json(eps),
        "learning_rate": _schedule_json(lr),
        "discount": sc.discount,
        "decision_ticks": sc.decision_ticks,
        "record_every": RECORD_EVERY,
        "training_seeds": seeds_text(train_seeds),
        "eval_every": config["eval_every"],
        "eval_seeds": seeds_text(eval_seeds),
        "test_seeds": seeds_text(TEST_SEEDS),
        "evaluations": evals,
        "best": best_info,
        "tables": {"best": {"file": out.name, "sha256": sha256_hex(best.blob())},
                   "last": {"file": last_path.name, "sha256": sha256_hex(last.blob())}},
        "provenance": made_with,
    }
    written.append(write_text(sidecar_path(out), dump_json(sidecar)))
    cp.remove()
    for k, e in enumerate(evals):
        mark = "  <- best" if k == best_k else ""
        print(f"held-out after {e['episodes']} episodes: {_eval_line(e, len(eval_seeds))}{mark}")
    how = "best held-out table" if best_k is not None else "no evaluation: the last table"
    print(f"{sc.controller}: {len(cp.rows)} episodes x {sc.ticks:,} ticks in rounds of {config['episodes_per_round']}, "
          f"seeds {seeds_text(train_seeds)}, epsilon {eps.text()}, learning rate {lr.text()}; {out.name}: {how}"
          f"{' (resumed)' if resumed else ''}; ran on {engine}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _schedule_json(s: Schedule) -> dict[str, Any]:
    return {"schedule": s.text(), "start": s.start, "end": s.end, "kind": s.kind}


class _LocalCounter:
    """The tick counter of work run in this process (as the pool's shared Value)."""

    def __init__(self) -> None:
        self.value = 0
        self._lock = threading.Lock()

    def get_lock(self) -> threading.Lock:
        return self._lock


class _Workers:
    """Where a run's tasks go: this process (one task, or --jobs 1), a pool of --jobs spawned
    processes (at most `most`, the largest number of tasks a map can have; started at the first
    map of two or more tasks, kept to the end), or a Dask cluster (--scheduler). `run(tasks)`
    returns every task's results in their positions."""

    def __init__(self, args: argparse.Namespace, bar: ProgressBar, done: int, most: int) -> None:
        self.jobs = min(args.jobs, max(1, most))  # no process that no task could use: at most `most` at once
        self.scheduler = args.scheduler
        self.timeout_s = args.scheduler_timeout
        self.bar = bar
        self.finished = done  # ticks of the work done (the checkpoint's, then every finished map's)
        self.slots = self.jobs
        self._pool: Any = None
        self._counter: Any = None
        self._cluster: Any = None
        self._want: Any = None
        self._lock = threading.Lock()

    def __enter__(self) -> _Workers:
        if self.scheduler is not None:
            from tools.cluster import Cluster

            self._cluster = Cluster.connect(self.scheduler, self.timeout_s)
            try:
                self._want = self._cluster.check_workers()
            except BaseException:
                self._cluster.close()
                raise
            self.slots = self._cluster.slots()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
        if self._cluster is not None:
            self._cluster.close()

    def engine(self) -> str:
        if self._cluster is not None:
            return f"Dask {self.scheduler} ({self._cluster.workers()} worker(s), {self.slots} thread(s))"
        return f"{self.jobs} job(s)" if self._pool is not None else "1 job"

    def run(self, tasks: list[TrainTask]) -> list[Any]:
        size = sum(len(t.positions) for t in tasks)
        results: list[Any] = [None] * size
        if self._cluster is not None:
            got = self._on_cluster(tasks)
        elif len(tasks) == 1:
            got = [self._here(tasks[0])]
        else:
            got = self._in_pool(tasks)
        for part in got:
            for i, r in part:
                results[i] = r
        self.finished += sum(t.ticks() for t in tasks)
        self.bar.update(self.finished)
        return results

    def _here(self, task: TrainTask) -> TaskResult:
        counter = _LocalCounter() if self.bar.enabled else None
        _count_ticks(counter, None if counter is None else (lambda: self.bar.update(self.finished + counter.value)))
        try:
            return run_task(task)
        finally:
            _count_ticks(None)

    def _in_pool(self, tasks: list[TrainTask]) -> list[TaskResult]:
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            self._counter = ctx.Value("q", 0) if self.bar.enabled else None
            self._pool = ctx.Pool(self.jobs, initializer=_count_ticks, initargs=(self._counter,))
        base = 0 if self._counter is None else self._counter.value
        it = self._pool.imap_unordered(run_task, tasks)
        out: list[TaskResult] = []
        while len(out) < len(tasks):
            try:
                out.append(it.next(timeout=0.5))
            except multiprocessing.TimeoutError:
                pass
            if self._counter is not None:
                self.bar.update(self.finished + self._counter.value - base)
        return out

    def _on_cluster(self, tasks: list[TrainTask]) -> list[TaskResult]:
        done = 0  # ticks of this map's finished tasks (those under way: their latest events)

        def on_ticks(ticks: dict[str, int]) -> None:
            with self._lock:
                self.bar.update(self.finished + done + sum(ticks.values()))

        out: list[TaskResult] = []
        per_trial = tasks[0].scenario.ticks  # every task of a map runs the same scenario's length
        for got in self._cluster.map_unordered(run_task, tasks, self._want,
                                               init=_count_ticks if self.bar.enabled else None,
                                               on_ticks=on_ticks if self.bar.enabled else None):
            out.append(got)
            with self._lock:
                done += len(got) * per_trial
        return out


# -- the rate sweep -------------------------------------------------------------------------------


def _sweep(args: argparse.Namespace, sc: Scenario, out: Path, rates: list[float]) -> int:
    why = "--per-robot" if args.per_robot else "a rate sweep (--learning-rates with two or more rates)"
    for dest, flag in (("learning_rate_schedule", "--learning-rate-schedule"), ("episodes_per_round",
                       "--episodes-per-round"), ("eval_every", "--eval-every")):
        if given(args, dest):
            raise ScenarioError(f"{flag} is not for {why}: it runs one chain of episodes per rate (--eval-seeds "
                                f"evaluates each rate's last table); train the chosen rate alone (one "
                                f"--learning-rates, shared table) for {flag}")
    if args.epsilon is not None:
        eps = Schedule.parse(args.epsilon, "--epsilon")
        if eps.start != eps.end:
            raise ScenarioError("--epsilon START:END (a schedule) is not for a rate sweep or --per-robot: give one "
                                "value, or train one rate alone for a schedule")
        sc = sc.with_overrides(epsilon=eps.start)
    train_seeds = list(range(sc.seed, sc.seed + args.episodes))
    eval_seeds = parse_seeds(args.eval_seeds, "--eval-seeds") if given(args, "eval_seeds") else []
    check_disjoint_seeds({"the training seeds": train_seeds, "--eval-seeds": eval_seeds,
                          "the test seeds": list(TEST_SEEDS)})
    # Every rate's episode e runs together with the others' (simhost.training.train_rates): one bar,
    # and the evaluations of the rates' last tables after them.
    chains = len(rates) * args.episodes * sc.ticks
    bar = ProgressBar(chains + len(rates) * len(eval_seeds) * sc.ticks,
                      f"{sc.controller} lr={','.join(f'{lr:g}' for lr in rates)}", unit="ticks",
                      enabled=False if args.quiet else None)

    def episode_done(row: tuple) -> None:
        bar.postfix = f"lr={row[0]:g} episode {row[1] + 1}: mean reward {row[3]:+.3f}"
        if not bar.enabled and not args.quiet:
            _say_episode(sc.controller, row, args.episodes)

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
    evals: list[dict[str, Any]] = []
    if eval_seeds:
        with _Workers(args, bar, chains, len(eval_seeds)) as workers:
            for o in outcomes:
                summary = summarize(workers.run(plan_evaluation(sc, o.table.values, eval_seeds, workers.slots)))
                evals.append({"learning_rate": o.learning_rate, **summary})
                bar.postfix = f"held-out lr={o.learning_rate:g}: {_eval_line(summary, len(eval_seeds))}"
    bar.close()
    if evals:
        best = outcomes[best_evaluation(evals, args.best_by)]
        best_why = f"of the rates' last tables on --eval-seeds, {BEST_BY[args.best_by]} (the first rate on a tie)"
    else:
        best = max(outcomes, key=lambda o: o.score())
        best_why = ("the highest mean training reward over the last quarter of the episodes (no --eval-seeds: no "
                    "held-out evaluation)")
    written = [write_qt(out, best.table)]
    if len(outcomes) > 1:
        for o in outcomes:
            written.append(write_qt(out.with_name(f"{out.stem}-lr{o.learning_rate:g}.qt"), o.table))
    written.append(_write_training_csv(training_csv_path(out), [row for o in outcomes for row in o.rows]))
    from tools.provenance import provenance

    toml = _scenario_text(sc)
    sidecar = {
        "made_by": "lcn train (rate sweep)",
        "controller": sc.controller,
        "scenario_sha256": hashlib.sha256(toml.encode("utf-8")).hexdigest(),
        "scenario_toml": toml,
        "episodes": args.episodes,
        "ticks": sc.ticks,
        "robots": sc.robots,
        "shared_table": shared,
        "epsilon": _schedule_json(Schedule.constant(sc.epsilon)),
        "learning_rates": rates,
        "discount": sc.discount,
        "decision_ticks": sc.decision_ticks,
        "training_seeds": seeds_text(train_seeds),
        "eval_seeds": seeds_text(eval_seeds),
        "test_seeds": seeds_text(TEST_SEEDS),
        "evaluations": evals,
        "best": {"learning_rate": best.learning_rate, "score": best.score(), "why": best_why},
        "tables": {"best": {"file": out.name, "sha256": sha256_hex(best.table.blob())}},
        "provenance": provenance(),
    }
    written.append(write_text(sidecar_path(out), dump_json(sidecar)))
    for e in evals:
        print(f"learning rate {e['learning_rate']:g} held out (seeds {seeds_text(eval_seeds)}): "
              f"{_eval_line(e, len(eval_seeds))}")
    mode = "per-robot tables" if args.per_robot else "one shared table"
    for o in outcomes:
        mark = ("  <- best" + (" (by the held-out score)" if evals else "")) if o is best else ""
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
