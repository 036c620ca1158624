"""The `lcn` command: one subcommand per module of tools/.

Every error this project raises on purpose (`hal.errors.LcnError` and subclasses) and every
OS error writing a result becomes one line on stderr, "lcn <command>: error: ...", and exit
code 2; a traceback means a bug in lcn itself.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import sys

from hal.errors import LcnError


def build_parser() -> argparse.ArgumentParser:
    from tools import experiment, qtable, replay, run, train

    parser = argparse.ArgumentParser(
        prog="lcn",
        description="lcn-swarm: swarm-robot firmware written once, simulated on a laptop, checked under MicroPython.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    p = sub.add_parser(
        "run",
        help="simulate one trial and write its results",
        description="Simulate one trial of a scenario (default: the paper's, 8 robots, HRSF hard-coded, "
        "10,000 ticks, seed 0) and write scenario.toml, metrics.csv, trace.npz, summary.json and "
        "final.png into the output folder.",
    )
    run.add_arguments(p)
    p.set_defaults(func=run.main)
    p = sub.add_parser(
        "train",
        help="learn a Q-table in the simulator",
        description="Train a learning controller's Q-table over episodes (fresh placement each episode, "
        "table kept), at one or several learning rates; write FILE.qt and training.csv.",
    )
    train.add_arguments(p)
    p.set_defaults(func=train.main)
    p = sub.add_parser(
        "experiment",
        help="run a grid of trials, aggregate, plot, report",
        description="Run an experiment (built-in: paper) over trials in parallel, resumably; write per-row "
        "aggregates, figures and report.md.",
    )
    experiment.add_arguments(p)
    p.set_defaults(func=experiment.main)
    p = sub.add_parser(
        "replay",
        help="replay a --record-io recording under MicroPython",
        description="Replay a recording (lcn run --record-io) under real MicroPython, every step() heap-locked, "
        "and check every actuator call against the recorded one.",
    )
    replay.add_arguments(p)
    p.set_defaults(func=replay.main)
    p = sub.add_parser("qtable", help="inspect Q-table files", description="Inspect Q-table (.qt) files.")
    qtable.add_arguments(p)
    p.set_defaults(func=qtable.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader went away (lcn ... | head): not an error of ours
        sys.stderr.close()
        return 0
    except LcnError as exc:
        print(f"lcn {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"lcn {args.command}: error: {exc.strerror or exc} ({exc.filename or ''})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lcn {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
