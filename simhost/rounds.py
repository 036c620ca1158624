"""Training in rounds of episodes over many seeds, and held-out evaluation of frozen greedy tables.

A round is R episodes (R = `episodes_per_round`, part of the configuration, never derived from
the number of workers). Every episode of a round boots from the round's table (round 0: the
controller's own default table), runs on its own seed with its own epsilon and learning rate
(the schedules' values at its episode index, simhost.schedule), and every robot of it updates one
shared table. The round's new table is a deterministic merge of the episodes' end tables,
`merge_tables`: start + the mean of the episodes' deltas, per value, rounded half away from zero
in integers and saturated to int16. Integer sums do not depend on order, and each episode's
result does not depend on which worker ran it or which episodes it was stepped with
(`simhost.batch`), so the table is the same whatever --jobs. With R = 1 a round is one episode
that boots from the previous one's table: the chains of `simhost.training`, value for value
(the merge of one table is that table).

`run_episodes` runs some episodes of a round; `evaluate` runs a frozen, greedy table on held-out
seeds and measures, per seed, at the trial's last recorded tick:
- one_cluster: 1 if the swarm is one cluster;
- union_over_bound: the largest cluster's union of discs over the best possible, N pi r_c^2
  (the experiments' `union_largest / bound`);
- max_overlap: the largest lens fraction of any pair;
- time_to_stable: the first recorded tick from which the swarm stays one cluster to the end
  (simhost.metrics.time_to_stable_cluster); a trial that does not end as one cluster counts as
  its length (the ticks), so the mean is always defined and never flatters;
- reward: Eq. 2 of every robot at every recorded tick, averaged (simhost.training.robot_rewards).
`summarize` averages them over the seeds, in seed order; `held_out_score` orders evaluations:
more trials ending as one cluster first, then a larger union / bound, then a shorter time to a
stable cluster (the earlier evaluation wins a tie); with "speed" (BEST_BY) the union counts only
up to SPEED_UNION, so among tables that cover enough the faster one wins (a 0.2% larger union is
noise at 20 seeds, a 40% shorter time to a stable cluster is not).

Must not import tools.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from hal.errors import InitError
from simhost.batch import BatchSimulation
from simhost.metrics import METRIC_COLUMNS, time_to_one_cluster, time_to_stable_cluster
from simhost.qtfile import QTableFile
from simhost.scenario import Scenario
from simhost.sim import RunResult, Simulation
from simhost.training import robot_rewards

INT16_MIN, INT16_MAX = -32768, 32767
#: An evaluation's metrics, in the order the curve CSV and the sidecar write them.
EVAL_METRICS = ("one_cluster", "union_over_bound", "max_overlap", "time_to_stable", "reward")

#: progress(k, tick, total) for the k-th trial of a call (as simhost.batch's).
Progress = Callable[[int, int, int], None]


@dataclass(frozen=True)
class EpisodeSpec:
    """One training episode: its index over the whole run, its seed, epsilon and learning rate."""

    index: int
    seed: int
    epsilon: float
    learning_rate: float


@dataclass(frozen=True)
class EpisodeResult:
    """An episode's training row (simhost.training.TRAINING_COLUMNS), the table it booted from
    and the table it ended with (int16 values)."""

    row: tuple
    start: tuple[int, ...]
    end: tuple[int, ...]


def merge_tables(start: tuple[int, ...], ends: list[tuple[int, ...]]) -> tuple[int, ...]:
    """start + mean(end - start) per value, the mean rounded half away from zero, saturated."""
    if not ends:
        raise InitError("merge_tables: no episode to merge")
    r = len(ends)
    out = []
    for k, s in enumerate(start):
        d = sum(e[k] for e in ends) - r * s
        m = (2 * abs(d) + r) // (2 * r)
        v = s + (m if d >= 0 else -m)
        out.append(INT16_MIN if v < INT16_MIN else INT16_MAX if v > INT16_MAX else v)
    return tuple(out)


def _run(sims: list[Simulation], record_every: int, progress: Progress | None) -> list[RunResult]:
    if len(sims) == 1:
        one = None if progress is None else (lambda t, total: progress(0, t, total))
        results: list = [sims[0].run(record_every=record_every, progress=one)]
    else:
        results = BatchSimulation(sims).run(record_every=record_every, progress=progress)
    for r in results:
        if isinstance(r, Exception):
            raise r
    return results


def _blob(controller: str, states: int, actions: int, values: tuple[int, ...] | None) -> bytes | None:
    return None if values is None else QTableFile(controller, states, actions, values).blob()


def table_shape(sc: Scenario) -> tuple[int, int]:
    """(states, actions) of the scenario's learning controller, or one line if it does not learn."""
    from firmware import CONTROLLERS

    cls: Any = CONTROLLERS[sc.controller]
    if not hasattr(cls, "RL_ACTIONS"):
        raise InitError(f"controller {sc.controller!r} does not learn: pick one that declares RL_ACTIONS")
    return len(cls.RL_STATES), len(cls.RL_ACTIONS)


