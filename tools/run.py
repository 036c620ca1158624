"""`lcn run`: one simulated trial of a scenario, and the files it writes.

Writes into the output folder (default ``runs/<controller>-<seed>/``):

- ``scenario.toml``: the fully resolved scenario (every default explicit; `lcn run --scenario`
  on it reproduces the run);
- ``metrics.csv``: one row per recorded tick: tick, clusters, largest, union_largest,
  union_all, aabb_largest (mm^2), max_overlap (fraction), pairs_over_2pct, lcn_ratio;
- ``trace.npz``: tick [T], x, y (mm), heading (rad, [0, 2 pi)), led, state [T, N];
- ``summary.json``: final metrics, time_to_one_cluster, time_to_stable_cluster, wall_s,
  robot_steps_per_s, faults, trace_sha256 (SHA-256 of every tick's float64 positions);
- ``final.png``: the arena at the last tick: field, coverage discs, robots coloured by LED;
- ``qtables/robot-<k>.qt`` (learning controllers): each robot's table at the end of the run;
- ``qtable.qt`` (with ``--qtable``, or a scenario's ``learning.qtable``): a copy of the table every
  robot booted from; scenario.toml names it (``learning.qtable = "qtable.qt"``) with its SHA-256
  (``learning.qtable_sha256``), and summary.json says its source, size and hash, so
  ``lcn run --scenario OUT/scenario.toml`` boots from the same bytes and reproduces the trace;
- ``run.gif`` (with ``--gif``): an animation of the recorded frames.

The output folder is checked before anything is simulated (`check_out`): it must be a folder this
process can write, or a path one can be made at. A folder that already holds files is taken only
when it is an earlier run's (it holds summary.json, or nothing but the names above), and then every
file of that earlier run (the names above, ``qtables/robot-*.qt``) is removed just before the new
files are written, so no stale final.png, run.gif or qtables/ stays beside a new summary. Other
files in it (notes, a --record-io file) are left alone; a folder with other files and no
summary.json is refused (it is not a run folder: writing there would overwrite someone's
scenario.toml). The earlier run stays intact when the new one fails.

A swarm whose estimated memory exceeds what the machine can give is refused before it is built
(simhost.footprint).

``--host can`` runs the same trial with every robot's firmware on a node across a CAN bus
(simhost.plant): nodes in this process (``--nodes local``, the default) or `lcn node`
processes (``--nodes external``). summary.json then has a ``link`` section (frames, bits, bus
load, deadlines missed, watchdog stops, malformed frames, faults injected, per node), and
``--can-log FILE`` writes every frame (.log candump, .asc, .blf) stamped in simulated time.

``--host serial`` runs the same lockstep over a serial line (simhost.serial_host, COBS frames):
with ``--nodes local`` the nodes run in a thread of this process at the other end of a pty pair
(no ``--serial-port``); with ``--nodes external`` the plant opens ``--serial-port URL`` and waits
for `lcn node --serial-port` (or robots) at the other end. The ``link`` section then says the
port, bytes, frames, refused frames and line load at ``--baud``; ``--fault-flip P`` corrupts
each byte on the line with probability P. ``--realtime`` (either link) paces the plant at
TICK_HZ of wall time (simhost.pacing; a real robot in a mixed run needs it): ``link.realtime``
counts the ticks that overran their period, and the printed link line says it.

The hosts come from simhost.links' registry (`HOSTS`, name -> ("module", "Class")): this module
turns the options into `LinkOptions` (`link_options`), and the host opens the link, builds the
plant and closes it; the plant writes the ``link`` section for the line it used.

Why one module of about 500 lines: the options of one command, the checks of its output folder
and the files of one run belong together; the links themselves are simhost.links.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from firmware import CONTROLLERS
from simhost.metrics import METRIC_COLUMNS
from simhost.footprint import check_memory
from simhost.qtfile import QTableError, QTableFile, decode_blob, read_qt_bytes, sha256_hex, write_qt
from simhost.scenario import Scenario, ScenarioError, check_range, load_scenario
from hal.errors import InitError, LcnError
from simhost.links import HOSTS, LinkOptions, open_host
from simhost.pacing import Pacer, pacing_line
from simhost.plant import BusPlant
from simhost.sim import RunResult, Simulation
from simhost.transport import FaultSpec
from tools.provenance import provenance
from tools.canopts import add_can_arguments, can_options, channel_of
from tools.serialopts import add_serial_arguments, check_baud
from tools.options import (BOOT_TIMEOUT_S, CAN_ONLY, FAULT_DELAY_P, HIL_OPTIONS, RECORD_EVERY, SERIAL_ONLY, WATCHDOG_TICKS,
                           LEARNERS, add_controller, add_deadline, add_quiet, check_deadline, refuse_given,
                           refuse_rl_options)
from tools.physical import add_physical_arguments, attach_physical, check_physical_options, physical_line
from tools.progress import ProgressBar


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = Scenario()  # the paper's set-up: what an option left out takes when the scenario does not say
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's set-up)")
    add_controller(p, required=False, help=f"controller (default: the scenario's; the paper's {d.controller})")
    p.add_argument("--robots", type=int, metavar="N", help=f"robots in the swarm, TR (default: the scenario's; {d.robots})")
    p.add_argument("--ticks", type=int, metavar="T", help=f"control ticks to run (default: the scenario's; {d.ticks})")
    p.add_argument("--seed", type=int, metavar="S", help=f"trial seed (default: the scenario's; {d.seed})")
    p.add_argument("--coverage-radius", type=int, metavar="MM",
                   help=f"coverage radius r_c in mm (default: the scenario's; {d.coverage_radius_mm})")
    p.add_argument("--record-every", type=int, default=RECORD_EVERY, metavar="K",
                   help="record metrics and the trace every K ticks")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<controller>-<seed>/)")
    p.add_argument("--qtable", metavar="FILE.qt",
                   help="learning controllers: every robot boots from this table; one that does not fit is refused")
    p.add_argument("--frozen", action="store_true",
                   help="learning controllers: the table does not learn (evaluate a table as it is)")
    p.add_argument("--greedy", action="store_true",
                   help="learning controllers: never explore (epsilon = 0), always a best action")
    p.add_argument("--verbose", action="store_true", help="also print each robot's controller state size")
    p.add_argument("--record-io", metavar="FILE",
                   help="record every HAL reading and actuator call of every robot (for replay under MicroPython)")
    p.add_argument("--gif", action="store_true", help="also write run.gif, an animation of the recorded frames")
    p.add_argument("--no-png", action="store_true", help="skip final.png (faster for batch runs)")
    add_quiet(p)
    h = p.add_argument_group("hardware in the loop (--host can, --host serial)")
    h.add_argument("--host", choices=tuple(HOSTS), default="sim",
                   help="sim: firmware in this process; can: every robot's firmware on a node over a CAN bus; "
                        "serial: the same over a serial line")
    h.add_argument("--nodes", choices=("local", "external"), default=HIL_OPTIONS["nodes"],
                   help="local: the nodes run in this process (serial: across a pty pair); external: "
                        "`lcn node` processes (or robots) on the bus or at the other end of --serial-port")
    add_deadline(h)
    h.add_argument("--realtime", action="store_true",
                   help="pace the plant at TICK_HZ (30) ticks per second of wall time: SYNC(t) no earlier than "
                        "t / 30 s after the start (a real robot in the run needs it; overruns are counted)")
    h.add_argument("--watchdog-ticks", type=int, default=WATCHDOG_TICKS, metavar="T",
                   help="a robot keeps its last command at most T ticks without a new DRIVE, then stops")
    h.add_argument("--boot-timeout", type=float, default=BOOT_TIMEOUT_S, metavar="S",
                   help="how long to wait for every node to boot and take its configuration")
    h.add_argument("--fault-drop", type=float, default=0.0, metavar="P", help="drop each frame with probability P")
    h.add_argument("--fault-delay", type=int, default=0, metavar="TICKS",
                   help="hold back some frames (see --fault-delay-p) by TICKS ticks")
    h.add_argument("--fault-delay-p", type=float, default=FAULT_DELAY_P, metavar="P",
                   help="probability that a frame is delayed by --fault-delay")
    h.add_argument("--fault-duplicate", type=float, default=0.0, metavar="P",
                   help="send each frame twice with probability P")
    h.add_argument("--can-log", metavar="FILE", help="write every frame to FILE: .log (candump), .asc or .blf")
    add_can_arguments(p)
    g = add_serial_arguments(p)
    g.add_argument("--fault-flip", type=float, default=0.0, metavar="P",
                   help="--host serial: corrupt each byte on the line (one bit) with probability P, both directions")
    add_physical_arguments(p)


def resolve_scenario(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    # The options' own refusal first: it names --frozen, not the scenario key it would set.
    refuse_rl_options(args, args.controller or sc.controller)
    return sc.with_overrides(
        controller=args.controller, robots=args.robots, ticks=args.ticks, seed=args.seed,
        coverage_radius_mm=args.coverage_radius, frozen=True if args.frozen else None, greedy=True if args.greedy else None,
    )


def boot_table(sc: Scenario, path: str | None) -> bytes | None:
    """The blob every robot's store holds at boot, from --qtable (or the scenario's table).

    The host checks it as the robots' firmware would (firmware.learner) and refuses one that
    does not fit the controller (truncated, corrupt, another controller's or shape) with a
    QTableError: one line, exit 2, as lcn bridge, lcn export and lcn experiment do. A run never
    goes on from a default table the user did not ask for.
    """
    if path is None:
        return None
    cls = CONTROLLERS[sc.controller]
    if not hasattr(cls, "RL_ACTIONS"):
        raise ScenarioError(f"a Q-table is for the learning controllers ({', '.join(LEARNERS)}); {sc.controller} does "
                            "not learn: drop the table or pick a learning controller")
    p = Path(path)
    data = read_qt_bytes(p)
    decode_blob(data, str(p), sc.controller, len(cls.RL_STATES), len(cls.RL_ACTIONS))
    return data


def write_tables(out: Path, sim: Simulation) -> list[Path]:
    """Each learning robot's final table as qtables/robot-<k>.qt."""
    paths = []
    name = sim.scenario.controller
    for k, learner in enumerate(sim.learners()):
        q = learner.q
        paths.append(write_qt(out / "qtables" / f"robot-{k}.qt", QTableFile(name, q.states, q.actions, tuple(q.values))))
    return paths


def metrics_csv(rows: list[tuple]) -> str:
    """metrics.csv's text: the header (METRIC_COLUMNS) and one line per recorded row, as
    csv.writer writes them ("\\r\\n" line ends, a float with 6 decimals, any other value as str()).
    When every value of a column is a plain int or a plain float (a run's rows always are),
    the lines come from one %-format a row: the same characters ('%d' is str() of an int, '%.6f'
    is f"{v:.6f}", nan and inf included) at a fifth of csv.writer's cost (7 ms of a 10,000-tick
    trial's 12 ms of files); any other value (a numpy scalar, None, a bool) takes csv.writer."""
    fh = io.StringIO(newline="")
    w = csv.writer(fh)
    w.writerow(METRIC_COLUMNS)
    width = len(rows[0]) if rows else 0
    spec = []
    for k in range(width):
        kinds = {type(row[k]) for row in rows}
        spec.append("%.6f" if kinds == {float} else "%d" if kinds == {int} else "")
    if rows and "" not in spec and all(len(row) == width for row in rows):
        line = ",".join(spec)
        return fh.getvalue() + "".join([line % row + "\r\n" for row in rows])
    for row in rows:
        w.writerow([f"{v:.6f}" if isinstance(v, float) else v for v in row])
    return fh.getvalue()


def run_files(result: RunResult, base: Path | None = None, extra: dict | None = None,
              table: bytes | None = None) -> dict[str, bytes]:
    """Every output file of a run but the pictures, as {name: bytes} in the order `write_outputs`
    writes them: qtable.qt (with `table`), scenario.toml, metrics.csv, trace.npz, summary.json.
    Made in memory: `lcn experiment`'s workers hand these bytes back (tools.experiment).

    `base`: the folder the files are for; scenario.toml writes the paths it names (the field
    image, the table) relative to it when they lie inside, else absolute (None: always
    absolute). `table`: the bytes every robot booted from, copied to qtable.qt, which
    scenario.toml then names with its SHA-256 (it needs `base`)."""
    files: dict[str, bytes] = {}
    sc = result.scenario
    extra = dict(extra or {})
    if table is not None:
        if base is None:
            raise ValueError("run_files: a table copy (qtable.qt) needs the folder it is written to (base)")
        files[QTABLE_COPY] = bytes(table)
        extra["qtable"] = {"source": str(sc.qtable_path.resolve()) if sc.qtable else None,
                           "sha256": sha256_hex(table), "bytes": len(table), "copy": QTABLE_COPY}
        sc = with_table(sc, str(base / QTABLE_COPY), table)
    files["scenario.toml"] = sc.to_toml(base=base).encode("utf-8")
    files["metrics.csv"] = metrics_csv(result.metrics).encode("utf-8")
    buf = io.BytesIO()
    np.savez_compressed(buf, tick=result.tick, x=result.x, y=result.y, heading=result.heading,
                        led=result.led, state=result.state)
    files["trace.npz"] = buf.getvalue()
    files["summary.json"] = (json.dumps({**result.summary(), **extra, "provenance": provenance()}, indent=2)
                             + "\n").encode("utf-8")
    return files


def write_outputs(out: Path, result: RunResult, sim: Simulation, png: bool = True,
                  extra: dict | None = None, table: bytes | None = None) -> list[Path]:
    """Write every output file of a run into `out` (`run_files`, then final.png); return their paths.

    `table`: the bytes every robot booted from (the scenario's `qtable`), copied to qtable.qt,
    which scenario.toml then names, relative to itself, with its SHA-256."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in run_files(result, out, extra, table).items():
        p = out / name
        if name == QTABLE_COPY:  # replaced whole: a rerun's scenario.toml may name it meanwhile
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_bytes(data)
            tmp.replace(p)
        else:
            p.write_bytes(data)
        paths.append(p)
    if png:
        s = result.summary()
        f = s["final"]
        title = (f"{result.scenario.controller}, seed {result.scenario.seed}, t = {result.tick[-1]}: "
                 f"{f['clusters']} cluster(s), max overlap {100 * f['max_overlap']:.1f}%")
        from tools.plot import save_final_png  # matplotlib: a third of a second, only when a PNG is made

        paths.append(save_final_png(out / "final.png", sim.field, result, title))
    return paths


#: Every name `lcn run` writes into its output folder (the files, then the folder of tables).
QTABLE_COPY = "qtable.qt"
RUN_FILES = ("scenario.toml", "metrics.csv", "trace.npz", "summary.json", "final.png", "run.gif", QTABLE_COPY)
RUN_DIRS = ("qtables",)


def _nearest_existing(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_out(out: Path) -> None:
    """Refuse, in one line and before anything is simulated, an --out this run cannot write
    (see the module docstring for which folders are taken)."""
    name = str(out)
    if out.exists() and not out.is_dir():
        raise InitError(f"--out {name!r} is a file, not a folder; give a folder for the run's files")
    if not out.exists():
        base = _nearest_existing(out.absolute())
        if not base.is_dir():
            raise InitError(f"--out {name!r}: {str(base)!r} is a file, so no folder can be made there")
        if not os.access(base, os.W_OK | os.X_OK):
            raise InitError(f"--out {name!r}: cannot create it, {str(base)!r} is not writable")
        return
    if not os.access(out, os.W_OK | os.X_OK):
        raise InitError(f"--out {name!r} is not writable; give a folder you can write")
    entries = sorted(e.name for e in out.iterdir())
    others = [e for e in entries if e not in RUN_FILES + RUN_DIRS]
    if others and "summary.json" not in entries:
        raise InitError(f"--out {name!r} holds files lcn run does not write ({', '.join(repr(e) for e in others[:3])}"
                        f"{', ...' if len(others) > 3 else ''}) and no summary.json: it is not a run folder; "
                        "give a new or empty folder, or an earlier run's")


def check_file_target(path: Path, option: str) -> None:
    """Refuse, before the simulation, a file option (--record-io) that cannot be written."""
    if path.is_dir():
        raise InitError(f"{option} {str(path)!r} is a folder; give a file name")
    base = _nearest_existing(path.absolute().parent)
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise InitError(f"{option} {str(path)!r} cannot be written ({str(base)!r} is not a writable folder)")


def clear_previous(out: Path) -> None:
    """Remove an earlier run's files from `out` (only the names lcn run writes), so that what
    the new run writes is all there is of a run in it."""
    for name in RUN_FILES:
        p = out / name
        if p.is_file() or p.is_symlink():
            p.unlink()
    tables = out / "qtables"
    if tables.is_dir() and not tables.is_symlink():
        for p in tables.glob("robot-*.qt*"):  # the tables and a half-written .tmp
            if p.is_file():
                p.unlink()
        if not any(tables.iterdir()):
            tables.rmdir()


def with_table(sc: Scenario, path: str | None, data: bytes | None) -> Scenario:
    """The scenario as run: it names the table the robots booted from and its SHA-256."""
    if path is None or data is None:
        return sc
    return replace(sc, qtable=str(Path(path).resolve()), qtable_sha256=sha256_hex(data))


def summary_line(result: RunResult, out: Path) -> str:
    s = result.summary()
    f = s["final"]
    one, stable = s["time_to_one_cluster"], s["time_to_stable_cluster"]
    when = "never one cluster" if one is None else f"one cluster at t={one:,}"
    if one is not None:
        when += f", stable from t={stable:,}" if stable is not None else ", not stable at the end"
    return (
        f"{s['controller']} seed {s['seed']}: {s['robots']:,} robots x {s['ticks']:,} ticks in {s['wall_s']:.1f} s "
        f"({s['robot_steps_per_s']:,.0f} robot-steps/s); final: {f['clusters']:,} cluster(s), "
        f"max overlap {100 * f['max_overlap']:.2f}%, {f['pairs_over_2pct']:,} pair(s) over 2%, "
        f"AABB {f['aabb_largest']:,.0f} mm2, LCN ratio {f['lcn_ratio']:.3f}; {when}; "
        f"{len(s['faults']):,} fault(s) -> {out}/"
    )


def check_hil_options(args: argparse.Namespace) -> None:
    """One line for options that make no sense together (`lcn` exits 2): an option of the
    hardware-in-the-loop plant without --host, one of the other link's (tools.options)."""
    if args.host == "sim":
        refuse_given(args, CAN_ONLY, "is a CAN-bus option: add --host can")
        refuse_given(args, SERIAL_ONLY, "is a serial-line option: add --host serial")
        refuse_given(args, HIL_OPTIONS, "is a hardware-in-the-loop option: add --host can (or --host serial)")
        return
    if args.record_io:
        raise InitError(f"--record-io records the in-process HAL; run it without --host {args.host}")
    # In the units the user typed (the plant checks its own seconds again).
    check_deadline(args, "how long a tick waits for the nodes' DRIVEs")
    check_range("command line", "--boot-timeout", args.boot_timeout, 0.0, 3600.0, ends="(]", unit=" s",
                what="how long the plant waits for the nodes to boot")
    if args.host == "can":
        refuse_given(args, SERIAL_ONLY, "is a serial-line option: use --host serial")
        if args.nodes == "external" and args.can_interface == "virtual":
            raise InitError("--nodes external: python-can's virtual bus lives in one process; use --can-interface "
                            "socketcand with `lcn can-hub`, or a real bus")
        return
    refuse_given(args, CAN_ONLY, "is a CAN-bus option; --host serial takes --serial-port and --baud")
    check_baud(args)
    if not (math.isfinite(args.fault_flip) and 0.0 <= args.fault_flip <= 1.0):
        raise InitError(f"--fault-flip: a probability 0..1, got {args.fault_flip!r}")
    if args.nodes == "local" and args.serial_port:
        raise InitError("--serial-port: with --nodes local the nodes run in this process across a pty pair made for "
                        "the run; to use a port add --nodes external and start `lcn node --serial-port URL` (or a "
                        "robot) at its other end")
    if args.nodes == "external" and not args.serial_port:
        raise InitError("--host serial --nodes external: give the plant's end with --serial-port URL (/dev/ttyUSB0, "
                        "socket://HOST:PORT, ...)")


def link_options(args: argparse.Namespace) -> LinkOptions:
    """The link the options describe, as simhost.links takes it (the CAN bus's channel resolved)."""
    can = args.host == "can"
    faults = FaultSpec(drop=args.fault_drop, delay_ticks=args.fault_delay, delay_p=args.fault_delay_p,
                       duplicate=args.fault_duplicate)
    return LinkOptions(nodes=args.nodes, deadline_s=args.deadline_ms / 1000.0, watchdog_ticks=args.watchdog_ticks,
                       boot_timeout_s=args.boot_timeout, can_log=args.can_log, faults=faults,
                       can_interface=args.can_interface, can_channel=channel_of(args) if can else None,
                       can_bitrate=args.can_bitrate, can_options=can_options(args) if can else {},
                       serial_port=args.serial_port, baud=args.baud, fault_flip=args.fault_flip)


def _hil_tail(link: dict) -> str:
    line = (f"{link['missed_deadlines']:,} deadline(s) missed, {link['watchdog_stops']:,} watchdog stop(s), "
            f"{link['late_frames']:,} late, {link['repeated_frames']:,} repeated, {link['malformed_frames']:,} malformed "
            f"frame(s), {link['restarts']:,} node restart(s)")
    if link["deadline_s"] > 0:
        line += f"; {link['ticks_waited_out']:,} tick(s) waited out the {1000 * link['deadline_s']:,g} ms deadline"
        if link["ticks_settled_early"]:
            line += f", {link['ticks_settled_early']:,} ended early (the line had settled, frames lost)"
    r = link.get("realtime")
    if r:
        line += "; " + pacing_line(r)
    f = link.get("faults")
    if f:
        line += (f"; faults injected: {f['dropped_to_nodes'] + f['dropped_from_nodes']:,} dropped, "
                 f"{f['delayed_to_nodes'] + f['delayed_from_nodes']:,} delayed, "
                 f"{f['duplicated_to_nodes'] + f['duplicated_from_nodes']:,} duplicated")
    return line


def link_line(link: dict) -> str:
    b = link["bus"]
    if link["host"] == "serial":
        s = link["serial"]
        line = (f"line {link['transport']} ({link['nodes']} nodes, {s['baudrate']:,} baud 8N1): {b['frames']:,} "
                f"frames, {link['frames_per_wall_s']:,.0f} frames/s wall; {s['bytes_out']:,} bytes to the nodes, "
                f"{s['bytes_in']:,} from them = {100 * s.get('load_out', 0):.1f}% / {100 * s.get('load_in', 0):.1f}% "
                f"of the line in simulated time; {s['refused_frames']:,} frame(s) refused, {s['skipped_bytes']:,} "
                f"byte(s) skipped")
        side = link.get("node_side")
        if side:
            line += f" (at the nodes {side['refused_frames']:,} and {side['skipped_bytes']:,})"
        line += f", {s['cuts']:,} cut(s), {s['reopens']:,} reopen(s); "
        if "flip_p" in s:
            line += f"{s['flipped_out'] + s['flipped_in']:,} byte(s) flipped; "
        return line + _radio_part(link, False) + _hil_tail(link)
    return (f"bus {link['transport']} ({link['nodes']} nodes): {b['frames']:,} frames, {link['frames_per_wall_s']:,.0f}"
            f" frames/s wall; in simulated time {b['frames_per_s']:,.0f} frames/s = {100 * b['load']:.1f}% of "
            f"{link['bitrate'] / 1e6:g} Mbit/s; " + _radio_part(link, True) + _hil_tail(link))


def _radio_part(link: dict, bits: bool) -> str:
    """The radio messages' share of the link (MSG_TX, MSG_FROM, MSG_RX, MSG_DELIVER frames, and the
    TRACK_DELIVER frames that name deliveries in a TRACK's place) and, on a CAN bus, what it adds
    against the budget; "" when none crossed it."""
    r = link.get("radio")
    if not r or not r["frames"]:
        return ""
    how = "read off the bus" if r.get("deliveries_direct") else "relayed"
    if r.get("track_delivers"):
        how += f", {r['track_delivers']:,} TRACK_DELIVER"
    tail = ""
    if bits:
        budget = r.get("budget", 0.25)
        verdict = "within" if r["added_load"] <= budget else "OVER"
        tail = (f" = +{100 * r['added_load']:.1f}% on the other frames' bits ({verdict} the "
                f"{100 * budget:.0f}% budget)")
    return f"radio frames {r['frames']:,} ({r['messages_sent']:,} messages sent, {how}){tail}; "


def write_uploaded_tables(out: Path, sc: Scenario, blobs: list[bytes | None]) -> list[Path]:
    """The tables the nodes sent back (learning controllers), as qtables/robot-<k>.qt."""
    cls = CONTROLLERS[sc.controller]
    paths = []
    for k, blob in enumerate(blobs):
        if not blob:
            print(f"lcn run: warning: node {k + 1} sent no Q-table back", file=sys.stderr)
            continue
        try:
            table = decode_blob(blob, f"node {k + 1}'s upload", sc.controller, len(cls.RL_STATES), len(cls.RL_ACTIONS))
        except QTableError as exc:
            print(f"lcn run: warning: {exc}", file=sys.stderr)
            continue
        paths.append(write_qt(out / "qtables" / f"robot-{k}.qt", table))
    return paths


def main(args: argparse.Namespace) -> int:
    sc = resolve_scenario(args)
    if args.record_every < 1:
        raise ScenarioError(f"--record-every must be >= 1, got {args.record_every}")
    check_hil_options(args)
    check_physical_options(args)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.controller}-{sc.seed}"
    check_out(out)
    if args.record_io:
        check_file_target(Path(args.record_io), "--record-io")
    table_path = args.qtable or (str(sc.qtable_path) if sc.qtable else None)
    stores = boot_table(sc, table_path)
    sc = with_table(sc, table_path, stores)
    check_memory(sc, args.record_every, bool(args.record_io))
    if args.host != "sim":
        return main_hil(args, sc, out, stores)
    sim = open_host(args.host, sc).simulation(stores, record_io=bool(args.record_io))
    mixed = attach_physical(args, sim, sc)
    if args.verbose:
        size = sim.state_bytes()
        learners = sim.learners()
        table = f" (Q-table {learners[0].q.nbytes()} B)" if learners else ""
        print(f"{sc.controller}: controller state {size} B of data per robot{table}, {sc.robots} robots "
              "(on MicroPython the objects holding it take more heap: make test prints the measured bytes)")
    bar = ProgressBar(sc.ticks, f"{sc.controller} seed {sc.seed}", unit="ticks", enabled=None if not args.quiet else False)
    result = sim.run(record_every=args.record_every, progress=lambda done, total: bar.update(done))
    bar.close()
    if mixed is not None:
        mixed.source.close()
    for fault in result.faults:
        print(fault.line(), file=sys.stderr)
    clear_previous(out)
    paths = write_outputs(out, result, sim, png=not args.no_png, table=stores,
                          extra={"physical": mixed.summary()} if mixed is not None else None)
    if args.gif:
        from tools.plot import save_gif

        paths.append(save_gif(out / "run.gif", sim.field, result, f"{sc.controller} seed {sc.seed}"))
    tables = write_tables(out, sim)
    if tables:
        paths.append(out / "qtables")
    if args.record_io:
        rec = sim.save_recording(args.record_io)
        print(f"recorded the HAL traffic of {sc.robots:,} robots x {sc.ticks:,} ticks: {rec} ({rec.stat().st_size:,} bytes)")
    print(summary_line(result, out))
    if mixed is not None:
        print(physical_line(mixed.summary()))
    print("wrote " + ", ".join(p.name for p in paths) + f" in {out}/")
    return 0


