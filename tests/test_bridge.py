"""`lcn bridge`: the laptop drives simulated robots (simhost.sim_robot: the world behind the reference
body loop hal.ports.remote) over a pty, a socket:// line, python-can's virtual bus and the
socketcand hub, and their trajectories are the in-process run's bit for bit; the README's laptop
walk-through (lcn serial-pair or lcn can-hub, lcn sim-robot, lcn bridge as processes) gives the
in-process trace_sha256; --dry-run prints the simulator's readings and sends nothing; a silent
robot, a cut line and bad options end in one line.

Above 400 lines: every link the bridge drives (virtual bus, ptys, socket://, the hub, the README's
walk-through) is tested against the same in-process run, with its fixtures here.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest

from simhost.bridge import Bridge, BridgeStats
from simhost.scenario import load_scenario
from simhost.null_modem import NullModem
from simhost.pty_port import pty_pair
from simhost.serial_link import open_serial
from simhost.serial_ports import open_port
from simhost.sim import Simulation
from simhost.sim_robot import SimBodies, TransportLink, serial_link
from simhost.socketcand import SocketcandHub
from simhost.transport import open_can
from tools import cli

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parents[1]
TABLES = {"hrsf-rl": ROOT / "tables/hrsf-rl/hrsf-rl.qt", "lrsf-rl": ROOT / "tables/lrsf-rl/lrsf-rl.qt"}
TICKS = 500


def scenario(controller: str = "hrsf-hardcoded", robots: int = 3, ticks: int = TICKS, seed: int = 0):
    return load_scenario(None).with_overrides(controller=controller, robots=robots, ticks=ticks, seed=seed)


def table(controller: str) -> bytes:
    p = TABLES.get(controller)
    return p.read_bytes() if p else b""


@pytest.fixture
def procs():
    """`lcn bridge` processes started by a test; killed at its end whatever happened."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
            p.communicate()


def lcn_bridge(procs: list, sc, robot_id: int | str, *link: str, extra: tuple[str, ...] = (),
               quiet: bool = True) -> subprocess.Popen:
    """An lcn bridge process for robot `robot_id`, or robots "1-8" (--robot-ids)."""
    who = ["--robot-id", str(robot_id)] if isinstance(robot_id, int) else ["--robot-ids", robot_id]
    args = [sys.executable, "-m", "tools.cli", "bridge", "--controller", sc.controller, *who,
            "--robots", str(sc.robots), "--seed", str(sc.seed), *(["--quiet"] if quiet else []), *link, *extra]
    if sc.controller in TABLES:
        args += ["--qtable", str(TABLES[sc.controller])]
    p = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    return p


def assert_same_run(sc, got) -> None:
    expected = Simulation(sc, stores=table(sc.controller) or None).run(record_every=50)
    assert got.trace_sha256 == expected.trace_sha256
    assert (got.led == expected.led).all() and (got.state == expected.state).all()


