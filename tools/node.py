"""`lcn node`: one robot's firmware as its own process, a hardware-in-the-loop node on a CAN bus
or at the end of a serial line.

    lcn node --node-id 3 --controller hrsf-hardcoded --can-interface socketcand --can-option port=29536
    lcn node --node-id 1-8 --controller hrsf-hardcoded --serial-port socket://127.0.0.1:29540

The node announces itself (HEARTBEAT boot), takes its configuration and Q-table from the plant
(`lcn run --host can --nodes external` on the same bus, or `lcn run --host serial --nodes
external` at the other end of the line), then steps its controller once per
SYNC and answers DRIVE, until the plant's NMT stop (or Ctrl-C). `--node-id` takes a list or
range (`1-8`) to run several nodes in one process. It prints one line per node at the end:
steps, SYNCs left unanswered because a reading was lost, malformed frames, restarts, faults.
Malformed frames are logged (the first ones one by one) and dropped. Over a serial line, a cut
(the port closes, the peer goes away) is one line and the node reopens the port every second;
the plant's watchdog stops its robot meanwhile.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import logging
import sys

from hal import wire
from hal.errors import InitError
from simhost.node import NodeGroup
from simhost.scenario import check_range
from tools.canopts import add_can_arguments, open_bus
from tools.options import CAN_OPTIONS, SERIAL_OPTIONS, add_controller, add_quiet, refuse_given
from tools.serialopts import add_serial_arguments, check_baud, open_port_of


def parse_ids(text: str, option: str = "--node-id") -> list[int]:
    """Robot ids from `3`, `1,2,5` or `1-8` (InitError naming `option` if they are not ids)."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise InitError(f"{option} {text!r}: write ids 1..{wire.NODE_MAX} as 3, 1,2,5 or 1-8") from None
        if not 1 <= first <= last <= wire.NODE_MAX:
            raise InitError(f"{option} {text!r}: ids must be 1..{wire.NODE_MAX}, low to high")
        ids.extend(range(first, last + 1))
    if len(set(ids)) != len(ids):
        raise InitError(f"{option} {text!r}: an id is given twice")
    return ids


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--node-id", required=True, metavar="ID",
                   help="this node's id on the bus, 1..127 = robot index + 1 (or a list/range: 1,2 or 1-8)")
    add_controller(p)
    p.add_argument("--stay", action="store_true",
                   help="after the plant's NMT stop, wait for the next run instead of exiting")
    p.add_argument("--timeout", type=float, metavar="S", help="give up after S seconds in all (default: never)")
    add_quiet(p)
    add_can_arguments(p)
    add_serial_arguments(p)


def open_link(args: argparse.Namespace):
    """The CAN bus or (with --serial-port) the serial line the options name."""
    if args.serial_port is None:
        refuse_given(args, SERIAL_OPTIONS, "is a serial-line option: add --serial-port URL")
        return open_bus(args)
    refuse_given(args, CAN_OPTIONS, "is a CAN-bus option; with --serial-port the node talks over that line")
    check_baud(args)
    return open_port_of(args)


def main(args: argparse.Namespace) -> int:
    ids = parse_ids(args.node_id)
    if args.timeout is not None:
        check_range("command line", "--timeout", args.timeout, 0.0, 1e7, ends="(]", unit=" s",
                    what="how long the node waits for the plant in all")
    logging.basicConfig(level=logging.WARNING, format="lcn node: %(message)s", stream=sys.stderr)
    bus = open_link(args)
    try:
        group = NodeGroup(bus, ids, args.controller)
        if not args.quiet:
            print(f"lcn node {args.node_id}: {args.controller} on {bus.name}, waiting for the plant", file=sys.stderr,
                  flush=True)
        while True:
            group.serve(stop_after_s=args.timeout)
            if not args.stay or not all(n.stopped for n in group.nodes.values()):
                break
            for n in group.nodes.values():
                n.reset()  # (clears the stop too; NodeRunner.stopped has no setter)
    finally:
        bus.close()
    for nid, n in sorted(group.nodes.items()):
        how = "stopped by the plant" if n.stopped else "gave up (--timeout)"
        print(f"node {nid}: {n.steps:,} steps, {n.incomplete} SYNC(s) with a reading missing, {n.repeated_syncs} "
              f"repeated SYNC(s), {n.hal.bad_frames} malformed frame(s), {n.boots_line()}, "
              f"{len(n.faults)} fault(s); {how}")
    return 0 if all(n.stopped for n in group.nodes.values()) else 1
