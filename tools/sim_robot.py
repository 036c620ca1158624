"""`lcn sim-robot`: simulated robot bodies for `lcn bridge`, so a bridge can be tried without hardware.

    lcn serial-pair --port 29540 &
    lcn sim-robot --ticks 500 --serial-port socket://127.0.0.1:29540 &
    lcn bridge --controller hrsf-hardcoded --robot-id 1 --ticks 500 --serial-port socket://127.0.0.1:29540

    lcn can-hub &
    lcn sim-robot --ticks 500 --robot-id 1-8 --can-interface socketcand &
    lcn bridge --controller hrsf-hardcoded --robot-ids 1-8 --ticks 500 --can-interface socketcand

    lcn sim-robot --ticks 500 --robot-id 1-8 --mute 3:200-239 --serial-port socket://127.0.0.1:29540 &
    lcn bridge --controller hrsf-hardcoded --robot-ids 1-8 --ticks 500 --serial-port socket://127.0.0.1:29540

The scenario's world (`--scenario`, `--controller`, `--robots`, `--seed`, `--qtable`, as for `lcn
run`) with the robots of `--robot-id` (default 1) as bodies: each runs hal.ports.remote.RemoteLoop,
the loop a physical robot runs (simhost.sim_robot), and streams its readings to its brain, an `lcn
bridge` at the other end of the line. The other robots run their firmware here, as `lcn run` does.
Over serial the bodies share one line (one `--serial-port URL`: a radio dongle, RS-485; every frame
carries its node id) or have one each (`--serial-port URL` once per id, in order); on a CAN bus
(`--can-interface`, `--can-channel`, ... as for `lcn run --host can`) they share it. Each body sends
its own SYNC (0x080 + its id), so one `lcn bridge --robot-ids` or one bridge per robot may drive
them. `--mute ID:FROM-TO` silences body ID over those ticks (a robot dropping out: it sends and
hears nothing, its watchdog stops it, the world goes on; it rejoins after TO).
The world holds at tick 0 until every brain has answered once (`--hold-ms`, `--hold-timeout`;
`--hold-ms 0` streams from the start, for a `lcn bridge --dry-run`), then steps once every body has
its DRIVE or `--deadline-ms` passed (a body without one stops: its watchdog).

It prints a start line and, at the end, one line per body and one line with the run's
`trace_sha256`: with no DRIVE missed, the same as `lcn run` writes into summary.json for the
same scenario and seed (the bridged robot is the in-process robot, bit for bit).

Exit codes: 0 after the run; 1 when a body missed DRIVEs (the run is not the in-process one; a
muted body misses its muted ticks);
2 when it cannot start or no brain answered within `--hold-timeout` (one line).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import sys
import time

from hal.errors import InitError
from simhost.scenario import Scenario, check_range, load_scenario
from simhost.serial_link import open_port
from simhost.bridge import id_list
from simhost.sim_robot import SimBodies, TransportLink, serial_link
from tools.canopts import add_can_arguments, open_bus
from tools.node import parse_ids
from tools.progress import ProgressBar
from tools.options import (SERIAL_BAUD, add_controller, add_deadline, add_quiet, check_deadline, pick_link,
                           refuse_rl_options)
from tools.run import boot_table, with_table
from tools.serialopts import check_baud


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's)")
    add_controller(p, required=False,
                   help="the firmware of the robots that run here (default: the scenario's); give the bridges the same")
    p.add_argument("--qtable", metavar="FILE.qt", help="learning controllers: the table every robot boots from")
    p.add_argument("--robots", type=int, metavar="N", help="robots in the swarm (default: the scenario's, 8)")
    p.add_argument("--seed", type=int, metavar="S", help="trial seed (default: the scenario's, 0)")
    p.add_argument("--ticks", type=int, metavar="N", help="ticks to run (default: the scenario's, 10,000)")
    p.add_argument("--robot-id", default="1", metavar="IDS",
                   help="the robots that are bodies for a bridge: 1, 1,3 or 1-8 (default 1); the others run here")
    add_deadline(p)  # a tick waits that long for every DRIVE before a body stops on its watchdog
    p.add_argument("--hold-timeout", type=float, default=60.0, metavar="S",
                   help="give up when the brains have not all answered S seconds after the start")
    p.add_argument("--hold-ms", type=int, default=250, metavar="MS",
                   help="until every brain has answered, send tick 0 again every MS; 0: no hold, "
                        "stream from the start (for lcn bridge --dry-run, which never answers)")
    add_quiet(p)
    g = p.add_argument_group("serial line (pyserial)")
    p.add_argument("--mute", action="append", default=[], metavar="ID:FROM-TO",
                   help="body ID sends and hears nothing from tick FROM to TO (a robot dropping out; repeatable)")
    g.add_argument("--serial-port", action="append", metavar="URL",
                   help="the bodies' line (socket://127.0.0.1:29540 from lcn serial-pair, a pty, /dev/ttyUSB0): "
                        "once for all of --robot-id (one shared line), or once per id, in order")
    g.add_argument("--baud", type=int, default=SERIAL_BAUD, metavar="B", help="8N1; also the line-load figures' rate")
    add_can_arguments(p)


def parse_mute(text: str, ids: list[int]) -> tuple[int, int, int]:
    """`3:200-239` as (robot index, first tick, last tick) (InitError in one line)."""
    who, _, span = text.partition(":")
    lo, _, hi = span.partition("-")
    try:
        k, first, last = int(who), int(lo), int(hi or lo)
    except ValueError:
        raise InitError(f"--mute {text!r}: write ID:FROM-TO, e.g. 3:200-239 (body 3 silent from tick 200 to 239)") \
            from None
    if k not in ids:
        raise InitError(f"--mute {text!r}: robot {k} is not a body here (--robot-id {','.join(map(str, ids))})")
    if not 1 <= first <= last:
        raise InitError(f"--mute {text!r}: ticks FROM <= TO, from 1 (tick 0 is the hold, before every brain answered)")
    return k - 1, first, last


def resolve(args: argparse.Namespace) -> tuple[Scenario, list[int]]:
    """The scenario and the bodies' robot indexes (0-based) the options describe (InitError in one line)."""
    ids = parse_ids(args.robot_id, "--robot-id")
    if pick_link(args, "the bodies are", "give the bodies' link: --serial-port URL (e.g. socket://127.0.0.1:29540 from "
                 "lcn serial-pair) or --can-interface NAME (e.g. socketcand with lcn can-hub)") == "serial":
        if len(args.serial_port) not in (1, len(ids)):
            raise InitError(f"{len(args.serial_port)} --serial-port(s) for {len(ids)} robot id(s) (--robot-id "
                            f"{args.robot_id}): give one line for all of them, or one --serial-port per id")
        check_baud(args)
    args.mutes = [parse_mute(m, ids) for m in args.mute]
    if args.ticks is not None and args.ticks < 1:
        raise InitError(f"--ticks must be at least 1, got {args.ticks}")
    check_deadline(args)
    if not 0 <= args.hold_ms <= 60_000:
        raise InitError(f"--hold-ms must be 0..60000 (0: no hold), got {args.hold_ms}")
    check_range("command line", "--hold-timeout", args.hold_timeout, 0.0, 3600.0, ends="(]", unit=" s",
                what="how long to wait for the brains")
    sc = load_scenario(args.scenario).with_overrides(controller=args.controller, robots=args.robots, seed=args.seed,
                                                     ticks=args.ticks)
    refuse_rl_options(args, sc.controller)
    if ids[-1] > sc.robots:
        raise InitError(f"--robot-id {args.robot_id}: the swarm has {sc.robots} robot(s) (--robots N); ids 1..{sc.robots}")
    return sc, [k - 1 for k in ids]


