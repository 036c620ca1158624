"""`lcn bridge`: drive physical robots from the laptop; the firmware is the brain, the robots the bodies.

    lcn bridge --controller hrsf-hardcoded --robot-id 1 --serial-port /dev/ttyUSB0 --baud 115200
    lcn bridge --controller hrsf-rl --qtable tables/hrsf-rl/hrsf-rl.qt --robot-id 3 \\
        --can-interface socketcan --can-channel can0
    lcn bridge --controller hrsf-hardcoded --robot-ids 1-8 --can-interface socketcan --can-channel can0
    lcn bridge --controller lrsf-hardcoded --robot-ids 2-4,7 --serial-port /dev/ttyUSB0 --baud 1000000
    lcn bridge --controller lrsf-hardcoded --robot-id 1 --serial-port socket://192.168.4.1:23 --dry-run

`--robot-ids` drives several robots over one CAN bus or one serial line (a radio dongle, RS-485
multi-drop) from one process: each robot's body sends its frames and its own SYNC(t) with its node
id (simhost.bridge says why), each robot keeps its watchdog and deadline, and one that drops out
is stopped by its own watchdog while the others go on (a line on stderr when it drops out and
when it is back); the summary gives every robot's line after the run's.

The robot runs hal.ports.remote.RemoteLoop (or anything that streams FLOOR, POSE, TRACK,
NEIGHBORS and SYNC(t) and obeys DRIVE); the bridge runs the controller behind
simhost.bridge.Bridge, configured here from the scenario (`--scenario`, `--robots`: the swarm's
size TR and the arena the controller is tuned for), `--seed` and `--qtable`, and answers every
complete tick with DRIVE(t). It prints a progress line while it runs (stderr, on a terminal)
and one summary line at the end: ticks answered, response times, late / incomplete / repeated /
skipped ticks, malformed frames, link errors. `--dry-run` prints every tick's decoded readings
and the command it would send, and sends nothing (its summary counts ticks stepped, none
answered). `--radio`: the body has a radio (a Board with has_radio) and carries the
controller's messages, so a talking controller (`[params] tracker = 0`) may run; without it such a
controller refuses at boot. Without a robot, `lcn sim-robot` (tools/sim_robot.py) is one: simulated bodies at the
other end of `lcn serial-pair` or on `lcn can-hub`.

Exit codes: 0 after `--ticks` answers or Ctrl-C; 1 when the robot fell silent (`--wait` before
its first frame, `--silence` after; several robots: the whole line) or the line was cut: the summary, then one line on stderr;
2 when it could not start (bad options, a port or bus that does not open, a refused table).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import logging
import sys

from hal import wire
from hal.errors import InitError
from simhost.bridge import Bridge, TickView, id_list
from simhost.scenario import Scenario, check_range, load_scenario
from simhost.transport import FrameTransport
from tools.canopts import add_can_arguments, open_bus
from tools.node import parse_ids
from tools.progress import ProgressBar
from tools.options import (BRIDGE_SILENCE_S, BRIDGE_WAIT_S, add_controller, add_deadline, add_quiet, check_deadline,
                           pick_link, refuse_rl_options)
from tools.run import boot_table
from tools.serialopts import add_serial_arguments, check_baud, open_port_of


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_controller(p)
    who = p.add_mutually_exclusive_group()  # one of them: robot_ids() says so in one line
    who.add_argument("--robot-id", type=int, metavar="ID",
                     help="the robot's id on the wire, 1..127 (robot index + 1): the node id its body sends as")
    who.add_argument("--robot-ids", metavar="IDS",
                     help="several robots on this one line: 1-8, 1,3,5 or 2-4,7 (each its node id)")
    p.add_argument("--qtable", metavar="FILE.qt", help="learning controllers: the table the robot boots from")
    d = Scenario()  # the paper's set-up: what an option left out takes when the scenario does not say
    p.add_argument("--seed", type=int, metavar="S",
                   help=f"trial seed of the robot's rand() stream (default: the scenario's; {d.seed})")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML the controller is configured from (default: the paper's)")
    p.add_argument("--robots", type=int, metavar="N", help=f"robots in the swarm, TR (default: the scenario's; {d.robots})")
    p.add_argument("--ticks", type=int, metavar="N", help="stop after answering N ticks (several robots: each has N ticks answered or "
                        "skipped, or dropped out; default: run until Ctrl-C)")
    add_deadline(p)  # an answer later than that counts as late: give the robot's own deadline_ms
    p.add_argument("--wait", type=float, default=BRIDGE_WAIT_S, metavar="S",
                   help="give up when nothing comes from the robot for S seconds at the start")
    p.add_argument("--silence", type=float, default=BRIDGE_SILENCE_S, metavar="S",
                   help="give up when the robot falls silent for S seconds once it has streamed (several "
                        "robots: one silent that long drops out, the others go on; the run ends when all are)")
    p.add_argument("--dry-run", action="store_true",
                   help="print every tick's decoded readings and the DRIVE it would send; send nothing")
    p.add_argument("--radio", action="store_true",
                   help="the robot's body has a radio and carries the controller's messages (MSG_TX to it, "
                        "MSG_FROM + MSG_RX from it); without, a controller that talks refuses at boot")
    add_quiet(p)
    add_serial_arguments(p)
    add_can_arguments(p)


def robot_ids(args: argparse.Namespace) -> list[int]:
    """The ids of `--robot-id` or `--robot-ids`, low to high (InitError in one line)."""
    if args.robot_ids is not None:
        return sorted(parse_ids(args.robot_ids, "--robot-ids"))
    if args.robot_id is None:
        raise InitError("give the robot's node id (--robot-id 3) or several robots' on this one line (--robot-ids 1-8)")
    if not 1 <= args.robot_id <= wire.NODE_MAX:
        raise InitError(f"--robot-id {args.robot_id}: ids are 1..{wire.NODE_MAX} (robot index + 1)")
    return [args.robot_id]


def resolve(args: argparse.Namespace) -> Scenario:
    """The scenario the options describe, every option checked (InitError in one line)."""
    args.ids = robot_ids(args)
    if pick_link(args, "the robot is", "give the robot's link: --serial-port URL (e.g. /dev/ttyUSB0) or "
                 "--can-interface NAME --can-channel CH") == "serial":
        check_baud(args)
    if args.ticks is not None and args.ticks < 1:
        raise InitError(f"--ticks must be at least 1, got {args.ticks}")
    # Finite and bounded (an hour), not just positive: inf or nan would wait for ever or never.
    check_deadline(args, "when an answer counts as late")
    for name, unit, hi in (("wait", " s", 3600.0), ("silence", " s", 3600.0)):
        check_range("command line", "--" + name.replace("_", "-"), getattr(args, name), 0.0, hi, ends="(]", unit=unit,
                    what="how long to wait")
    sc = load_scenario(args.scenario).with_overrides(controller=args.controller, robots=args.robots, seed=args.seed)
    refuse_rl_options(args, sc.controller)
    if args.ids[-1] > sc.robots:
        given = f"--robot-id {args.robot_id}" if args.robot_ids is None else f"--robot-ids {args.robot_ids}"
        raise InitError(f"{given}: the swarm has {sc.robots} robot(s) (--robots N); ids 1..{sc.robots}")
    return sc


def open_link(args: argparse.Namespace) -> FrameTransport:
    if args.serial_port:
        return open_port_of(args, reopen_s=None)  # a cut line ends the run (one line), it is not retried
    return open_bus(args)


def main(args: argparse.Namespace) -> int:
    sc = resolve(args)
    store = boot_table(sc, args.qtable) or b""  # a table the firmware would refuse: an error here
    logging.basicConfig(level=logging.WARNING, format="lcn bridge: %(message)s", stream=sys.stderr)
    transport = open_link(args)
    ids = args.ids
    who = f"robot {ids[0]}" if len(ids) == 1 else f"robots {id_list(ids)}"
    tty = sys.stderr.isatty() and not args.quiet and not args.dry_run
    bar = ProgressBar((args.ticks or 1) * len(ids), who, unit="ticks", enabled=tty and bool(args.ticks))
    status_every = [0]

    def on_tick(view: TickView) -> None:
        if args.dry_run:
            print(view.line() if len(ids) == 1 else f"robot {view.robot}: {view.line()}", flush=True)
            return
        st = bridge.stats
        if bar.enabled:
            bar.postfix = f"{st.late} late, {st.incomplete} incomplete, {st.malformed} malformed"
            bar.update(sum(min(args.ticks, r.answered + r.skipped) for r in st.robots))
        elif tty and st.answered >= status_every[0]:
            status_every[0] = st.answered + 30 * len(ids)
            sys.stderr.write(f"\r{who}: tick {view.tick}, {st.answered:,} answered, {st.late} late, "
                             f"{st.incomplete} incomplete")
            sys.stderr.flush()

    try:
        bridge = Bridge(transport, sc, ids, store, deadline_s=args.deadline_ms / 1000.0,
                        dry_run=args.dry_run, on_tick=on_tick, radio=args.radio)
        if not args.quiet:
            mode = "dry run, sending nothing" if args.dry_run else "answering DRIVE"
            frames = "the robot's frames" if len(ids) == 1 else "the robots' frames"
            print(f"lcn bridge: {sc.controller} for {who} on {transport.name} ({mode}); waiting for {frames}",
                  flush=True)
        try:
            stats = bridge.run(args.ticks, wait_s=args.wait, silence_s=args.silence)
        except KeyboardInterrupt:
            stats = bridge.stats
            stats.end = "interrupted"
    finally:
        transport.close()
    if bar.enabled:
        bar.close()
    elif tty and stats.answered:
        sys.stderr.write("\n")
    how = {"ticks": f"--ticks {args.ticks} reached", "interrupted": "stopped by Ctrl-C",
           "silent": "the robot fell silent" if len(ids) == 1 else "the robots fell silent",
           "cut": "the line was cut"}.get(stats.end, stats.end)
    print(f"lcn bridge: {who} ({sc.controller}) on {transport.name}: {stats.line()}; {how}", flush=True)
    if len(ids) > 1:
        for r in stats.robots:
            print(f"lcn bridge: {r.line()}", flush=True)
    for fault in bridge.faults:
        print(f"lcn bridge: {fault}", file=sys.stderr)
    if not stats.ok:
        print(f"lcn bridge: {stats.message}", file=sys.stderr)
        return 1
    return 0