def run_episodes(base: Scenario, start: tuple[int, ...] | None, specs: list[EpisodeSpec], record_every: int = 10,
                 progress: Progress | None = None) -> list[EpisodeResult]:
    """The episodes `specs` of one round, each booting from `start` (None: the controller's
    default table), stepped together; one result per spec, in order."""
    sims = []
    for spec in specs:
        sc = base.with_overrides(seed=spec.seed, epsilon=spec.epsilon, learning_rate=spec.learning_rate,
                                 frozen=False, greedy=False)
        if start is None:
            sim = Simulation(sc, shared_table=True)
        else:
            states, actions = table_shape(sc)
            sim = Simulation(sc, stores=_blob(sc.controller, states, actions, start), shared_table=True)
        sims.append(sim)
    starts = [tuple(s.learners()[0].q.values) for s in sims]
    results = _run(sims, record_every, progress)
    out = []
    for spec, sim, first, result in zip(specs, sims, starts, results):
        rewards = robot_rewards(result)
        row = (spec.learning_rate, spec.index, spec.seed, float(rewards.mean()),
               time_to_one_cluster(result.column("tick"), result.column("clusters")),
               float(result.metrics[-1][-1]))
        out.append(EpisodeResult(row, first, tuple(sim.learners()[0].q.values)))
    return out


def evaluate(base: Scenario, table: tuple[int, ...], seeds: list[int], record_every: int = 10,
             progress: Progress | None = None) -> list[dict[str, float]]:
    """`table` frozen and greedy on every robot, one trial per seed (stepped together); per seed
    its EVAL_METRICS (see the module docstring), in the order of `seeds`."""
    states, actions = table_shape(base)
    blob = _blob(base.controller, states, actions, table)
    sims = [Simulation(base.with_overrides(seed=s, frozen=True, greedy=True), stores=blob) for s in seeds]
    results = _run(sims, record_every, progress)
    return [trial_metrics(r) for r in results]


def trial_metrics(result: RunResult) -> dict[str, float]:
    sc = result.scenario
    last = dict(zip(METRIC_COLUMNS, result.metrics[-1]))
    bound = sc.robots * np.pi * float(sc.coverage_radius_mm) ** 2
    stable = time_to_stable_cluster(result.column("tick"), result.column("clusters"))
    return {
        "one_cluster": 1.0 if last["clusters"] == 1 else 0.0,
        "union_over_bound": float(last["union_largest"]) / bound,
        "max_overlap": float(last["max_overlap"]),
        "time_to_stable": float(sc.ticks if stable is None else stable),
        "reward": float(robot_rewards(result).mean()),
    }


def summarize(trials: list[dict[str, float]]) -> dict[str, float]:
    """The mean of each metric over the seeds (summed in seed order)."""
    return {k: float(sum(t[k] for t in trials) / len(trials)) for k in EVAL_METRICS}


#: The union / bound a table needs under the "speed" score (issue 14's target for the learners):
#: above it, more union counts for nothing and the faster table wins.
SPEED_UNION = 0.97

#: How the best evaluation is chosen (lcn train --best-by): name -> what it says in the sidecar.
BEST_BY: dict[str, str] = {
    "coverage": "the highest held-out score: most trials ending as one cluster, then the largest union / bound, "
                "then the shortest time to a stable cluster (the earliest on a tie)",
    "speed": "the highest held-out score: most trials ending as one cluster, then union / bound up to "
             f"{SPEED_UNION:.0%} (more counts for nothing), then the shortest time to a stable cluster (the earliest "
             "on a tie)",
}


def held_out_score(summary: dict[str, float], by: str = "coverage") -> tuple[float, float, float]:
    """What the best table maximizes (BEST_BY): (one cluster, union / bound, - time to stable),
    the union capped at SPEED_UNION when `by` is "speed"."""
    union = summary["union_over_bound"]
    if by == "speed":
        union = min(union, SPEED_UNION)
    return (summary["one_cluster"], union, -summary["time_to_stable"])


def best_evaluation(summaries: list[dict[str, float]], by: str = "coverage") -> int:
    """The index of the evaluation with the highest held_out_score; the earliest on a tie."""
    best = 0
    for k in range(1, len(summaries)):
        if held_out_score(summaries[k], by) > held_out_score(summaries[best], by):
            best = k
    return best
