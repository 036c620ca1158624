"""`lcn qtable show FILE`: print a Q-table file: shape, values as decimals, greedy action per state,
and how it was made: the sidecar NAME.train.json that `lcn train` writes beside it
(tools.train_files; JSON only), or a line saying there is none.
`lcn qtable zero|random --controller X --out F.qt`: the ablation tables of an evaluation.

An ablation table has the controller's own shape (len(RL_STATES) x len(RL_ACTIONS)) and name, so
the controller boots from it exactly as from a trained one. `zero`: every value 0 (every greedy
choice a tie, broken at random by the firmware). `random`: value k (row-major, state by state) is
low + (the SHA-256 of "lcn-qtable-random:<seed>:<k>" as a big-endian integer) mod (high - low + 1):
a formula, not a library's generator, so the bytes depend on the seed, the range and the shape
only, never on a Python or numpy version (the tests pin one table's SHA-256).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

from firmware import CONTROLLERS
from simhost.qtfile import QTableError, QTableFile, decode_blob, format_table, read_qt_bytes, sha256_hex, write_qt
from tools.options import QTABLE_RANDOM_HIGH, QTABLE_RANDOM_LOW
from tools.train_files import format_sidecar, read_sidecar, sidecar_path

INT16 = (-32768, 32767)


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="qtable_command", metavar="ACTION")
    sub.required = True
    show = sub.add_parser("show", help="print a .qt file", description="Print a Q-table file: its controller, "
                          "shape, every value as a decimal (1.0 = 1024), the greedy action of each state, and the "
                          "training sidecar NAME.train.json beside it (how lcn train made it) when there is one.")
    show.add_argument("file", metavar="FILE", help="a .qt file (from lcn train or a robot's store)")
    zero = sub.add_parser("zero", help="write an all-zero table (an ablation)",
                          description="Write an all-zero Q-table of a learning controller's shape (an ablation: "
                          "every greedy choice a tie, broken at random by the robot).")
    rnd = sub.add_parser("random", help="write a seeded random table (an ablation)",
                         description="Write a Q-table of a learning controller's shape with seeded random values "
                         "in [--low, --high] (Q10: 1024 = 1.0); the same seed and range give the same bytes.")
    for q in (zero, rnd):
        q.add_argument("--controller", required=True, choices=list(CONTROLLERS), metavar="NAME",
                       help="a learning controller (its table's shape and name): " + ", ".join(
                           n for n, c in CONTROLLERS.items() if hasattr(c, "RL_ACTIONS")))
        q.add_argument("--out", required=True, metavar="FILE.qt", help="the table to write (folders are made)")
    rnd.add_argument("--seed", type=int, required=True, metavar="S", help="the values' seed (any integer >= 0)")
    rnd.add_argument("--low", type=int, default=QTABLE_RANDOM_LOW, metavar="L", help="smallest value (Q10)")
    rnd.add_argument("--high", type=int, default=QTABLE_RANDOM_HIGH, metavar="H", help="largest value (Q10)")


def learner_shape(controller: str) -> tuple[int, int]:
    """(states, actions) of a learning controller, or one line naming the learners."""
    learners = sorted(n for n, c in CONTROLLERS.items() if hasattr(c, "RL_ACTIONS"))
    cls = CONTROLLERS.get(controller)
    if cls is None or not hasattr(cls, "RL_ACTIONS"):
        what = "does not learn (it has no Q-table)" if cls is not None else "is not a controller"
        raise QTableError(f"--controller {controller!r} {what}; a table needs a learning controller: "
                          f"{', '.join(learners)}")
    return len(cls.RL_STATES), len(cls.RL_ACTIONS)


def zero_table(controller: str) -> QTableFile:
    states, actions = learner_shape(controller)
    return QTableFile(controller, states, actions, (0,) * (states * actions))


def random_values(seed: int, n: int, low: int, high: int) -> tuple[int, ...]:
    """n values in [low, high] from `seed` by the formula of the module's docstring."""
    span = high - low + 1
    return tuple(low + int.from_bytes(hashlib.sha256(f"lcn-qtable-random:{seed}:{k}".encode("ascii")).digest(),
                                      "big") % span for k in range(n))


def random_table(controller: str, seed: int, low: int = QTABLE_RANDOM_LOW,
                 high: int = QTABLE_RANDOM_HIGH) -> QTableFile:
    states, actions = learner_shape(controller)
    if seed < 0:
        raise QTableError(f"--seed must be >= 0, got {seed}")
    if not INT16[0] <= low <= high <= INT16[1]:
        raise QTableError(f"--low {low} and --high {high} must satisfy {INT16[0]} <= low <= high <= {INT16[1]} "
                          "(int16 values, 1024 = 1.0)")
    return QTableFile(controller, states, actions, random_values(seed, states * actions, low, high))


def main(args: argparse.Namespace) -> int:
    if args.qtable_command == "show":
        return _show(Path(args.file))
    if args.qtable_command == "zero":
        t = zero_table(args.controller)
        how = "all zero"
    else:
        t = random_table(args.controller, args.seed, args.low, args.high)
        how = f"random, seed {args.seed}, values {args.low}..{args.high}"
    path = write_qt(args.out, t)
    print(f"wrote {path} ({t.controller}: {t.states} x {t.actions}, {how})")
    return 0


def _show(path: Path) -> int:
    data = read_qt_bytes(path)
    t = decode_blob(data, str(path))
    cls = CONTROLLERS.get(t.controller)
    print(format_table(t, getattr(cls, "RL_STATES", ()), getattr(cls, "RL_ACTIONS", ())))
    side = sidecar_path(path)
    if side.is_file():
        print(f"training record {side}:")
        print("\n".join(format_sidecar(read_sidecar(side), sha256_hex(data))))
    else:
        print(f"no training record: {side.name} is not beside it (a table from a robot's store, or trained before "
              "lcn train wrote one)")
    return 0
