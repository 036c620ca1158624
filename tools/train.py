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

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from simhost.scenario import Scenario, ScenarioError, load_scenario
from simhost.qtfile import write_qt
from simhost.training import TRAINING_COLUMNS, TrainingOutcome, train_rates, training_csv_path
from tools.options import TRAIN_EPISODES, TRAIN_SEED, add_controller, add_quiet
from tools.progress import ProgressBar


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
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_overrides(controller=args.controller, ticks=args.ticks, seed=args.seed)
    if args.episodes < 1:
        raise ScenarioError(f"--episodes must be >= 1, got {args.episodes}")
    out = Path(args.out) if args.out else Path("runs") / f"train-{sc.controller}" / f"{sc.controller}.qt"
    if out.suffix != ".qt":
        raise ScenarioError(f"--out must name a .qt file, got {str(out)!r}")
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

    outcomes: list[TrainingOutcome] = train_rates(sc, args.episodes, rates, shared=not args.per_robot,
                                                  on_tick=bar.update, on_episode=episode_done)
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
          f"{sc.seed + args.episodes - 1}; best learning rate {best.learning_rate:g}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
