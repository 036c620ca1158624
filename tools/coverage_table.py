"""The learners without the arena tracker: how close the coverage estimate comes to the tracker's
exact union, and what the learners reach with the tracker and without it (params tracker = 0:
firmware.cluster_estimate for n, firmware.coverage_estimate for the coverage, messages only).

    python -m tools.coverage_table --jobs 2               # seeds 0-9, 10,000 ticks (about 8 min)
    python -m tools.coverage_table --seeds 2 --ticks 2000 --part errors

Both parts boot every robot from the committed table (tables/<c>/<c>.qt).
- errors: frozen greedy, tracker = 0, radio loss 0, 0.1 and 0.3; every robot, every tick, the
  estimate against the tracker's cluster_coverage() on the same tick (Q10, 1024 = TR pi r_c^2):
  mean absolute error and bias (estimate - exact), also for the local estimate
  (firmware.reward.estimate_coverage_q10 with the same n) and for robots whose n is right.
- outcome: with the tracker and without it, frozen greedy and learning online: trials ended as
  one cluster, as one with every overlap <= 2%, time to one cluster, final LCN ratio and overlap.
Each worker steps its share of a row's seeds together (`simhost.batch`: every trial its own run,
bit for bit). Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

from firmware.reward import estimate_coverage_q10
from simhost.batch import BatchSimulation
from simhost.metrics import GOOD_OVERLAP
from simhost.qtfile import read_qt_bytes
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tools.options import COVERAGE_JOBS, COVERAGE_PART, ESTIMATE_SEEDS, ESTIMATE_TICKS

CONTROLLERS = ("hrsf-rl", "lrsf-rl")
LOSSES = (0.0, 0.1, 0.3)
TABLES = Path(__file__).resolve().parent.parent / "tables"


def table_blob(ctrl: str) -> bytes:
    return read_qt_bytes(TABLES / ctrl / f"{ctrl}.qt")


def _chunks(seeds: int, jobs: int) -> list[tuple[int, ...]]:
    """Seeds 0..seeds-1 dealt out to at most `jobs` workers (each chunk's trials run together)."""
    return [c for c in (tuple(range(seeds))[w::jobs] for w in range(max(1, jobs))) if c]


def coverage_errors(job: tuple[str, float, tuple[int, ...], int]) -> dict:
    """The trials of job (controller, loss, seeds, ticks), frozen greedy, tracker = 0, stepped
    together tick by tick (`simhost.batch`): sums of the message and local estimates' errors
    against the tracker's value."""
    ctrl, loss, seeds, ticks = job
    scs = [Scenario(controller=ctrl, ticks=ticks, seed=seed, radio_loss=loss, frozen=True, greedy=True,
                    params=(("tracker", 0),)) for seed in seeds]
    blob = table_blob(ctrl)
    sims = [Simulation(sc, stores=blob) for sc in scs]
    batch = BatchSimulation(sims)
    acc = {"total": 0, "abs": 0, "bias": 0, "local_abs": 0, "local_bias": 0, "n_ok": 0, "ok_abs": 0, "ok_bias": 0}
    for _ in range(ticks):
        frames = batch.sense()
        batch.think()
        for sim, frame in zip(sims, frames):
            n = sim.scenario.robots
            for k in range(n):
                c = sim.controllers[k]
                est = c.est
                exact = frame.coverage(k)
                e = est.payload.coverage_q10(est.cur, est.prev) - exact
                ov = c.overlap
                local = estimate_coverage_q10(est.n, ov.dist, ov.n, ov.r_c, n) - exact
                acc["total"] += 1
                acc["abs"] += abs(e)
                acc["bias"] += e
                acc["local_abs"] += abs(local)
                acc["local_bias"] += local
                if est.n == frame.cluster_size[k]:
                    acc["n_ok"] += 1
                    acc["ok_abs"] += abs(e)
                    acc["ok_bias"] += e
        batch.act(frames)
    return acc


def outcome(job: tuple[str, int, bool, tuple[int, ...], int]) -> list[dict]:
    """The trials of job (controller, tracker, online, seeds, ticks), run together
    (`simhost.batch`): each one's summary's finals."""
    ctrl, tracker, online, seeds, ticks = job
    blob = table_blob(ctrl)
    sims = [Simulation(Scenario(controller=ctrl, ticks=ticks, seed=seed, frozen=not online, greedy=not online,
                                params=() if tracker else (("tracker", 0),)), stores=blob) for seed in seeds]
    out = []
    for r in BatchSimulation(sims).run(record_every=10):
        if isinstance(r, Exception):
            raise r
        s = r.summary()
        f = s["final"]
        out.append({"one": f["clusters"] == 1, "good": f["clusters"] == 1 and f["max_overlap"] <= GOOD_OVERLAP,
                    "t_one": s["time_to_one_cluster"], "lcn": f["lcn_ratio"], "overlap": f["max_overlap"]})
    return out


def error_table(seeds: int, ticks: int, pool, jobs: int) -> list[str]:
    lines = ["| controller | radio loss | robot-ticks | messages: mean abs error, bias (Q10) | "
             "local estimate: mean abs error, bias | messages where n is right (share of robot-ticks): mae, bias |",
             "|---|---|---|---|---|---|"]
    for ctrl in CONTROLLERS:
        for loss in LOSSES:
            parts = pool.map(coverage_errors, [(ctrl, loss, c, ticks) for c in _chunks(seeds, jobs)])
            a = {k: sum(p[k] for p in parts) for k in parts[0]}
            t = a["total"]
            ok = a["n_ok"]
            lines.append(f"| {ctrl} | {loss:g} | {t:,} | {a['abs'] / t:.1f}, {a['bias'] / t:+.1f} | "
                         f"{a['local_abs'] / t:.1f}, {a['local_bias'] / t:+.1f} | "
                         f"({100 * ok / t:.1f}%) {a['ok_abs'] / max(ok, 1):.1f}, {a['ok_bias'] / max(ok, 1):+.1f} |")
            print(lines[-1], file=sys.stderr, flush=True)
    return lines


def outcome_table(seeds: int, ticks: int, pool, jobs: int) -> list[str]:
    lines = ["| controller | table | n and coverage from | one cluster | one cluster, overlaps <= 2% | "
             "time to one cluster (mean) | final LCN ratio (mean) | final max overlap (mean) |",
             "|---|---|---|---|---|---|---|---|"]
    for ctrl in CONTROLLERS:
        for online in (False, True):
            for tracker in (1, 0):
                res = [r for part in pool.map(outcome, [(ctrl, tracker, online, c, ticks) for c in _chunks(seeds, jobs)])
                       for r in part]
                t = [r["t_one"] for r in res if r["t_one"] is not None]
                mean = f"{sum(t) / len(t):,.0f}" if t else "-"
                lines.append(f"| {ctrl} | {'learning online' if online else 'frozen greedy'} | "
                             f"{'tracker' if tracker else 'messages'} | {sum(r['one'] for r in res)}/{seeds} | "
                             f"{sum(r['good'] for r in res)}/{seeds} | {mean} | "
                             f"{sum(r['lcn'] for r in res) / seeds:.3f} | {sum(r['overlap'] for r in res) / seeds:.3f} |")
                print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.coverage_table", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=ESTIMATE_SEEDS, help="seeds 0..N-1 (default %(default)s)")
    p.add_argument("--ticks", type=int, default=ESTIMATE_TICKS, help="ticks per trial (default %(default)s)")
    p.add_argument("--jobs", type=int, default=COVERAGE_JOBS, help="trials at once (default %(default)s)")
    p.add_argument("--part", choices=("errors", "outcome", "both"), default=COVERAGE_PART,
                   help="which table (default %(default)s)")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.ticks < 1 or args.jobs < 1:
        print("coverage_table: error: --seeds, --ticks and --jobs must be at least 1", file=sys.stderr)
        return 2
    with Pool(args.jobs) as pool:
        if args.part in ("errors", "both"):
            print("\n".join(error_table(args.seeds, args.ticks, pool, args.jobs)), flush=True)
        if args.part in ("outcome", "both"):
            print("\n".join(outcome_table(args.seeds, args.ticks, pool, args.jobs)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
