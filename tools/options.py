"""The command-line options every `lcn` command shares: their defaults (this module is the one
place they are written), the parser whose usage errors are one line, and the checks that refuse
an option that means nothing for the host, link or controller chosen.

- `Parser`: an `argparse.ArgumentParser` whose usage errors are one line on stderr,
  ``lcn <command>: error: <what>; see `lcn <command> --help```, exit code 2 (the usage block is
  printed only with ``--help``), whose help shows every option's default, and which records
  which options were given on the command line (`given`), so that an option typed with its
  default value is still an option typed;
- the defaults (`DEADLINE_MS`, `CAN_BITRATE`, `SERIAL_BAUD`, ...), read by the options'
  `add_argument` calls and by `lcn run`'s hardware-in-the-loop checks alike, so they cannot drift;
- the shared options: `add_quiet` (one meaning of ``--quiet`` everywhere), `add_controller`
  (the choices are `firmware.CONTROLLERS`), `add_deadline`;
- the refusals: `refuse_given` (an option of another host or link), `refuse_rl_options`
  (``--qtable``, ``--frozen``, ``--greedy`` for a controller that does not learn).

Host code; must not be imported by simhost, firmware or hal. Imports nothing of tools (the
firmware's controller table and simhost.scenario's range check only), so every command module may import it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Iterable, Sequence

from firmware import CONTROLLERS
from hal.errors import InitError
from simhost.scenario import check_range

# -- the defaults: one table ---------------------------------------------------------------

#: --deadline-ms, everywhere: how long after its SYNC a robot's DRIVE may come before the robot
#: (the plant's body, a bridged robot) stops for that tick. The same value in `lcn run --host`
#: and `lcn bridge`; a bridged robot's own deadline (hal.ports.remote.RemoteLoop deadline_ms)
#: is its firmware's: give the bridge the same number.
DEADLINE_MS = 1000.0
#: ... and the most it may be (ten minutes): finite and bounded, as inf or nan would wait for ever or never.
DEADLINE_MS_MAX = 600_000.0
#: lcn run --host: ticks a robot keeps its last command without a new DRIVE.
WATCHDOG_TICKS = 0
#: lcn run --host: seconds to wait for every node to boot and take its configuration.
BOOT_TIMEOUT_S = 10.0
#: lcn run --host: probability that a frame is held back by --fault-delay ticks.
FAULT_DELAY_P = 0.05
#: CAN (python-can): the interface, and the bit rate of a real bus and of the bus-load figures.
CAN_INTERFACE = "virtual"
CAN_BITRATE = 1_000_000
#: lcn can-hub's TCP port, and the port a socketcand client connects to by default.
SOCKETCAND_PORT = 29536
#: Serial (pyserial): the line's bit rate, 8N1, and of the line-load figures.
SERIAL_BAUD = 1_000_000
#: lcn serial-pair's TCP port.
SERIAL_PAIR_PORT = 29540
#: The address a local server (can-hub, serial-pair) listens on.
LOCAL_HOST = "127.0.0.1"
#: lcn can-hub: the most MiB queued for one client.
HUB_BUFFER_MIB = 4.0
#: lcn bridge: seconds of silence before the robot's first frame, and after it has streamed.
BRIDGE_WAIT_S = 10.0
BRIDGE_SILENCE_S = 2.0
#: lcn run --physical (simhost.mixed): the tracker input's UDP port, how long a tick waits for the
#: physical robots' poses (ms; a pose later than this is late, the robot stays where it was seen),
#: and late ticks in a row after which a physical robot is lost (frozen, not waited for).
POSE_UDP_PORT = 29545
POSE_DEADLINE_MS = 50.0
POSE_LOST_AFTER = 3
#: lcn stand-in: seconds without a frame on the bus before it gives up.
STAND_IN_IDLE_S = 30.0
#: lcn run: record metrics and the trace every K ticks.
RECORD_EVERY = 10
#: lcn train: episodes per learning rate, and the first episode's seed (apart from the
#: evaluation seeds 0-9 of the paper's experiments).
TRAIN_EPISODES = 20
TRAIN_SEED = 1000
#: The learners' final test seeds (issue 14): first_seed = 100, trials = 30 in the evaluation
#: experiments (scenarios/experiments/learners-*.toml). No table is trained or chosen on them:
#: lcn train refuses training or evaluation seeds among them, and tools.sidecar refuses a table
#: whose NAME.train.json names any of an experiment's seeds.
TEST_SEEDS = range(100, 130)
#: lcn qtable random: the values' range by default, in Q10 units (1024 = 1.0): about the size
#: of Eq. 2's rewards (-1..1), so a random table's greedy choices are arbitrary, not saturated.
QTABLE_RANDOM_LOW = -1024
QTABLE_RANDOM_HIGH = 1024
#: lcn train: episodes per round (each boots from the round's table on its own seed; the round's
#: table is their merge); 1 is the chain of episodes, each booting from the one before.
EPISODES_PER_ROUND = 1
#: lcn train: evaluate the table on the held-out seeds every K episodes (0: never; NAME.qt is then
#: the last table), and those seeds (apart from the training seeds 1000.. and TEST_SEEDS).
EVAL_EVERY = 0
EVAL_SEEDS = "200-219"
#: lcn experiment: the ticks of the snapshot strips.
SNAPSHOTS = "0,1000,3000,10000"
#: lcn experiment --batch: the most trials one worker steps together (simhost.batch); 1 runs
#: each trial alone. Chosen by measurement (simhost/batch.py's docstring): CPU time per
#: robot-step at 8 robots, the trials alone 1.00, batches of 4 0.79, 16 0.64, 64 0.69.
BATCH_TRIALS = 16
#: lcn sweep: a sweep of more trials than this runs only with --yes (it prints its size first;
#: lcn experiment paper's 60 trials of 10,000 ticks took 34 s on two cores: 10,000 would take 1.5 hours).
SWEEP_ASK_TRIALS = 10_000
#: lcn experiment --scheduler-timeout: seconds to wait for the Dask scheduler to answer, and then
#: for its first worker (tools/cluster.py).
SCHEDULER_TIMEOUT_S = 30.0

#: python -m tools.estimate_table: seeds 0..N-1 and ticks per trial (the paper's set-up).
ESTIMATE_SEEDS = 10
ESTIMATE_TICKS = 10_000
#: python -m tools.coverage_table (same seeds and ticks): trials at once (the machines it was
#: measured on were shared: 2 at most there), and which of its two tables.
COVERAGE_JOBS = 1
COVERAGE_PART = "both"

#: The options of each link, by destination, with their defaults (what `given` falls back to
#: when a namespace was not made by a `Parser`).
CAN_OPTIONS = {"can_interface": CAN_INTERFACE, "can_channel": None, "can_bitrate": CAN_BITRATE, "can_option": []}
SERIAL_OPTIONS = {"serial_port": None, "baud": SERIAL_BAUD}
#: lcn run: the options of the hardware-in-the-loop plant on either link.
HIL_OPTIONS = {"nodes": "local", "deadline_ms": DEADLINE_MS, "watchdog_ticks": WATCHDOG_TICKS,
               "boot_timeout": BOOT_TIMEOUT_S, "fault_drop": 0.0, "fault_delay": 0, "fault_delay_p": FAULT_DELAY_P,
               "fault_duplicate": 0.0, "can_log": None, "realtime": False}
#: lcn run: options of one link only (on top of CAN_OPTIONS and SERIAL_OPTIONS). --can-log is
#: either link's: a serial line's frames are CAN frames too, and candump reads them.
CAN_ONLY = dict(CAN_OPTIONS)
SERIAL_ONLY = {**SERIAL_OPTIONS, "fault_flip": 0.0}
#: lcn run: options that need --physical (mixed swarms), with their defaults.
MIXED_OPTIONS = {"pose_udp": None, "pose_deadline_ms": POSE_DEADLINE_MS, "pose_lost_after": POSE_LOST_AFTER,
                 "stand_in": False, "noise_mm": 0.0, "noise_rad": 0.0, "jitter_ms": 0.0}
#: Options that only a learning controller can use.
RL_OPTIONS = {"qtable": None, "frozen": False, "greedy": False}

LEARNERS = tuple(sorted(name for name, cls in CONTROLLERS.items() if hasattr(cls, "RL_ACTIONS")))


def learns(controller: str) -> bool:
    return hasattr(CONTROLLERS[controller], "RL_ACTIONS")


# -- the parser ------------------------------------------------------------------------------


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, with every option's default appended from the option itself (never
    typed twice in a help text), unless the help already says what it defaults to."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (not action.option_strings or "default" in text or default is None or default is False
                or default == [] or default is argparse.SUPPRESS):
            return text
        count = isinstance(default, int) and not isinstance(default, bool) and "port" not in action.dest
        shown = f"{default:,}" if count else f"{default:g}" if isinstance(default, float) else str(default)  # a port is a name
        return f"{text} (default {shown.replace('%', '%%')})"


class Parser(argparse.ArgumentParser):
    """A usage error is one line, ``<prog>: error: <what>; see `<prog> --help```, exit 2."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs.setdefault("allow_abbrev", False)  # `given` reads option names as typed
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}; see `{self.prog} --help`\n")

    def parse_known_args(self, args: Sequence[str] | None = None, namespace=None):  # type: ignore[override]
        argv = list(sys.argv[1:] if args is None else args)
        ns, rest = super().parse_known_args(argv, namespace)
        typed = set(getattr(ns, "_given", ()))
        for token in argv:
            if token == "--":
                break
            action = self._option_string_actions.get(token.split("=", 1)[0]) if token.startswith("-") else None
            if action is not None:
                typed.add(action.dest)
        ns._given = frozenset(typed)
        if not hasattr(ns, "_parser"):  # the innermost subcommand's parser: it names the errors
            ns._parser = self
        return ns, rest

    def parse_args(self, args: Sequence[str] | None = None, namespace=None):  # type: ignore[override]
        ns, rest = self.parse_known_args(args, namespace)
        if rest:  # said by the subcommand they were given to: `lcn run: error: ...`
            getattr(ns, "_parser", self).error(f"unrecognized arguments: {' '.join(rest)}")
        return ns