def write_partial(out: Path, exc: LcnError, plant: BusPlant, stores: bytes | None) -> None:
    """After a link error mid-run: write what was recorded up to it (`exc.partial`, see
    Simulation.run), marked as incomplete in summary.json (`"incomplete"`: the error), and say
    where on stderr. Nothing is written when nothing was recorded (or for a broken invariant)."""
    partial = getattr(exc, "partial", None)
    if partial is None:
        return
    try:
        link = plant.link_summary(partial.wall_s)
    except Exception:  # noqa: BLE001 - the plant is half-stopped: the counts are a bonus, the error is the news
        link = None
    clear_previous(out)
    extra = {"incomplete": f"stopped at tick {int(partial.tick[-1])}: {exc}", "link": link}
    if getattr(plant, "mixed", None) is not None:
        extra["physical"] = plant.mixed.summary()
    paths = write_outputs(out, partial, plant, png=False, extra=extra, table=stores)
    # Frames, not ticks: one every --record-every ticks (137 frames are ticks 0..1,360 at 10).
    print(f"lcn run: wrote the {len(partial.tick):,} frame(s) recorded before the error (ticks 0..{int(partial.tick[-1]):,}; "
          f"{', '.join(p.name for p in paths)}, summary marked incomplete) in {out}/", file=sys.stderr)


