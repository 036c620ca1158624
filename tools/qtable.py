"""`lcn qtable show FILE`: print a Q-table file: shape, values as decimals, greedy action per state,
and how it was made: the sidecar NAME.train.json that `lcn train` writes beside it
(tools.train_files; JSON only), or a line saying there is none.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware import CONTROLLERS
from simhost.qtfile import format_table, read_qt_bytes, decode_blob, sha256_hex
from tools.train_files import format_sidecar, read_sidecar, sidecar_path


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="qtable_command", metavar="ACTION")
    sub.required = True
    show = sub.add_parser("show", help="print a .qt file", description="Print a Q-table file: its controller, "
                          "shape, every value as a decimal (1.0 = 1024), the greedy action of each state, and the "
                          "training sidecar NAME.train.json beside it (how lcn train made it) when there is one.")
    show.add_argument("file", metavar="FILE", help="a .qt file (from lcn train or a robot's store)")


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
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
