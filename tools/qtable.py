"""`lcn qtable show FILE`: print a Q-table file: shape, values as decimals, greedy action per state.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse

from firmware import CONTROLLERS
from simhost.qtfile import format_table, read_qt


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="qtable_command", metavar="ACTION")
    sub.required = True
    show = sub.add_parser("show", help="print a .qt file", description="Print a Q-table file: its controller, "
                          "shape, every value as a decimal (1.0 = 1024) and the greedy action of each state.")
    show.add_argument("file", metavar="FILE", help="a .qt file (from lcn train or a robot's store)")


def main(args: argparse.Namespace) -> int:
    t = read_qt(args.file)
    cls = CONTROLLERS.get(t.controller)
    print(format_table(t, getattr(cls, "RL_STATES", ()), getattr(cls, "RL_ACTIONS", ())))
    return 0