def main_hil(args: argparse.Namespace, sc: Scenario, out: Path, stores: bytes | None) -> int:
    """`lcn run --host can|serial`: the trial in lockstep with nodes over a CAN bus or a serial line."""
    logging.basicConfig(level=logging.WARNING, format="lcn run: %(message)s", stream=sys.stderr)
    if args.nodes == "external" and not args.quiet:  # a status line (--quiet: none)
        where, how = ((args.serial_port, "--serial-port OTHER_END") if args.host == "serial"
                      else (args.can_interface, "..."))
        print(f"lcn run: waiting for {sc.robots} node(s) on {where} (start them with `lcn node --node-id "
              f"1-{sc.robots} --controller {sc.controller} {how}`)", file=sys.stderr, flush=True)
    host = open_host(args.host, sc, link_options(args))
    mixed = None
    try:
        plant = host.simulation(stores)
        mixed = attach_physical(args, plant, sc)
        if args.realtime:  # after the boot and the first poses: tick 0 is due when the run starts
            plant.pacer = Pacer()
        bar = ProgressBar(sc.ticks, f"{sc.controller} seed {sc.seed} over {args.host}", unit="ticks",
                          enabled=None if not args.quiet else False)
        try:
            result = host.run(plant, args.record_every, progress=lambda done, total: bar.update(done))
        except LcnError as exc:
            bar.close()
            write_partial(out, exc, plant, stores)
            raise
        bar.close()
        blobs = host.finish(plant)
    finally:
        host.close()
        if mixed is not None:
            mixed.source.close()
    link = plant.link_summary(result.wall_s)
    for warning in host.warnings:
        print(f"lcn run: warning: {warning}", file=sys.stderr)
    for fault in result.faults:
        print(fault.line(), file=sys.stderr)
    clear_previous(out)
    extra = {"link": link, **({"physical": mixed.summary()} if mixed is not None else {})}
    paths = write_outputs(out, result, plant, png=not args.no_png, extra=extra, table=stores)
    if args.gif:
        from tools.plot import save_gif

        paths.append(save_gif(out / "run.gif", plant.field, result, f"{sc.controller} seed {sc.seed}"))
    if write_uploaded_tables(out, sc, blobs):
        paths.append(out / "qtables")
    if args.can_log:
        print(f"wrote {link['bus']['frames']:,} frames to {args.can_log}")
    print(summary_line(result, out))
    if mixed is not None:
        print(physical_line(mixed.summary()))
    print(link_line(link))
    print("wrote " + ", ".join(p.name for p in paths) + f" in {out}/")
    return 0