def finish(procs: list, bodies: SimBodies) -> list[tuple[str, str]]:
    """Every bridge's (stdout, stderr) once it exits; each exited 0 and answered every tick."""
    outs = [p.communicate(timeout=60) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert f"{TICKS} tick(s) answered" in out and "0 incomplete" in out and "0 malformed" in out, out
        assert "Traceback" not in err
    s = bodies.body_summary()
    assert s["missed"] == 0 and s["answered"] == TICKS * bodies.scenario.robots, s
    return outs


# -- in process: Bridge objects in threads ------------------------------------------------------


def run_with_threads(sc, bridge_transports, links, shared: bool, remote: list[int] | None = None,
                     radio: bool = False):
    """Bridges (robot ids: `remote` + 1, default every robot) in threads, the bodies here."""
    store = table(sc.controller)
    ids = [k + 1 for k in (remote if remote is not None else range(len(bridge_transports)))]
    bridges = [Bridge(t, sc, k, store, deadline_s=5.0, radio=radio) for k, t in zip(ids, bridge_transports)]
    threads = [threading.Thread(target=b.run, kwargs={"ticks": sc.ticks, "wait_s": 30.0, "silence_s": 30.0},
                                daemon=True) for b in bridges]
    for th in threads:
        th.start()
    bodies = SimBodies(sc, links, shared=shared, remote=remote, stores=store or None)
    try:
        result = bodies.run(record_every=50)
    finally:
        for th in threads:
            th.join(30)
        bodies.close()
        for t in bridge_transports:
            t.close()
    return bodies, bridges, result


@pytest.mark.parametrize("controller", ["hrsf-hardcoded", "lrsf-rl"])
def test_bridges_on_a_virtual_can_bus_drive_the_bodies_bit_for_bit(controller):
    sc = scenario(controller, robots=4)
    ch = f"bridge-{uuid.uuid4().hex}"
    bodies, bridges, got = run_with_threads(sc, [open_can("virtual", ch) for _ in range(sc.robots)],
                                            [TransportLink(open_can("virtual", ch))], shared=True)
    assert_same_run(sc, got)
    for b in bridges:
        st = b.stats
        assert st.end == "ticks" and st.answered == TICKS and (st.first_tick, st.last_tick) == (0, TICKS - 1)
        assert st.incomplete == st.skipped == st.malformed == st.link_errors == 0
    assert bodies.body_summary()["missed"] == 0


def test_bridges_over_pty_pairs_drive_the_bodies_bit_for_bit():
    sc = scenario("hrsf-rl", robots=4)
    pairs = [pty_pair() for _ in range(sc.robots)]
    bodies, bridges, got = run_with_threads(sc, [open_serial(path, reopen_s=None) for path, _ in pairs],
                                            [serial_link(master) for _, master in pairs], shared=False)
    assert_same_run(sc, got)
    assert all(b.stats.answered == TICKS and b.stats.malformed == 0 for b in bridges)
    assert bodies.body_summary()["missed"] == 0


def test_a_robot_streaming_as_another_node_is_named_in_the_summary():
    """The body is node 1, the bridge waits for node 2: its readings and its own SYNCs are not robot 2's
    (nothing stepped, nothing counted incomplete), and the summary names node 1."""
    ch = f"bridge-{uuid.uuid4().hex}"
    bridge = Bridge(open_can("virtual", ch), scenario(robots=2), 2)
    th = threading.Thread(target=bridge.run, kwargs={"wait_s": 5.0, "silence_s": 0.3}, daemon=True)
    th.start()
    bodies = SimBodies(scenario(robots=1, ticks=10), [TransportLink(open_can("virtual", ch))], shared=True,
                       deadline_ms=10, hold_ms=0)
    try:
        bodies.run(record_every=50)
        th.join(10)
    finally:
        bodies.close()
        bridge.transport.close()
    st = bridge.stats
    assert st.end == "silent" and st.answered == st.syncs == st.incomplete == 0 and st.other_nodes == {1}
    assert st.frames_in == 10 * 5 and st.malformed == 0  # FLOOR, POSE, TRACK, NEIGHBORS, its SYNC a tick
    assert "readings for other node id(s) 1 came (is --robot-id the robot's node id?)" in st.line()


# -- lcn bridge processes ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("controller, robots", [("hrsf-hardcoded", 3), ("hrsf-rl", 2)])
def test_lcn_bridge_processes_over_ptys_give_the_in_process_trace(procs, controller, robots):
    sc = scenario(controller, robots=robots)
    pairs = [pty_pair() for _ in range(sc.robots)]
    for k, (path, _) in enumerate(pairs):
        lcn_bridge(procs, sc, k + 1, "--serial-port", path, extra=("--ticks", str(TICKS), "--deadline-ms", "5000"))
    bodies = SimBodies(sc, [serial_link(master) for _, master in pairs], stores=table(controller) or None)
    try:
        got = bodies.run(record_every=50)
    finally:
        bodies.close()
    outs = finish(procs, bodies)
    assert_same_run(sc, got)
    assert "robot 2 (%s) on serial:%s" % (controller, pairs[1][0]) in outs[1][0]


@pytest.mark.slow
def test_lcn_bridge_processes_over_socket_urls_give_the_in_process_trace(procs):
    sc = scenario("lrsf-rl", robots=2)
    modems = [NullModem() for _ in range(sc.robots)]
    try:
        ports = [open_port(m.url) for m in modems]  # the bodies' ends of the null-modem cables
        for k, m in enumerate(modems):
            lcn_bridge(procs, sc, k + 1, "--serial-port", m.url, extra=("--ticks", str(TICKS), "--deadline-ms", "5000"))
        bodies = SimBodies(sc, [serial_link(p) for p in ports], stores=table(sc.controller))
        try:
            got = bodies.run(record_every=50)
        finally:
            bodies.close()
        finish(procs, bodies)
    finally:
        for m in modems:
            m.close()
    assert_same_run(sc, got)


@pytest.mark.slow  # three bridge processes each reading every robot's frames off the hub: ~11 s on 2 busy cores
def test_lcn_bridge_processes_on_the_socketcand_hub_give_the_in_process_trace(procs):
    sc = scenario("hrsf-rl")
    with SocketcandHub() as hub:
        for k in range(sc.robots):
            lcn_bridge(procs, sc, k + 1, "--can-interface", "socketcand", "--can-option", f"port={hub.port}",
                       extra=("--ticks", str(TICKS), "--deadline-ms", "5000"))
        bus = open_can("socketcand", "can0", host="127.0.0.1", port=hub.port, tcp_tune=True)
        bodies = SimBodies(sc, [TransportLink(bus)], shared=True, stores=table(sc.controller))
        try:
            got = bodies.run(record_every=50)
        finally:
            bodies.close()
        finish(procs, bodies)
    assert_same_run(sc, got)


# -- the README's laptop walk-through: lcn serial-pair / lcn can-hub + lcn sim-robot + lcn bridge ------


def lcn_proc(procs: list, *args: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    procs.append(p)
    return p


def served_at(p: subprocess.Popen, prefix: str) -> str:
    """The first stdout line of a serving process (serial-pair, can-hub): it is listening then."""
    line = p.stdout.readline()
    assert line.startswith(prefix), line + p.stderr.read()
    return line


def check_walk_through(sim_robot: subprocess.Popen, bridges: list[subprocess.Popen], sc, ticks: int,
                       ids: list[int]) -> str:
    """Every bridge answered every tick, every body got every DRIVE, and the run is the in-process one
    (its trace_sha256, returned)."""
    for b in bridges:
        out, err = b.communicate(timeout=120)
        assert b.returncode == 0, out + err
        last = out.splitlines()[-1]
        assert f"{ticks} tick(s) answered" in last and f"ticks 0..{ticks - 1}" in last, last
        assert "0 incomplete" in last and "0 malformed" in last and "other node id" not in last, last
    out, err = sim_robot.communicate(timeout=120)
    assert sim_robot.returncode == 0, out + err
    lines = out.splitlines()
    assert lines[0].startswith(f"lcn sim-robot: {sc.robots} robots of {sc.controller}, seed {sc.seed}"), lines[0]
    for k in ids:
        assert f"robot {k}: {ticks:,} DRIVE(s) in time, 0 missed (watchdog stop)" in out, out
    expected = Simulation(sc, stores=table(sc.controller) or None).run(record_every=50).trace_sha256
    assert lines[-1].endswith(f"trace_sha256 {expected}: the in-process run's (lcn run, same scenario and seed)"), \
        lines[-1]
    assert "Traceback" not in err
    return expected


def test_readme_walk_through_serial_pair_sim_robot_and_bridge_give_the_in_process_run(procs):
    """As the README's bridge section says: a null modem, one simulated robot body at one end (robot 1
    of eight, the other seven simulated in process), lcn bridge at the other."""
    ticks = 500
    sc = scenario("hrsf-hardcoded", robots=8, ticks=ticks)
    pair = lcn_proc(procs, "serial-pair", "--port", "0")  # (the README's 29540 may be taken: a free port)
    url = served_at(pair, "lcn serial-pair: null modem on ").split()[5].rstrip(":")
    assert url.startswith("socket://127.0.0.1:"), url
    body = lcn_proc(procs, "sim-robot", "--ticks", str(ticks), "--serial-port", url)
    bridge = lcn_proc(procs, "bridge", "--controller", "hrsf-hardcoded", "--robot-id", "1", "--ticks", str(ticks),
                      "--serial-port", url)
    trace = check_walk_through(body, [bridge], sc, ticks, [1])
    # The README prints that run's outcome: its trace_sha256 is this one.
    readme = (ROOT / "README.md").read_text()
    shown = re.search(r"lcn sim-robot: 8 robots x 500 ticks .*trace_sha256 ([0-9a-f]{64}): the in-process", readme)
    assert shown and shown.group(1) == trace
    pair.terminate()
    out, _ = pair.communicate(timeout=30)
    assert pair.returncode == 0 and "2 connection(s)" in out.splitlines()[-1], out


@pytest.mark.slow  # five processes (a hub, a body, three bridges): 2.5 s on a quiet machine, far more under load
def test_readme_walk_through_can_hub_sim_robot_and_bridges_give_the_in_process_run(procs):
    """The CAN variant: lcn can-hub, three bodies of an eight-robot hrsf-rl swarm on it, one lcn bridge each."""
    ticks = 300
    sc = scenario("hrsf-rl", robots=8, ticks=ticks)
    qt = str(TABLES["hrsf-rl"])
    hub = lcn_proc(procs, "can-hub", "--port", "0")
    port = served_at(hub, "lcn can-hub: socketcand hub on 127.0.0.1:").split("127.0.0.1:")[1].split()[0]
    can = ("--can-interface", "socketcand", "--can-option", f"port={port}")
    body = lcn_proc(procs, "sim-robot", "--controller", "hrsf-rl", "--qtable", qt, "--ticks", str(ticks),
                    "--robot-id", "1-3", *can)
    bridges = [lcn_proc(procs, "bridge", "--controller", "hrsf-rl", "--qtable", qt, "--robot-id", str(k),
                        "--ticks", str(ticks), *can) for k in (1, 2, 3)]
    check_walk_through(body, bridges, sc, ticks, [1, 2, 3])


def test_sim_robot_bad_options_are_one_line_and_exit_2(capsys):
    for args, words in (
        (["--ticks", "10"], "--serial-port URL"),
        (["--serial-port", "loop://", "--can-interface", "virtual"], "not both"),
        (["--robot-id", "1-3", "--serial-port", "loop://", "--serial-port", "loop://"],
         "2 --serial-port(s) for 3 robot id(s)"),
        (["--robot-id", "1-2", "--serial-port", "loop://", "--mute", "3:10-20"], "robot 3 is not a body here"),
        (["--robot-id", "1-2", "--serial-port", "loop://", "--mute", "2:x"], "write ID:FROM-TO"),
        (["--robot-id", "1-2", "--serial-port", "loop://", "--mute", "2:0-5"], "from 1"),
        (["--robot-id", "9", "--serial-port", "loop://"], "the swarm has 8 robot(s)"),
        (["--robot-id", "x", "--can-interface", "virtual"], "--robot-id 'x'"),
        (["--serial-port", "loop://", "--can-bitrate", "5"], "--can-bitrate is a CAN option"),
        (["--can-interface", "virtual", "--baud", "9600"], "--baud is a serial-line option"),
        (["--serial-port", "loop://", "--deadline-ms", "0"], "--deadline-ms"),
        (["--serial-port", "loop://", "--qtable", "tables/hrsf-rl/hrsf-rl.qt"], "--qtable is for the learning controllers"),
        (["--serial-port", "/dev/no-such-robot"], "/dev/no-such-robot"),
    ):
        rc = cli.main(["sim-robot", *args])
        out, err = capsys.readouterr()
        assert rc == 2 and out == "", (args, out, err)
        line = one_line(err)
        assert line.startswith("lcn sim-robot: error: ") and words in line, line


def test_sim_robot_gives_up_in_one_line_when_no_brain_answers(capsys):
    rc = cli.main(["sim-robot", "--ticks", "5", "--robots", "2", "--can-interface", "virtual", "--hold-timeout", "0.5",
                   "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert one_line(err) == ("lcn sim-robot: error: sim bodies: no DRIVE from the brain(s) of robot(s) 1 in 0.5 s: "
                             "is each one started, with its robot id, on the same line or bus?")


def test_bodies_with_the_others_in_process_give_the_in_process_run():
    """SimBodies(remote=...): robots 2 and 4 behind bridges, the rest simulated here: the same run."""
    sc = scenario("lrsf-rl", robots=5, ticks=200)
    ch = f"bridge-{uuid.uuid4().hex}"
    bodies, bridges, got = run_with_threads(sc, [open_can("virtual", ch) for _ in range(2)],
                                            [TransportLink(open_can("virtual", ch))], shared=True, remote=[1, 3])
    assert_same_run(sc, got)
    assert [r["robot"] for r in bodies.body_summary()["per_robot"]] == [2, 4]
    assert all(b.stats.answered == sc.ticks for b in bridges)


# -- dry run ----------------------------------------------------------------------------------


class RecordingBodies(SimBodies):
    """SimBodies that keep what robot 1's board read each tick."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.readings: dict[int, dict[str, int]] = {}

    def sense(self):
        f = super().sense()
        x, y, h = f.pose[0]
        (a, b, c), k = f.floor[0:3], f.nb_start[0]
        self.readings[self.clock.tick] = {
            "A": a, "B": b, "C": c, "obst": f.obstacle[0], "x": x, "y": y, "hdg": h, "n": f.cluster_size[0],
            "cov": f.coverage(0), "nb": ",".join(str(d) for d in f.nb_dist[k:k + f.nb_count[0]]) or "-"}
        return f


def parse_tick(line: str) -> tuple[int, dict[str, str], dict[str, int]]:
    readings, _, command = line.partition(" -> ")
    fields = dict(kv.split("=") for kv in readings.split())
    return int(fields.pop("t")), fields, {k: int(v) for k, v in (kv.split("=") for kv in command.split())}


def test_dry_run_prints_the_simulators_readings_and_sends_nothing(procs):
    sc = scenario("lrsf-hardcoded", robots=1, ticks=20)
    path, master = pty_pair()
    p = lcn_bridge(procs, sc, 1, "--serial-port", path, extra=("--dry-run", "--ticks", "20"), quiet=False)
    first = p.stdout.readline()  # the bridge has the port open: start streaming
    assert "dry run, sending nothing" in first, first + p.stderr.read()
    bodies = RecordingBodies(sc, [serial_link(master)], deadline_ms=30, hold_ms=0)
    try:
        bodies.run(record_every=50)
    finally:
        bodies.close()
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    lines = [ln for ln in out.splitlines() if ln.startswith("t=")]
    assert len(lines) == 20, out
    for line in lines:
        t, fields, command = parse_tick(line)
        want = bodies.readings[t]
        assert fields == {k: str(v) for k, v in want.items()}, (t, line)
        assert set(command) == {"v", "w", "led", "state"}
    # What it would have sent at tick 0 is the in-process robot's first command.
    sim = Simulation(sc)
    sim.step()
    t0 = parse_tick(lines[0])
    assert t0[0] == 0 and (t0[2]["v"], t0[2]["w"], t0[2]["led"]) == (sim.cmd_v[0], sim.cmd_w[0], sim.cmd_led[0])
    assert bodies.loops[0].link.decoder.frames == 0  # nothing came back to the robot
    assert bodies.body_summary()["missed"] == 20  # its watchdog stopped it every tick
    last = out.splitlines()[-1]
    assert "0 out (dry run: 20 DRIVE(s) not sent)" in last
    assert "20 tick(s) stepped, none answered (dry run)" in last and "answered in" not in last, last


# -- a silent robot, a cut line, bad options ----------------------------------------------------


def one_line(err: str) -> str:
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.slow
def test_a_robot_that_never_streams_is_one_line_and_exit_1(procs):
    sc = scenario(robots=1)
    path, master = pty_pair()
    try:
        p = lcn_bridge(procs, sc, 1, "--serial-port", path, extra=("--wait", "0.5"))
        out, err = p.communicate(timeout=30)
    finally:
        master.close()
    assert p.returncode == 1
    line = one_line(err)
    assert line.startswith("lcn bridge: robot 1 silent: nothing received in 0.5 s on serial:"), line
    assert "0 tick(s) answered" in out and "the robot fell silent" in out


def drive_for(procs: list, ticks: int, *extra: str) -> tuple[subprocess.Popen, SimBodies]:
    """One lcn bridge driving one body over a pty for `ticks` ticks; the line is still open."""
    sc = scenario(robots=1)
    path, master = pty_pair()
    p = lcn_bridge(procs, sc, 1, "--serial-port", path, extra=("--deadline-ms", "5000", *extra))
    bodies = SimBodies(sc, [serial_link(master)])
    for _ in range(ticks):
        bodies.step()
    return p, bodies


@pytest.mark.slow
def test_a_robot_that_falls_silent_mid_run_is_one_line_and_exit_1(procs):
    p, bodies = drive_for(procs, 40, "--silence", "1")
    try:
        out, err = p.communicate(timeout=30)  # the line stays open, nothing more comes
    finally:
        bodies.close()
    assert p.returncode == 1
    line = one_line(err)
    assert line.startswith("lcn bridge: robot 1 silent: no frame for 1 s after tick 39 on serial:"), line
    assert "40 tick(s) answered" in out and "ticks 0..39" in out


def test_a_cut_line_is_one_line_and_exit_1(procs):
    p, bodies = drive_for(procs, 25)
    bodies.close()  # the pty's master goes away: the bridge's reads fail
    out, err = p.communicate(timeout=30)
    assert p.returncode == 1
    line = one_line(err)
    assert line.startswith("lcn bridge: robot 1: link lost after tick 24: serial "), line
    assert "line cut" in line and "25 tick(s) answered" in out and "the line was cut" in out
    assert "0 late (> 5,000 ms)" in out  # the deadline it was given (--deadline-ms 5000)


def test_a_line_cut_before_any_sync_says_so_not_tick_minus_one(procs):
    sc = scenario(robots=1)
    path, master = pty_pair()
    p = lcn_bridge(procs, sc, 1, "--serial-port", path, quiet=False)
    started = p.stdout.readline()  # printed once its port is open
    assert "waiting for the robot's frames" in started, started
    master.close()  # the line goes away before the robot sent anything
    out, err = p.communicate(timeout=30)
    assert p.returncode == 1
    line = one_line(err)
    assert line.startswith("lcn bridge: robot 1: link lost before its first SYNC: serial "), line
    assert "tick -1" not in out + err


@pytest.mark.parametrize("args, words", [
    (["--robot-id", "0", "--serial-port", "loop://"], ["--robot-id 0", "1..127"]),
    (["--robot-id", "9", "--serial-port", "loop://"], ["--robot-id 9", "8 robot(s)"]),
    (["--robot-id", "3", "--robots", "2", "--serial-port", "loop://"], ["--robot-id 3", "2 robot(s)"]),
    (["--robot-id", "1"], ["--serial-port URL", "--can-interface NAME"]),
    (["--serial-port", "loop://"], ["--robot-id 3", "--robot-ids 1-8"]),
    (["--robot-id", "1", "--robot-ids", "1-2", "--serial-port", "loop://"], ["not allowed with argument --robot-id"]),
    (["--robot-ids", "1-9", "--serial-port", "loop://"], ["--robot-ids 1-9", "8 robot(s)"]),
    (["--robot-ids", "2,2", "--serial-port", "loop://"], ["--robot-ids '2,2'", "twice"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--can-interface", "virtual"], ["not both"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--can-channel", "can0"], ["--can-channel is a CAN option"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--ticks", "0"], ["--ticks"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--silence", "0"], ["--silence"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--deadline-ms", "inf"], ["'--deadline-ms' must be a finite", "inf"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--wait", "nan"], ["'--wait' must be a finite", "nan"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--silence", "1e400"], ["'--silence' must be a finite"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--qtable", "tables/hrsf-rl/hrsf-rl.qt"],
     ["--qtable is for the learning controllers"]),
    (["--robot-id", "1", "--serial-port", "/dev/no-such-robot"], ["/dev/no-such-robot", "cannot open"]),
    (["--robot-id", "1", "--serial-port", "loop://", "--baud", "-5"], ["--baud"]),
])
def test_bad_options_are_one_line_and_exit_2(capsys, args, words):
    rc = cli.main(["bridge", "--controller", "hrsf-hardcoded", *args])
    out, err = capsys.readouterr()
    assert rc == 2
    line = one_line(err)
    assert line.startswith("lcn bridge: error: "), line
    for w in words:
        assert w in line, line
    assert out == ""


def test_a_table_for_another_controller_is_refused_in_one_line(capsys):
    rc = cli.main(["bridge", "--controller", "lrsf-rl", "--robot-id", "1", "--serial-port", "loop://",
                   "--qtable", str(TABLES["hrsf-rl"])])
    _, err = capsys.readouterr()
    assert rc == 2 and "hrsf-rl" in one_line(err)


def test_a_node_says_why_it_booted_more_than_once():
    """`lcn node` prints boots as power-on + the plant's resets (the plant resets every node at the start
    of a run), not a bare "2 boot(s)"."""
    from hal import wire
    from simhost.node import NodeRunner

    runner = NodeRunner(1, "hrsf-hardcoded", lambda can_id, data: None)
    assert runner.boots_line() == "1 boot(s) (power-on)"
    buf = bytearray(8)
    n = wire.encode(wire.M_NMT, [wire.NMT_RESET_NODE, 0], buf)
    runner.handle(wire.can_id(wire.NMT, 0), bytes(buf[:n]))  # what a plant sends first
    assert runner.boots == 2 and runner.plant_resets == 1
    assert runner.boots_line() == ("2 boot(s) (power-on + 1 reset(s) by the plant, which resets every node as a run "
                                   "starts and when one rejoins)")
    runner.reset()  # lcn node --stay, between two runs
    assert runner.boots_line().startswith("3 boot(s) (power-on + 1 reset(s) by the plant")
    assert runner.boots_line().endswith(" + 1 reset(s) between runs (--stay))")


def test_a_bridge_that_answered_nothing_times_nothing():
    """No SYNC answered: the summary says none was timed, not "response mean 0.00 ms"."""
    idle = BridgeStats(deadline_ms=1000.0, wall_s=0.3, end="cut").line()
    assert idle.startswith("0 tick(s) answered in 0.3 s; response none timed; 0 late (> 1,000 ms), ") and "0.00" not in idle
    one = BridgeStats(answered=1, response_ms_sum=0.5, response_ms_max=0.5, first_tick=0, last_tick=0, wall_s=1.0).line()
    assert "response mean 0.50 ms, max 0.50 ms; " in one
    dry = BridgeStats(dry_run=True).line()
    assert "none answered (dry run) in 0.0 s; step none timed; " in dry


def test_a_bridge_has_a_radio_only_when_its_body_has_one():
    """Without --radio a talking controller's require_radio refuses at boot (nobody would carry its
    messages); with it the HAL has the radio."""
    from hal.contract import require_radio
    from hal.errors import CapabilityError
    bus = open_can("virtual", f"bridge-{uuid.uuid4().hex}")
    try:
        bridge = Bridge(bus, scenario(robots=2), 1)
        assert not bridge.runner.hal.has_radio
        with pytest.raises(CapabilityError):
            require_radio(bridge.runner.hal, "radio-chat")
        assert Bridge(bus, scenario(robots=2), 2, radio=True).runner.hal.has_radio
    finally:
        bus.close()


@pytest.fixture
def chat(monkeypatch):
    from tests.test_hil_radio import Chat
    import firmware
    monkeypatch.setitem(firmware.CONTROLLERS, Chat.NAME, Chat)


@pytest.mark.parametrize("radio", [{}, pytest.param({"radio_loss": 0.1, "radio_latency_ticks": 1}, id="loss0.1-latency1")])
def test_talking_bridges_on_a_virtual_can_bus_carry_the_messages_bit_for_bit(chat, radio):
    """A crowd that talks (tests/mpy/radio_chat.py): the bodies' radio is the simulator's, the
    brains send and hear through hal.ports.remote's MSG_TX / MSG_FROM + MSG_RX; robots 2 and 4 are
    behind bridges, the others talk to them from in process."""
    from tests.test_hil_radio import crowd
    sc = crowd(robots=5, ticks=60, **radio)
    ch = f"bridge-{uuid.uuid4().hex}"
    bodies, bridges, got = run_with_threads(sc, [open_can("virtual", ch) for _ in range(2)],
                                            [TransportLink(open_can("virtual", ch))], shared=True, remote=[1, 3],
                                            radio=True)
    expected = Simulation(sc)
    assert got.trace_sha256 == expected.run(record_every=50).trace_sha256
    for b, k in zip(bridges, (1, 3)):
        live = expected.controllers[k]
        ctrl = b.runner.controller
        assert (ctrl.heard, ctrl.mix, ctrl.refused) == (live.heard, live.mix, live.refused) and ctrl.heard > 0
        assert b.stats.malformed == 0
    assert all(loop.radio_sent > 0 and loop.radio_forwarded > 0 for loop in bodies.loops)


def test_talking_bridges_over_pty_pairs_carry_the_messages_bit_for_bit(chat):
    from tests.test_hil_radio import crowd
    sc = crowd(robots=3, ticks=40, radio_loss=0.1)
    pairs = [pty_pair() for _ in range(sc.robots)]
    bodies, bridges, got = run_with_threads(sc, [open_serial(path, reopen_s=None) for path, _ in pairs],
                                            [serial_link(master) for _, master in pairs], shared=False, radio=True)
    assert got.trace_sha256 == Simulation(sc).run(record_every=50).trace_sha256
    assert all(b.stats.answered == sc.ticks and b.stats.malformed == 0 for b in bridges)
    assert all(loop.radio_forwarded > 0 for loop in bodies.loops)


# -- many robots on one line: lcn bridge --robot-ids ----------------------------------------------


def run_one_bridge(sc, bridge_transport, link, mute=None, ticks=None):
    """ONE Bridge for every robot of `sc` (a thread), the bodies here on one shared link."""
    store = table(sc.controller)
    bridge = Bridge(bridge_transport, sc, list(range(1, sc.robots + 1)), store, deadline_s=5.0)
    th = threading.Thread(target=bridge.run, kwargs={"ticks": ticks or sc.ticks, "wait_s": 30.0, "silence_s": 30.0},
                          daemon=True)
    th.start()
    bodies = SimBodies(sc, [link], shared=True, stores=store or None, mute=mute)
    try:
        result = bodies.run(record_every=50)
    finally:
        th.join(30)
        bodies.close()
        bridge_transport.close()
    return bodies, bridge, result


def test_one_bridge_drives_eight_bodies_on_one_virtual_can_bus_bit_for_bit():
    sc = scenario("lrsf-rl", robots=8, ticks=200)
    ch = f"bridge-{uuid.uuid4().hex}"
    bodies, bridge, got = run_one_bridge(sc, open_can("virtual", ch), TransportLink(open_can("virtual", ch)))
    assert_same_run(sc, got)
    st = bridge.stats
    assert st.end == "ticks" and st.answered == 8 * sc.ticks and (st.first_tick, st.last_tick) == (0, sc.ticks - 1)
    assert st.incomplete == st.skipped == st.malformed == st.link_errors == 0 and not st.other_nodes
    assert [r.robot for r in st.robots] == list(range(1, 9))
    assert all(r.answered == sc.ticks and r.dropouts == r.rejoins == 0 for r in st.robots)
    assert bodies.body_summary()["missed"] == 0
    # Every robot's frames a tick: FLOOR, POSE, TRACK, its NEIGHBORS frames and its own SYNC in; DRIVE
    # out, and the nodes' HEARTBEAT(running) every 30 steps.
    ld = st.load
    assert ld is not None and ld.frames_in == st.frames_in / sc.ticks >= 8 * 5
    assert 8 < ld.frames_out == st.frames_out / sc.ticks < 8 * (1 + 1 / 20)
    # serial: n + 6 bytes a frame; FLOOR 8, POSE 7, TRACK 5, SYNC 4 data bytes, every NEIGHBORS frame 7
    assert ld.serial_in == pytest.approx(6 * ld.frames_in + (8 + 7 + 5 + 4) * 8 + 7 * (ld.frames_in - 8 * 4))
    assert "line per tick: " in st.line() and "bits (CAN, stuffed)" in st.line()


def test_a_muted_body_is_stopped_by_its_watchdog_and_rejoins_the_others_unaffected(caplog):
    """Body 3 says nothing over ticks 60..89 (a robot dropping out): its watchdog stops it every one of
    those ticks, the bridge counts one dropout and one rejoin for robot 3 alone, answers the seven
    others every tick, and robot 3 is answered again from tick 90."""
    sc = scenario("hrsf-hardcoded", robots=8, ticks=150)
    ch = f"bridge-{uuid.uuid4().hex}"
    with caplog.at_level("WARNING", logger="lcn.bridge"):
        bodies, bridge, _ = run_one_bridge(sc, open_can("virtual", ch), TransportLink(open_can("virtual", ch)),
                                           mute=[(2, 60, 89)])
    per = {r["robot"]: r for r in bodies.body_summary()["per_robot"]}
    assert per[3]["missed"] == per[3]["muted"] == 30 and per[3]["answered"] == sc.ticks - 30
    assert all(per[k]["missed"] == 0 and per[k]["answered"] == sc.ticks for k in per if k != 3)
    st = bridge.stats
    r3 = st.robots[2]
    assert (r3.answered, r3.skipped, r3.dropouts, r3.rejoins, r3.last_tick) == (sc.ticks - 30, 30, 1, 1, sc.ticks - 1)
    assert all((r.answered, r.skipped, r.dropouts) == (sc.ticks, 0, 0) for r in st.robots if r.robot != 3)
    assert st.end == "ticks" and st.incomplete == st.malformed == 0
    assert "dropped out: robot 3 (1x, back 1x)" in st.line()
    assert "robot 3: 120 answered, ticks 0..149;" in r3.line() and "30 skipped, 1 dropout(s), 1 rejoin(s)" in r3.line()
    said = [r.getMessage() for r in caplog.records]
    assert said == ["robot 3 missed tick(s) 60..89 (its watchdog stopped it)", "robot 3 back at tick 90"], said


def test_a_broadcast_sync_ends_the_tick_of_every_robot_and_another_robots_sync_is_not_ours():
    """A body flashed before addressed SYNCs sends the broadcast SYNC (0x080): the bridge steps every robot
    whose readings are in. A LinkHal fed robot 5's own SYNC (0x085) ignores it; its own (0x082) is its tick."""
    from hal import wire
    from hal.link import LinkHal
    from hal.tracklink import EV_NONE, EV_SYNC

    buf = bytearray(8)

    def frame(msg, values, node):
        n = wire.encode(msg, values, buf)
        return wire.can_id(wire.base_of(msg), node), bytes(buf[:n])

    hal = LinkHal(2)
    for node, tick, ev in ((5, 7, EV_NONE), (2, 7, EV_SYNC), (0, 8, EV_SYNC)):
        can_id, data = frame(wire.M_SYNC, [tick], node)
        assert hal.feed(can_id, data, len(data)) == ev and hal.sync_tick == (-1 if ev == EV_NONE else tick)
    assert hal.bad_frames == 0

    ch = f"bridge-{uuid.uuid4().hex}"
    body, brain = open_can("virtual", ch), open_can("virtual", ch)
    try:
        bridge = Bridge(brain, scenario(robots=3), [1, 3], deadline_s=5.0)
        for node in (1, 3):
            for msg, values in ((wire.M_FLOOR, [0, 500, 500, 500, 0]), (wire.M_POSE, [0, 400, 400, 0]),
                                (wire.M_TRACK, [0, 1, 128]), (wire.M_NEIGHBORS, [0, 0, 0, 0, 0])):
                body.send(*frame(msg, values, node))
        body.send(*frame(wire.M_SYNC, [0], 0))
        st = bridge.run(ticks=1, wait_s=5.0, silence_s=1.0)
        drives = sorted(f[0] for f in iter(lambda: body.recv(0.5), None) if f[0] & 0x780 == wire.DRIVE)
    finally:
        body.close()
        brain.close()
    assert st.end == "ticks" and [r.answered for r in st.robots] == [1, 1] and st.malformed == 0
    assert drives == [wire.DRIVE + 1, wire.DRIVE + 3]


@pytest.mark.slow  # an lcn bridge process for eight robots over one pty: ~3 s on 2 busy cores
def test_one_lcn_bridge_process_drives_eight_bodies_on_one_pty_line_bit_for_bit(procs):
    sc = scenario("hrsf-rl", robots=8, ticks=200)
    path, master = pty_pair()
    p = lcn_bridge(procs, sc, "1-8", "--serial-port", path, extra=("--ticks", str(sc.ticks), "--deadline-ms", "5000"))
    bodies = SimBodies(sc, [serial_link(master)], shared=True, stores=table(sc.controller))
    try:
        got = bodies.run(record_every=50)
    finally:
        bodies.close()
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"lcn bridge: robots 1..8 (hrsf-rl) on serial:{path}: 1,600 robot-tick(s) of 8 robots "
                               f"answered"), lines[0]
    assert "0 incomplete" in lines[0] and "0 malformed" in lines[0] and "B in, " in lines[0], lines[0]
    assert [ln.split(":")[1].strip() for ln in lines[1:]] == [f"robot {k}" for k in range(1, 9)], lines
    assert all(f"200 answered, ticks 0..199;" in ln and "0 dropout(s)" in ln for ln in lines[1:]), lines
    assert_same_run(sc, got)
    assert bodies.body_summary()["missed"] == 0