def given(args: argparse.Namespace, dest: str, default=None) -> bool:
    """Whether option `dest` was given on the command line (for a namespace not made by a
    Parser: whether it differs from `default`)."""
    typed = getattr(args, "_given", None)
    if typed is not None:
        return dest in typed
    return getattr(args, dest, default) != default


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def refuse_given(args: argparse.Namespace, options: dict, why: str) -> None:
    """InitError `"<--option> <why>"` for the first of `options` (destination -> default) given on
    the command line."""
    for dest, default in options.items():
        if hasattr(args, dest) and given(args, dest, default):
            raise InitError(f"{_flag(dest)} {why}")


def refuse_rl_options(args: argparse.Namespace, controller: str, options: Iterable[str] = RL_OPTIONS) -> None:
    """Refuse --qtable, --frozen, --greedy (those of `options` the command has) for a
    controller that does not learn."""
    if learns(controller):
        return
    for dest in options:
        if hasattr(args, dest) and given(args, dest, RL_OPTIONS.get(dest)):
            raise InitError(f"{_flag(dest)} is for the learning controllers ({', '.join(LEARNERS)}); "
                            f"{controller} does not learn: drop {_flag(dest)} or pick a learning controller")


def pick_link(args: argparse.Namespace, subject: str, missing: str) -> str:
    """"serial" or "can": the one link the options name, exactly one of --serial-port and
    --can-interface, an option of the other link refused. `subject` says who is on it ("the robot
    is", "the bodies are"); `missing` is the error when neither link is given."""
    can = given(args, "can_interface", CAN_OPTIONS["can_interface"])
    if args.serial_port and can:
        raise InitError("give either --serial-port or --can-interface, not both: one link")
    if not args.serial_port and not can:
        raise InitError(missing)
    if args.serial_port:
        refuse_given(args, CAN_OPTIONS, f"is a CAN option; {subject} on --serial-port")
        return "serial"
    refuse_given(args, SERIAL_OPTIONS, f"is a serial-line option; {subject} on --can-interface")
    return "can"


