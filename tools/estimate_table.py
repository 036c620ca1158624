"""The cluster estimate's table: hard-coded controllers with the arena tracker and without it
(params tracker = 0: firmware.cluster_estimate, messages only), at radio loss 0, 0.1 and 0.3.

    python -m tools.estimate_table                 # the paper's set-up, seeds 0-9, 10,000 ticks
    python -m tools.estimate_table --seeds 3 --ticks 2000

Per row: trials ended as one cluster with every overlap <= 2%, the time to a stable cluster, and
for the tracker-free rows how the estimate compares with the tracker's cluster_size() on the same
tick (every robot, every tick): how often it differs (over- and undercounts), and how long each
spell of a wrong estimate lasts (its lag), by the diameter in hops of the robot's cluster when the
spell began. A row's seeds are stepped together (`simhost.batch`: every trial its own run, bit
for bit). Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from simhost.batch import BatchSimulation
from simhost.metrics import GOOD_OVERLAP
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tools.options import ESTIMATE_SEEDS, ESTIMATE_TICKS

CONTROLLERS = ("hrsf-hardcoded", "lrsf-hardcoded")
LOSSES = (0.0, 0.1, 0.3)


def cluster_diameter(frame, k: int, n: int) -> int:
    """Diameter in hops of robot k's cluster (the graph of centre distance < 2 r_c)."""
    i, j, _ = frame.pairs
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    d = shortest_path(g, directed=False, unweighted=True)
    members = np.isfinite(d[k])
    sub = d[np.ix_(members, members)]
    return int(sub.max())


def estimate_errors(scs: list[Scenario]) -> list[dict]:
    """Step the trials `scs` (seeds of one row) together tick by tick (`simhost.batch`); compare
    every robot's estimate with the tracker's value, trial by trial."""
    sims = [Simulation(sc) for sc in scs]
    batch = BatchSimulation(sims)
    out = []
    for sim in sims:
        n = sim.scenario.robots
        out.append({"over": 0, "under": 0, "total": 0, "spells": [], "start": [-1] * n, "diam": [0] * n})
    for _ in range(scs[0].ticks):
        frames = batch.sense()
        batch.think()
        for sim, acc, frame in zip(sims, out, frames):
            n = sim.scenario.robots
            t = sim.tick
            wrong_start = acc["start"]
            wrong_diam = acc["diam"]
            spells: list[tuple[int, int]] = acc["spells"]  # (diameter in hops, ticks wrong)
            for k in range(n):
                est = sim.controllers[k].est.n
                true = frame.cluster_size[k]
                acc["total"] += 1
                if est != true:
                    if est > true:
                        acc["over"] += 1
                    else:
                        acc["under"] += 1
                    if wrong_start[k] < 0:
                        wrong_start[k] = t
                        wrong_diam[k] = cluster_diameter(frame, k, n)
                elif wrong_start[k] >= 0:
                    spells.append((wrong_diam[k], t - wrong_start[k]))
                    wrong_start[k] = -1
        batch.act(frames)
    return [{k: acc[k] for k in ("over", "under", "total", "spells")} for acc in out]


def outcomes(scs: list[Scenario]) -> list[tuple[bool, int | None]]:
    """Each trial's (one cluster with every overlap <= 2%, time to a stable cluster), the trials
    run together (`simhost.batch`: each its own run, bit for bit)."""
    out = []
    for r in BatchSimulation([Simulation(sc) for sc in scs]).run(record_every=10):
        if isinstance(r, Exception):
            raise r
        s = r.summary()
        out.append((s["final"]["clusters"] == 1 and s["final"]["max_overlap"] <= GOOD_OVERLAP,
                    s["time_to_stable_cluster"]))
    return out


def table(seeds: int, ticks: int) -> list[str]:
    lines = ["| controller | cluster size from | radio loss | one cluster, overlaps <= 2% | stable | "
             "time to stable (mean) | estimate wrong (over / under), robot-ticks | wrong spells: mean, max ticks "
             "| mean spell by diameter (hops: ticks) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for ctrl in CONTROLLERS:
        rows = [(1, 0.0)] + [(0, loss) for loss in LOSSES]
        for tracker, loss in rows:
            base = Scenario(controller=ctrl, ticks=ticks, radio_loss=loss,
                            params=() if tracker else (("tracker", 0),))
            good = 0
            times: list[int] = []
            over = under = total = 0
            spells: list[tuple[int, int]] = []
            scs = [replace(base, seed=seed) for seed in range(seeds)]
            for g, t in outcomes(scs):
                good += g
                if t is not None:
                    times.append(t)
            if not tracker:
                for e in estimate_errors(scs):
                    over += e["over"]
                    under += e["under"]
                    total += e["total"]
                    spells += e["spells"]
            mean = f"{sum(times) / len(times):,.0f}" if times else "-"
            if tracker:
                err = lag = bydiam = "-"
            else:
                err = f"{100 * (over + under) / total:.2f}% ({100 * over / total:.2f}% / {100 * under / total:.2f}%)"
                lens = [s for _, s in spells]
                lag = f"{sum(lens) / len(lens):.1f}, {max(lens)}" if lens else "-"
                diam: dict[int, list[int]] = {}
                for dm, s in spells:
                    diam.setdefault(dm, []).append(s)
                bydiam = ", ".join(f"{dm}: {sum(v) / len(v):.1f}" for dm, v in sorted(diam.items()))
            src = "tracker" if tracker else "messages"
            lines.append(f"| {ctrl} | {src} | {loss:g} | {good}/{seeds} | {len(times)}/{seeds} | {mean} | "
                         f"{err} | {lag} | {bydiam} |")
            print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.estimate_table", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=ESTIMATE_SEEDS, help="seeds 0..N-1 (default %(default)s)")
    p.add_argument("--ticks", type=int, default=ESTIMATE_TICKS, help="ticks per trial (default %(default)s)")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.ticks < 1:
        print("estimate_table: error: --seeds and --ticks must be at least 1", file=sys.stderr)
        return 2
    print("\n".join(table(args.seeds, args.ticks)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