@pytest.mark.slow  # half a second of robot 1 alone, then the line's silence: ~1 s
def test_a_robot_silent_while_the_others_stream_drops_out_and_is_taken_back(caplog):
    """Robots 1 and 2 on one bus; robot 2's body falls silent for longer than --silence while robot 1 streams:
    robot 2 is counted as one dropout (logged once), robot 1 is answered throughout, and robot 2's next
    tick is answered again (one rejoin, its missed ticks skipped, not a second dropout)."""
    import time
    from hal import wire

    buf = bytearray(8)

    def tick(bus, node, t):
        for msg, values in ((wire.M_FLOOR, [t & 255, 500, 500, 500, 0]), (wire.M_POSE, [t & 255, 400, 400, 0]),
                            (wire.M_TRACK, [t & 255, 1, 128]), (wire.M_NEIGHBORS, [t & 255, 0, 0, 0, 0]),
                            (wire.M_SYNC, [t])):
            n = wire.encode(msg, values, buf)
            bus.send(wire.can_id(wire.base_of(msg), node), bytes(buf[:n]))  # SYNC too: robot `node`'s own

    ch = f"bridge-{uuid.uuid4().hex}"
    body, brain = open_can("virtual", ch), open_can("virtual", ch)
    bridge = Bridge(brain, scenario(robots=2), [1, 2], deadline_s=5.0)
    th = threading.Thread(target=bridge.run, kwargs={"wait_s": 5.0, "silence_s": 0.2}, daemon=True)
    try:
        with caplog.at_level("WARNING", logger="lcn.bridge"):
            th.start()
            tick(body, 1, 0)
            tick(body, 2, 0)
            for t in range(1, 11):  # 0.5 s of robot 1 alone
                time.sleep(0.05)
                tick(body, 1, t)
            tick(body, 2, 10)
            th.join(10)
    finally:
        body.close()
        brain.close()
    r1, r2 = bridge.stats.robots
    assert (r1.answered, r1.dropouts, r1.skipped) == (11, 0, 0)
    assert (r2.answered, r2.skipped, r2.dropouts, r2.rejoins, r2.silent) == (2, 9, 1, 1, False)
    said = [r.getMessage() for r in caplog.records]
    assert said == ["robot 2 silent for 0.2s after tick 0 (its watchdog stops it); answering the others",
                    "robot 2 back at tick 10"], said
    assert bridge.stats.end == "silent"