# -- shared options --------------------------------------------------------------------------

QUIET_HELP = "no progress bar or status lines on stderr; errors, warnings and the results are still printed"


def add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)


def add_controller(p: argparse.ArgumentParser, required: bool = True, learners_only: bool = False,
                   help: str = "the firmware to run") -> None:
    names = LEARNERS if learners_only else tuple(sorted(CONTROLLERS))
    p.add_argument("--controller", required=required, choices=names, metavar="NAME",
                   help=f"{help}: {', '.join(names)}")


def parse_seeds(text: str, option: str, most: int = 10_000) -> list[int]:
    """Seeds written as ``A-B`` (both included) or ``A,B,C-D``: distinct, 0..2**31-1, at most
    `most` of them, in the order written; or one line saying what `option` takes."""
    usage = f"{option} takes seeds as A-B or A,B,C-D (integers >= 0, each once), got {text!r}"
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise InitError(usage)
        lo, hi = int(a), int(b) if sep else int(a)
        if hi < lo or hi >= 2**31 or len(out) + hi - lo + 1 > most:
            raise InitError(usage if hi < lo or hi >= 2**31 else f"{option}: more than {most:,} seeds in {text!r}")
        out.extend(range(lo, hi + 1))
    if len(set(out)) != len(out):
        raise InitError(usage)
    return out


def seeds_text(seeds: Iterable[int]) -> str:
    """``200-219`` or ``1,5,7-9``: the shortest form parse_seeds reads back."""
    seeds = list(seeds)
    parts, k = [], 0
    while k < len(seeds):
        j = k
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        parts.append(str(seeds[k]) if j == k else f"{seeds[k]}-{seeds[j]}")
        k = j + 1
    return ",".join(parts)


def check_disjoint_seeds(named: dict[str, Sequence[int]]) -> None:
    """Seed sets that must not share a seed (training, evaluation, test): one line naming the
    first pair that does and a seed they share."""
    items = list(named.items())
    for i, (a, sa) in enumerate(items):
        for b, sb in items[i + 1:]:
            common = sorted(set(sa) & set(sb))
            if common:
                raise InitError(f"{a} ({seeds_text(sa)}) and {b} ({seeds_text(sb)}) share seed {common[0]}"
                                f"{f' and {len(common) - 1} more' if len(common) > 1 else ''}: a table must "
                                "never be judged on the seeds it learned or was chosen on; pick seeds apart")


def check_deadline(args: argparse.Namespace, what: str = "how long a tick waits for the DRIVEs") -> None:
    """--deadline-ms in the units typed: more than 0, at most DEADLINE_MS_MAX (one range everywhere)."""
    check_range("command line", "--deadline-ms", args.deadline_ms, 0.0, DEADLINE_MS_MAX, ends="(]", unit=" ms", what=what)


def add_deadline(p) -> None:
    p.add_argument("--deadline-ms", type=float, default=DEADLINE_MS, metavar="MS",
                   help="how long after its SYNC a robot's DRIVE may come before the robot stops for that tick")
