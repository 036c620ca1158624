"""`lcn run --physical IDS`: the options of a mixed swarm, shared by `lcn run` and `lcn stand-in`.

    --physical 3,5          those robots' bodies are real (simhost.mixed): their poses come from
                            the tracker input, the others are simulated around them
    --pose-udp HOST:PORT    the tracker input: UDP lines ``tick id x y heading``, or a camera's
                            unstamped ``- id x y heading`` (default 127.0.0.1:POSE_UDP_PORT)
    --pose-deadline-ms MS   how long a tick waits for the poses (later: late, the robot stays put)
    --pose-lost-after T     late ticks in a row after which a robot is lost (frozen, not waited for)
    --stand-in              no tracker: the physical robots are simhost.mixed.StandIn in this process,
                            with --noise-mm, --noise-rad, --jitter-ms (all 0 by default)

The defaults are tools.options' (POSE_UDP_PORT, POSE_DEADLINE_MS, POSE_LOST_AFTER, MIXED_OPTIONS).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import math

from hal.errors import InitError
from simhost.mixed import PhysicalBodies, PoseSource, StandIn, UdpPoseInput, attach, parse_ids
from simhost.scenario import Scenario
from tools.options import LOCAL_HOST, MIXED_OPTIONS, POSE_DEADLINE_MS, POSE_LOST_AFTER, POSE_UDP_PORT, refuse_given


def add_physical_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mixed swarms (--physical)")
    g.add_argument("--physical", metavar="IDS", help="these robots' bodies are real (e.g. 3,5 or 2-4): their poses come "
                   "from the tracker input (--pose-udp) or the stand-in (--stand-in)")
    g.add_argument("--pose-udp", metavar="HOST:PORT", help=f"the tracker input, UDP lines 'tick id x y heading' "
                   f"or a camera's unstamped '- id x y heading' "
                   f"(default {LOCAL_HOST}:{POSE_UDP_PORT})")
    g.add_argument("--pose-deadline-ms", type=float, default=POSE_DEADLINE_MS, metavar="MS",
                   help="how long a tick waits for the physical robots' poses")
    g.add_argument("--pose-lost-after", type=int, default=POSE_LOST_AFTER, metavar="T",
                   help="late ticks in a row after which a physical robot is lost (frozen where last seen)")
    g.add_argument("--stand-in", action="store_true",
                   help="no tracker: the physical robots are a seeded model in this process (lcn stand-in's)")
    add_noise_arguments(g)


def add_noise_arguments(p) -> None:
    """The stand-in model's noise (lcn stand-in and lcn run --stand-in)."""
    p.add_argument("--noise-mm", type=float, default=0.0, metavar="MM", help="stand-in: reported position noise (sd)")
    p.add_argument("--noise-rad", type=float, default=0.0, metavar="RAD", help="stand-in: reported heading noise (sd)")
    p.add_argument("--jitter-ms", type=float, default=0.0, metavar="MS", help="stand-in: each pose delayed by U(0, MS)")


def check_noise(args: argparse.Namespace) -> None:
    for name in ("noise_mm", "noise_rad", "jitter_ms"):
        v = getattr(args, name)
        if not (math.isfinite(v) and 0.0 <= v <= 1000.0):
            raise InitError(f"--{name.replace('_', '-')}: 0..1000, got {v!r}")


def parse_address(text: str, option: str = "--pose-udp") -> tuple[str, int]:
    """'HOST:PORT' or 'PORT' (on 127.0.0.1) as (host, port); InitError in one line."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise InitError(f"{option} {text!r}: want HOST:PORT or PORT, e.g. {LOCAL_HOST}:{POSE_UDP_PORT}")
    return host or LOCAL_HOST, number


def check_physical_options(args: argparse.Namespace) -> None:
    """One line for mixed-swarm options that make no sense together (before anything is opened)."""
    if args.physical is None:
        refuse_given(args, MIXED_OPTIONS, "needs --physical IDS (a mixed swarm)")
        return
    if args.stand_in:
        if args.pose_udp is not None:
            raise InitError("--pose-udp: --stand-in moves the physical robots in this process; give one of them")
    else:
        refuse_given(args, {k: MIXED_OPTIONS[k] for k in ("noise_mm", "noise_rad", "jitter_ms")},
                     "is the in-process stand-in's: add --stand-in (or give it to lcn stand-in)")
    check_noise(args)
    if not (math.isfinite(args.pose_deadline_ms) and 0.0 <= args.pose_deadline_ms <= 60_000.0):
        raise InitError(f"--pose-deadline-ms: 0..60000, got {args.pose_deadline_ms!r}")
    if args.pose_lost_after < 1:
        raise InitError(f"--pose-lost-after: at least 1 tick, got {args.pose_lost_after}")
    parse_address(args.pose_udp or str(POSE_UDP_PORT))


def attach_physical(args: argparse.Namespace, sim, sc: Scenario) -> PhysicalBodies | None:
    """Make the robots of --physical follow their pose source in `sim` (None without --physical)."""
    if args.physical is None:
        return None
    physical = parse_ids(args.physical, sc.robots)
    source: PoseSource
    if args.stand_in:
        source = StandIn(sc, physical, noise_mm=args.noise_mm, noise_rad=args.noise_rad, jitter_ms=args.jitter_ms)
    else:
        source = UdpPoseInput(*parse_address(args.pose_udp or str(POSE_UDP_PORT)))
    try:
        return attach(sim, physical, source, deadline_s=args.pose_deadline_ms / 1000.0,
                      lost_after=args.pose_lost_after, start_s=max(10.0, getattr(args, "boot_timeout", 10.0)))
    except BaseException:
        source.close()
        raise


def physical_line(s: dict) -> str:
    """The summary line of a mixed run's physical robots (summary.json's ``physical``)."""
    lost = [f"robot {r['robot']} lost {r['lost_events']}x ({r['lost_ticks']:,} ticks)" for r in s["per_robot"]
            if r["lost_events"]]
    return (f"physical robot(s) {', '.join(map(str, s['robots']))}: {sum(r['poses'] for r in s['per_robot']):,} poses "
            f"taken, {s['late_poses']:,} late (over {1000 * s['deadline_s']:g} ms), {s['lost_events']:,} lost "
            f"event(s)" + (f": {'; '.join(lost)}" if lost else ""))
