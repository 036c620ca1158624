"""The `lcn` command: one subcommand per module of tools/.

A usage error (an unknown option, a missing or malformed value) is one line on stderr too,
"lcn <command>: error: ...; see `lcn <command> --help`", exit code 2: every parser is a
`tools.options.Parser`, which also shows each option's default in `--help`.

Every error this project raises on purpose (`hal.errors.LcnError` and subclasses) and every
OS error writing a result becomes one line on stderr, "lcn <command>: error: ...", and exit
code 2 (bad input, a missing device, a lost link), or the error's own `exit_code` (3: a run whose
physics broke an invariant, simhost.invariants); a traceback means a bug in lcn itself.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hal.errors import LcnError
from tools.options import Parser


#: The subcommands: name, module in tools/ (with add_arguments and main), help, description.
COMMANDS = (
    ("run", "run", "simulate one trial and write its results",
     "Simulate one trial of a scenario (default: the paper's, 8 robots, HRSF hard-coded, 10,000 ticks, seed 0) "
     "and write scenario.toml, metrics.csv, trace.npz, summary.json and final.png into the output folder."),
    ("train", "train", "learn a Q-table in the simulator",
     "Train a learning controller's Q-table over episodes (fresh placement each episode), in rounds of episodes on "
     "their own seeds, with epsilon and learning-rate schedules and held-out evaluation of the frozen greedy table "
     "(the best is kept), resumably; or compare several learning rates (--jobs N or --scheduler ADDRESS|local:N: "
     "the same files); write NAME.qt, NAME-last.qt, NAME.training.csv, NAME.curve.csv/.png and NAME.train.json "
     "beside it (default: runs/train-<controller>/<controller>.qt)."),
    ("experiment", "experiment", "run a grid of trials, aggregate, plot, report",
     "Run an experiment (built-in: paper) over trials in parallel, resumably; write per-row aggregates, figures "
     "and report.md."),
    ("sweep", "sweep", "run a parameter grid (ranges x seeds), summarise, plot per parameter",
     "Run a sweep (a TOML file: a base scenario and, in [sweep], lists or ranges of parameters) over seeds on the "
     "experiment's runner, resumably; write sweep.csv, sweep.md and a figure per swept parameter."),
    ("replay", "replay", "replay a --record-io recording under MicroPython",
     "Replay a recording (lcn run --record-io) under real MicroPython, every step() heap-locked, and check every "
     "actuator call against the recorded one."),
    ("qtable", "qtable", "inspect Q-table files", "Inspect Q-table (.qt) files."),
    ("bench", "bench", "measure simulation speed",
     "Measure the closed loop's ticks/s and robot-steps/s at 8, 64, 512 and 4,096 robots (HRSF hard-coded, arena "
     "scaled to the paper's density), split into sensors, firmware, physics and metrics, against a bare pymunk loop; "
     "peak memory; a table, and --json."),
    ("node", "node", "run one robot's firmware as a CAN or serial node (hardware in the loop)",
     "Run one robot's firmware (or a few) as a node on a CAN bus or a serial line (--serial-port): it takes its "
     "configuration and Q-table from the plant (lcn run --host can|serial --nodes external), steps on every SYNC and "
     "answers DRIVE until the plant stops it."),
    ("can-hub", "can_hub", "serve a socketcand CAN hub on 127.0.0.1",
     "Serve a socketcand-protocol CAN hub: every frame a client sends reaches every other client on the same "
     "channel. Nodes in other processes join with python-can (interface=socketcand, host, port, channel=can0)."),
    ("export", "export", "write a flashing-ready bundle of one controller (MicroPython or C)",
     "Export one controller for a robot: --target micropython writes its hal/ and firmware/ modules compiled by "
     "mpy-cross, the Q-table blob, a main.py board port and a manifest; --target c writes const-array headers "
     "(Q-table, lookup tables, parameters) and the CAN codec from hal/lcn.dbc. Both print a size report against "
     "target boards."),
    ("serial-pair", "serial_pair", "serve a null-modem serial line on 127.0.0.1 (two socket:// ends)",
     "Serve a null-modem cable for pyserial's socket:// URLs: every byte one end sends reaches the other. Run the "
     "plant (lcn run --host serial --nodes external) and the nodes (lcn node --serial-port) at its two ends."),
    ("bridge", "bridge", "drive physical robots from the laptop (the firmware is the brain, the robot the body)",
     "Run one robot's firmware (--robot-id) or several robots' (--robot-ids 1-8, one line for all) on this laptop "
     "against robots that stream FLOOR, POSE, TRACK, NEIGHBORS and their SYNC "
     "over a serial line or a CAN bus (hal/ports/remote.py is what they run) and obey the DRIVE answers; --dry-run "
     "prints the decoded readings and the commands it would send, and sends nothing."),
    ("stand-in", "stand_in", "stand-in bodies for the physical robots of a mixed run (lcn run --physical)",
     "Stand in for the physical robots of a mixed run (lcn run --host can --physical 3,5): listen on the plant's CAN "
     "bus for their DRIVE frames, move each robot with a seeded model (optional pose noise and jitter) and send its "
     "pose to the plant's tracker input (UDP lines of tick, id, x, y, heading), as a camera tracker would."),
    ("sim-robot", "sim_robot", "simulated robot bodies for lcn bridge (try a bridge without hardware)",
     "Run a scenario's world with some robots (--robot-id, default 1) as bodies that stream their readings over a "
     "serial line (--serial-port, e.g. lcn serial-pair's socket:// URL) or a CAN bus (--can-interface, e.g. "
     "socketcand with lcn can-hub) to their brains, lcn bridge processes, and obey their DRIVE answers; the other "
     "robots run here. Prints each body's counts and the run's trace_sha256, the in-process run's when no DRIVE "
     "was missed."),
)


class _Version(argparse.Action):
    """`lcn --version`: the versions, then exit 0 (before any subcommand is required)."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from tools.provenance import version_lines

        try:
            print("\n".join(version_lines()), flush=True)
        except BrokenPipeError:  # lcn --version | head -1
            sys.stderr.close()
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="lcn",
        description="lcn-swarm: swarm-robot firmware written once, simulated on a laptop, checked under MicroPython.",
    )
    parser.add_argument("--version", action=_Version,
                        help="print lcn's version, its git commit and the versions of the libraries its numbers depend on")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, module, help_text, description in COMMANDS:
        mod = importlib.import_module(f"tools.{module}")
        p = sub.add_parser(name, help=help_text, description=description)
        mod.add_arguments(p)
        p.set_defaults(func=mod.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a usage error, already said in one line (2)
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader went away (lcn ... | head): not an error of ours
        sys.stderr.close()
        return 0
    except LcnError as exc:
        print(f"lcn {args.command}: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))
    except OSError as exc:
        print(f"lcn {args.command}: error: {exc.strerror or exc} ({exc.filename or ''})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lcn {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