def _ids(indexes: list[int]) -> str:
    return id_list([k + 1 for k in indexes])


def main(args: argparse.Namespace) -> int:
    sc, remote = resolve(args)
    table_path = args.qtable or (str(sc.qtable_path) if sc.qtable else None)
    stores = boot_table(sc, table_path)
    sc = with_table(sc, table_path, stores)
    links = []
    try:
        shared = not args.serial_port or len(args.serial_port) == 1 < len(remote)
        if args.serial_port:
            for url in args.serial_port:
                links.append(serial_link(open_port(url, args.baud)))
            where = ", ".join(args.serial_port)
        else:
            bus = open_bus(args)
            links.append(TransportLink(bus))
            where = bus.name
        bodies = SimBodies(sc, links, shared=shared, remote=remote, stores=stores,
                           deadline_ms=max(1, round(args.deadline_ms)), hold_ms=args.hold_ms,
                           hold_timeout_s=args.hold_timeout, mute=args.mutes)
    except BaseException:
        for link in links:
            (getattr(link, "stream", None) or link.transport).close()
        raise
    others = f"robot(s) {_ids(bodies.local)} run here" if bodies.local else "none runs here"
    brains = f"--robot-id {remote[0] + 1}" if len(remote) == 1 else \
        f"--robot-ids {_ids(remote).replace('..', '-').replace(' ', '')}" if shared else \
        f"--robot-id K for each K of {_ids(remote)}"
    hold = "holding at tick 0 until their brains answer" if args.hold_ms else "streaming from tick 0 (no hold)"
    if not args.quiet:
        print(f"lcn sim-robot: {sc.robots} robots of {sc.controller}, seed {sc.seed}, {sc.ticks:,} ticks; bodies: "
              f"robot(s) {_ids(remote)} on {where}; {others}; {hold} (lcn bridge --controller {sc.controller} "
              f"{brains} and this link)", flush=True)
    bar = ProgressBar(sc.ticks, "sim-robot", unit="ticks", enabled=None if not args.quiet else False)
    t0 = time.monotonic()
    try:
        result = bodies.run(record_every=max(1, sc.ticks // 100), progress=lambda done, total: bar.update(done))
    finally:
        bar.close()
        bodies.close()
    wall = time.monotonic() - t0
    s = bodies.body_summary()
    for r in s["per_robot"]:
        muted = f" ({r['muted']:,} of them muted)" if r["muted"] else ""
        print(f"robot {r['robot']}: {r['answered']:,} DRIVE(s) in time, {r['missed']:,} missed (watchdog stop){muted}, "
              f"{r['late']:,} late, {r['bad_readings']:,} reading(s) not sent, {r['refused']:,} frame(s) refused")
    for fault in result.faults:
        print(fault.line(), file=sys.stderr)
    f = result.summary()["final"]
    same = ("the in-process run's (lcn run, same scenario and seed)" if s["missed"] == 0 else
            f"NOT the in-process run's: {s['missed']:,} DRIVE(s) missed")
    print(f"lcn sim-robot: {sc.robots} robots x {sc.ticks:,} ticks in {wall:.1f} s ({s['hold_rounds']} hold round(s) "
          f"at tick 0); final: {f['clusters']} cluster(s), LCN ratio {f['lcn_ratio']:.3f}; trace_sha256 "
          f"{result.trace_sha256}: {same}", flush=True)
    return 0 if s["missed"] == 0 else 1
