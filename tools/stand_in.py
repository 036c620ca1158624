"""`lcn stand-in`: stand-in bodies for the physical robots of a mixed run, so it can be tried without hardware.

    lcn can-hub &
    lcn node --node-id 1-8 --controller hrsf-hardcoded --can-interface socketcand &
    lcn stand-in --physical 3,5 --can-interface socketcand &
    lcn run --host can --nodes external --can-interface socketcand --physical 3,5 --pose-deadline-ms 500

(External nodes: the plant steps nodes of its own process without waiting, which a hub's round
trip does not allow.)

The scenario (`--scenario`, `--robots`, `--seed`, as for `lcn run`) gives the robots' start poses;
the robots of `--physical` are moved by simhost.stand_in: on the plant's CAN bus (`--can-interface`,
... as for `lcn run --host can`) each is a body running hal.ports.remote.FollowLoop (a real robot's
program) whose motors are the seeded model of simhost.mixed.StandIn: each DRIVE frame of theirs
moves that robot, and its new pose goes to the plant's tracker input (`--pose-udp HOST:PORT`,
lcn run's) as one UDP line ``tick id x y heading``. `--noise-mm`, `--noise-rad` (the reported pose's
standard deviation) and `--jitter-ms` (each report delayed by up to that) model a camera tracker;
none of them (the default) gives the trace of `lcn run --stand-in` in process.

Prints one line at the start and one at the end (DRIVEs taken, poses sent, why it ended, the
bodies' watchdog stops and late DRIVEs). Exit
codes: 0 after the plant stopped it; 1 when no frame came for `--idle-timeout` seconds; 2 when it cannot
start (one line).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse

from simhost.mixed import parse_ids
from simhost.scenario import load_scenario
from simhost.stand_in import StandInLoop
from tools.canopts import add_can_arguments, open_bus
from tools.options import LOCAL_HOST, POSE_UDP_PORT, STAND_IN_IDLE_S, add_quiet
from tools.physical import add_noise_arguments, check_noise, parse_address


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's)")
    p.add_argument("--robots", type=int, metavar="N", help="robots in the swarm (default: the scenario's, 8)")
    p.add_argument("--seed", type=int, metavar="S", help="trial seed (default: the scenario's, 0)")
    p.add_argument("--physical", required=True, metavar="IDS", help="the physical robots' ids, e.g. 3,5 or 2-4")
    p.add_argument("--pose-udp", metavar="HOST:PORT",
                   help=f"the plant's tracker input (lcn run --pose-udp; default {LOCAL_HOST}:{POSE_UDP_PORT})")
    add_noise_arguments(p)
    p.add_argument("--idle-timeout", type=float, default=STAND_IN_IDLE_S, metavar="S",
                   help="give up after S seconds without a frame on the bus")
    add_can_arguments(p)
    add_quiet(p)


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_overrides(robots=args.robots, seed=args.seed)
    physical = parse_ids(args.physical, sc.robots)
    check_noise(args)
    to = parse_address(args.pose_udp or str(POSE_UDP_PORT))
    loop = StandInLoop(sc, physical, open_bus(args), to, noise_mm=args.noise_mm, noise_rad=args.noise_rad,
                       jitter_ms=args.jitter_ms, timeout_s=args.idle_timeout)
    ids = ",".join(str(k + 1) for k in physical)
    if not args.quiet:
        print(f"lcn stand-in: robot(s) {ids} of {sc.robots}, seed {sc.seed}; poses to udp {to[0]}:{to[1]}", flush=True)
    try:
        why = loop.run()
    finally:
        loop.close()
    print(f"lcn stand-in: {loop.drives:,} DRIVE(s) taken, {loop.reports:,} pose(s) sent; "
          + ("stopped by the plant" if why == "stopped" else f"no frame for {args.idle_timeout:g} s")
          + f"; {loop.watchdog_stops():,} watchdog stop(s), {loop.late_drives():,} late DRIVE(s)", flush=True)
    return 0 if why == "stopped" else 1