@pytest.mark.slow  # three processes (a null modem, eight bodies, one bridge for all): ~4 s on 2 busy cores
def test_readme_many_robots_on_one_serial_line_with_a_muted_body(procs):
    """The README's --robot-ids walk-through: lcn serial-pair, lcn sim-robot --robot-id 1-8 --mute 3:200-239 on
    that one line, one lcn bridge --robot-ids 1-8: robot 3 drops out for 40 ticks and comes back, the others
    are answered every tick, and both commands say so as the README shows."""
    ticks = 300
    pair = lcn_proc(procs, "serial-pair", "--port", "0")
    url = served_at(pair, "lcn serial-pair: null modem on ").split()[5].rstrip(":")
    body = lcn_proc(procs, "sim-robot", "--ticks", str(ticks), "--robot-id", "1-8", "--mute", "3:200-239",
                    "--serial-port", url)
    bridge = lcn_proc(procs, "bridge", "--controller", "hrsf-hardcoded", "--robot-ids", "1-8", "--ticks", str(ticks),
                      "--serial-port", url)
    out, err = bridge.communicate(timeout=120)
    assert bridge.returncode == 0, out + err
    assert err.splitlines() == ["lcn bridge: robot 3 missed tick(s) 200..239 (its watchdog stopped it)",
                                "lcn bridge: robot 3 back at tick 240"], err
    lines = out.splitlines()
    assert "2,360 robot-tick(s) of 8 robots answered" in lines[1] and "40 skipped" in lines[1], lines[1]
    assert "dropped out: robot 3 (1x, back 1x); --ticks 300 reached" in lines[1], lines[1]
    assert "robot 3: 260 answered, ticks 0..299;" in lines[4] and "40 skipped, 1 dropout(s), 1 rejoin(s)" in lines[4]
    assert all("300 answered" in ln and "0 dropout(s)" in ln for k, ln in enumerate(lines[2:]) if k != 2), lines
    bout, berr = body.communicate(timeout=120)
    assert body.returncode == 1, bout + berr  # not the in-process run: body 3 missed its muted ticks
    assert "robot 3: 260 DRIVE(s) in time, 40 missed (watchdog stop) (40 of them muted)" in bout, bout
    assert bout.count(f"{ticks} DRIVE(s) in time, 0 missed") == 7, bout
    pair.terminate()
    pair.communicate(timeout=30)
