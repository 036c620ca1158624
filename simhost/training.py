"""Training Q-tables in the simulator: episodes with fresh placements, the table carried over.

Episode e runs the scenario with seed `seed + e` (a fresh random placement and fresh rand()
streams), its robots booting from the table the previous episode ended with; the first episode
boots from the default (zero) table. Two modes:

- shared (the default for training): every robot of an episode updates one table, so eight
  robots gather eight times the experience; the episode's table is that table;
- per-robot: each robot keeps its own table from episode to episode, as firmware would; the
  result is the table of the robot with the best mean reward in the last episode.

Episodes at one learning rate depend on each other (each boots from the table the previous one
ended with) and run one after the other; the learning rates do not, so `train_rates` steps
episode e of every rate together (`simhost.batch.BatchSimulation`): each rate's episodes, tables
and rows are exactly those `train` gives it alone.

The reported reward is Eq. 2 measured by the host: for every robot at every recorded tick,
n/TR + U_n/(TR pi r_c^2) - 1 with its cluster's exact union, averaged over robots and ticks. It
does not depend on when each robot happened to decide.

Must not import tools.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from firmware import CONTROLLERS
from hal.errors import InitError
from simhost.batch import BatchSimulation
from simhost.metrics import cluster_union, time_to_one_cluster, union_area_per_disc
from simhost.qtfile import QTableFile, encode_blob
from simhost.scenario import Scenario
from simhost.sim import RunResult, Simulation
from simhost.spatial import close_pairs, components

TRAINING_COLUMNS = ("learning_rate", "episode", "seed", "mean_reward", "ticks_to_one_cluster", "final_lcn_ratio")


def training_csv_path(table: Path) -> Path:
    """Where a table's training log goes: beside it, named after it (tables/hrsf-rl/hrsf-rl.qt ->
    tables/hrsf-rl/hrsf-rl.training.csv), so two tables trained into one folder keep their own."""
    return table.with_name(f"{table.stem}.training.csv")


@dataclass
class TrainingOutcome:
    learning_rate: float
    table: QTableFile
    rows: list[tuple] = field(default_factory=list)  # TRAINING_COLUMNS

    def score(self) -> float:
        """Mean reward over the last quarter of the episodes (at least one): how well it learned."""
        tail = self.rows[-max(1, len(self.rows) // 4):]
        return float(np.mean([r[3] for r in tail]))


def robot_rewards(result: RunResult) -> np.ndarray:
    """[T, N] Eq. 2 reward of every robot at every recorded tick, from the exact unions."""
    sc = result.scenario
    r = float(sc.coverage_radius_mm)
    n = sc.robots
    best = n * math.pi * r * r
    out = np.zeros(result.x.shape, dtype=np.float64)
    for t in range(result.x.shape[0]):
        xy = np.stack([result.x[t], result.y[t]], axis=1)
        i, j, d = close_pairs(xy, 2.0 * r)
        labels = components(n, i, j)
        union = cluster_union(labels, union_area_per_disc(xy, r, i, j, d))
        sizes = np.bincount(labels)
        out[t] = sizes[labels] / n + union[labels] / best - 1.0
    return out


def train(
    scenario: Scenario,
    episodes: int,
    learning_rate: float,
    shared: bool = True,
    record_every: int = 10,
    on_tick: Callable[[int], None] | None = None,
    on_episode: Callable[[tuple], None] | None = None,
) -> TrainingOutcome:
    """Train `scenario.controller` for `episodes` episodes at one learning rate."""
    return train_rates(scenario, episodes, [learning_rate], shared, record_every, on_tick, on_episode)[0]


def train_rates(
    scenario: Scenario,
    episodes: int,
    learning_rates: list[float],
    shared: bool = True,
    record_every: int = 10,
    on_tick: Callable[[int], None] | None = None,
    on_episode: Callable[[tuple], None] | None = None,
) -> list[TrainingOutcome]:
    """`train` at each learning rate, episode e of every rate stepped together; one outcome per
    rate, in order. `on_tick(ticks)`: ticks done so far over all rates; `on_episode(row)` after
    each rate's episode."""
    if episodes < 1:
        raise InitError(f"episodes must be >= 1, got {episodes}")
    bases = [scenario.with_overrides(learning_rate=lr, frozen=False, greedy=False) for lr in learning_rates]
    k = len(bases)
    stores: list[bytes | list[bytes] | None] = [None] * k
    rows: list[list[tuple]] = [[] for _ in bases]
    tables: list[QTableFile | None] = [None] * k
    done = 0
    for e in range(episodes):
        sims = []
        for base, store in zip(bases, stores):
            sc = base.with_overrides(seed=base.seed + e)
            sim = Simulation(sc, stores=store, shared_table=shared)
            if not sim.learners():
                learners = ", ".join(sorted(n for n, c in CONTROLLERS.items() if hasattr(c, "RL_ACTIONS")))
                raise InitError(f"controller {sc.controller!r} does not learn: train one of {learners}")
            sims.append(sim)
        if k == 1:
            results = [sims[0].run(record_every=record_every,
                                   progress=None if on_tick is None else (lambda t, total, d=done: on_tick(d + t)))]
        else:
            def progress(trial: int, t: int, total: int, d: int = done) -> None:
                if on_tick is not None and trial == 0:
                    on_tick(d + k * t)

            results = BatchSimulation(sims).run(record_every=record_every, progress=progress)
        for m, (sim, result) in enumerate(zip(sims, results)):
            if isinstance(result, Exception):
                raise result
            row, stores[m], tables[m] = _episode_done(sim, result, learning_rates[m], e, shared)
            rows[m].append(row)
            if on_episode is not None:
                on_episode(row)
        done += k * sims[0].scenario.ticks
    return [TrainingOutcome(lr, t, r) for lr, t, r in zip(learning_rates, tables, rows)]  # type: ignore[arg-type]


def _episode_done(sim: Simulation, result: RunResult, learning_rate: float, e: int,
                  shared: bool) -> tuple[tuple, bytes | list[bytes], QTableFile]:
    """One episode's training row, the stores the next episode boots from, and its table."""
    sc = sim.scenario
    learners = sim.learners()
    rewards = robot_rewards(result)
    q0 = learners[0].q
    name = sc.controller
    stores: bytes | list[bytes]
    if shared:
        table = QTableFile(name, q0.states, q0.actions, tuple(q0.values))
        stores = table.blob()
    else:
        stores = [encode_blob(name, lr.q.states, lr.q.actions, lr.q.values) for lr in learners]
        best = int(np.argmax(rewards.mean(axis=0)))
        q = learners[best].q
        table = QTableFile(name, q.states, q.actions, tuple(q.values))
    row = (learning_rate, e, sc.seed, float(rewards.mean()),
           time_to_one_cluster(result.column("tick"), result.column("clusters")),
           float(result.metrics[-1][-1]))
    return row, stores, table
