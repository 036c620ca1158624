"""Mixed swarms (simhost.mixed, lcn run --physical): physical robots following reported poses among
simulated ones; the stand-in bodies (in process, and `lcn stand-in` across a socketcand hub)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from simhost.mixed import LOST_STATE, StandIn, UdpPoseInput, attach, parse_ids, pose_line
from simhost.plant import BusPlant
from simhost.scenario import load_scenario
from simhost.sim import Simulation
from simhost.socketcand import SocketcandHub
from simhost.transport import open_can
from tools import cli
from tools.stats import welch

ROOT = Path(__file__).resolve().parents[1]
PHYSICAL = [2, 4]  # robots 3 and 5


def mixed_run(sc, source=None, host=None, **kw):
    sim = Simulation(sc) if host is None else host
    bodies = attach(sim, PHYSICAL, source or StandIn(sc, PHYSICAL), **kw)
    return sim.run(record_every=50), bodies


def test_physical_robots_without_noise_give_the_all_simulated_trace():
    """No noise, no jitter: the stand-in's physical robots move exactly as simulated ones would (no
    contact between a physical and a simulated robot in this run), so the mixed run has the
    all-simulated trace. A pose rounded, a tick late or a command lost would change it; 0.5 mm of
    pose noise does."""
    sc = load_scenario(None).with_overrides(ticks=600)
    want = Simulation(sc).run(record_every=50).trace_sha256
    got, bodies = mixed_run(sc)
    assert got.trace_sha256 == want
    assert bodies.summary()["late_poses"] == 0 and bodies.reports == [600, 600]
    noisy, _ = mixed_run(sc, StandIn(sc, PHYSICAL, noise_mm=0.5))
    assert noisy.trace_sha256 != want


@pytest.mark.slow
@pytest.mark.parametrize("link", ["can", "serial"])
def test_the_mixed_run_across_a_line_is_the_in_process_one(link):
    """The same over the virtual CAN bus and a pty line (the nodes answering DRIVE, the poses put
    into the plant's world): the all-simulated trace again, no deadline missed."""
    from simhost.links import LinkOptions, open_host

    sc = load_scenario(None).with_overrides(ticks=600)
    want = Simulation(sc).run(record_every=50).trace_sha256
    with open_host(link, sc, LinkOptions()) as host:
        plant = host.simulation(None)
        result, bodies = mixed_run(sc, host=plant)
        host.finish(plant)
    assert result.trace_sha256 == want and bodies.summary()["late_poses"] == 0
    assert plant.link_summary(result.wall_s)["missed_deadlines"] == 0


def test_a_physical_robot_is_a_body_the_simulated_ones_see_and_bump_into():
    """A physical robot parked (its pose never changes) in a simulated robot's path: the simulated
    robots' sensors see it (NEIGHBORS distances) and its body stops them (they never pass through)."""
    sc = load_scenario(None).with_overrides(ticks=1, robots=2)
    sim = Simulation(sc)

    class Parked:
        def drive(self, *a):
            pass

        def poses(self, tick, wanted, deadline_s):
            return {0: (300.0, 300.0, 0.0)}

        def close(self):
            pass

    attach(sim, [0], Parked())
    body = sim.world.bodies[1]
    body.position = (330.0, 300.0)  # robot 2, 30 mm east of the parked robot 1, facing it
    body.angle = np.pi
    sim.world.controls[1].position = body.position
    sim.world.controls[1].angle = body.angle
    sim.world.refresh()
    frame = sim.sense()
    assert frame.nb_count[1] == 1 and frame.nb_dist[frame.nb_start[1]] == 30
    for _ in range(60):  # two seconds at full speed west, into robot 1
        sim.cmd_v[1] = int(sc.v_limit_mm_s)
        sim.act()
    x0, x1 = sim.world.xy[0, 0], sim.world.xy[1, 0]
    assert x0 == pytest.approx(300.0, abs=1e-6)  # not pushed
    assert x1 - x0 >= 2 * sc.robot_radius_mm - 1.0  # stopped at its rim, not through it


class Dropping(StandIn):
    """The stand-in with robot 3's poses missing over ticks first..last (a robot out of the camera)."""

    def __init__(self, sc, first, last):
        super().__init__(sc, PHYSICAL)
        self.first, self.last = first, last

    def poses(self, tick, wanted, deadline_s):
        got = super().poses(tick, wanted, deadline_s)
        if self.first <= tick <= self.last:
            got.pop(2, None)
        return got


def test_a_lost_physical_robot_is_frozen_counted_and_marked_in_the_trace_then_rejoins():
    sc = load_scenario(None).with_overrides(ticks=400)
    result, bodies = mixed_run(sc, Dropping(sc, 101, 220))
    s = bodies.summary()
    r3 = s["per_robot"][0]
    assert r3["late"] == 120 and r3["lost_events"] == 1 and r3["lost_spans"] == [[103, 220]]
    assert r3["lost_ticks"] == 118 and not r3["lost_at_end"] and s["per_robot"][1]["late"] == 0
    rows = {int(t): i for i, t in enumerate(result.tick)}
    frozen = [rows[t] for t in (150, 200)]
    assert result.x[frozen[0], 2] == result.x[frozen[1], 2] and result.y[frozen[0], 2] == result.y[frozen[1], 2]
    assert all(result.state[rows[t], 2] == LOST_STATE for t in (150, 200))
    assert result.state[rows[300], 2] != LOST_STATE and result.state[rows[150], 4] != LOST_STATE
    assert result.x[rows[300], 2] != result.x[rows[200], 2]  # it moves again: it rejoined


def test_udp_pose_input_takes_the_tick_asked_counts_bad_and_stale_lines_and_waits_no_longer_than_its_deadline():
    inp = UdpPoseInput("127.0.0.1", 0)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        lines = pose_line(7, 3, (1.5, 2.25, 0.1)) + pose_line(6, 5, (9.0, 9.0, 0.0)) + "7 5 nan 1 1\nhello\n"
        out.sendto(lines.encode(), inp.address)
        got = inp.poses(7, [2, 4], 0.2)
        assert got == {2: (1.5, 2.25, 0.1)}  # robot 5 only had a stale pose (tick 6) and a bad one
        assert inp.bad == 2 and inp.stale == 1 and inp.lines == 2
        t0 = time.monotonic()
        assert inp.poses(8, [2], 0.05) == {}
        assert time.monotonic() - t0 < 1.0
    finally:
        out.close()
        inp.close()


def test_physical_ids_parse_and_refuse_in_one_line():
    assert parse_ids("3,5", 8) == [2, 4] and parse_ids("2-4,7", 8) == [1, 2, 3, 6]
    for text, words in (("x", "want robot ids"), ("9", "1..8"), ("1-8", "leaves nothing to simulate"), ("5-3", "want")):
        with pytest.raises(Exception) as exc:
            parse_ids(text, 8)
        assert words in str(exc.value) and "\n" not in str(exc.value)


def test_lcn_run_physical_stand_in_writes_the_physical_section(tmp_path, capsys):
    rc = cli.main(["run", "--physical", "3,5", "--stand-in", "--jitter-ms", "5", "--pose-deadline-ms", "4",
                   "--ticks", "200", "--no-png", "--quiet", "--out", str(tmp_path / "r")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())["physical"]
    assert s["robots"] == [3, 5] and s["late_poses"] > 0 and s["deadline_s"] == 0.004
    assert f"{s['late_poses']:,} late (over 4 ms)" in out


def test_lcn_run_mixed_options_refused_in_one_line(capsys):
    for args, words in (
        (["--pose-udp", "29545"], "--pose-udp needs --physical IDS"),
        (["--physical", "3,5", "--noise-mm", "1"], "--noise-mm is the in-process stand-in's"),
        (["--physical", "3,5", "--stand-in", "--pose-udp", "1"], "give one of them"),
        (["--physical", "9"], "robot ids are 1..8"),
        (["--physical", "3", "--pose-udp", "x:y"], "want HOST:PORT"),
        (["--physical", "3", "--stand-in", "--jitter-ms", "-1"], "--jitter-ms: 0..1000"),
        (["--physical", "3", "--pose-lost-after", "0"], "--pose-lost-after"),
    ):
        rc = cli.main(["run", "--ticks", "5", "--no-png", "--quiet", *args])
        out, err = capsys.readouterr()
        assert rc == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("lcn run: error:") and words in lines[0], (args, err)


@pytest.mark.slow
@pytest.mark.hil
def test_lcn_stand_in_across_the_socketcand_hub_gives_the_in_process_mixed_trace():
    """Across processes: the nodes (`lcn node`), the stand-in bodies (`lcn stand-in`, reading the
    DRIVE and POSE frames off the hub, sending poses to the plant's UDP tracker input) and the
    plant here give the trace of the same mixed run in process: the line adds nothing."""
    sc = load_scenario(None).with_overrides(ticks=500)
    want, _ = mixed_run(sc)
    with SocketcandHub() as hub:
        inp = UdpPoseInput("127.0.0.1", 0)
        common = ["--can-interface", "socketcand", "--can-option", f"port={hub.port}"]
        procs = [subprocess.Popen([sys.executable, "-m", "tools.cli", *args, *common], cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
                 for args in (["node", "--node-id", "1-8", "--controller", sc.controller, "--quiet", "--timeout", "120"],
                              ["stand-in", "--physical", "3,5", "--pose-udp", f"127.0.0.1:{inp.address[1]}",
                               "--idle-timeout", "120"])]
        try:
            plant = BusPlant(sc, open_can("socketcand", "can0", host="127.0.0.1", port=hub.port, tcp_tune=True),
                             deadline_s=5.0, boot_timeout_s=60.0)
            try:
                result, bodies = mixed_run(sc, inp, host=plant, deadline_s=5.0, start_s=60.0)
                plant.finish()
            finally:
                plant.close()
                inp.close()
            outs = [p.communicate(timeout=60) for p in procs]
        finally:
            for p in procs:
                p.kill()
    assert all(p.returncode == 0 for p in procs), [o[1][-400:] for o in outs]
    assert "1,000 DRIVE(s) taken, 1,000 pose(s) sent; stopped by the plant" in outs[1][0]
    assert bodies.summary()["late_poses"] == 0
    assert result.trace_sha256 == want.trace_sha256


def test_follow_mode_bodies_on_the_virtual_bus_give_the_in_process_stand_in_trace():
    """Robots 3 and 5 as bodies running the loop a real robot of a mixed run runs
    (hal.ports.remote.FollowLoop, hosted by simhost.stand_in.StandInLoop in a thread): on a
    python-can virtual bus they take their nodes' DRIVE frames off the bus and their poses reach the
    plant over the UDP tracker input; the run is the in-process `--stand-in` run bit for bit, every
    DRIVE applied in time (a DRIVE dropped or applied a tick late would change the hash)."""
    import threading

    from simhost.links import LinkOptions, open_host
    from simhost.stand_in import StandInLoop

    sc = load_scenario(None).with_overrides(ticks=150)
    want, _ = mixed_run(sc)
    channel = "lcn-follow-test"
    inp = UdpPoseInput("127.0.0.1", 0)
    loop = StandInLoop(sc, PHYSICAL, open_can("virtual", channel), inp.address, timeout_s=20.0)
    why = []
    body = threading.Thread(target=lambda: why.append(loop.run()), daemon=True)
    body.start()
    try:
        with open_host("can", sc, LinkOptions(can_channel=channel)) as host:
            plant = host.simulation(None)
            result, bodies = mixed_run(sc, inp, host=plant, deadline_s=5.0, start_s=20.0)
            host.finish(plant)
        body.join(20.0)
    finally:
        inp.close()
        loop.close()
    assert why == ["stopped"]
    assert result.trace_sha256 == want.trace_sha256
    assert loop.drives == 2 * 150 and loop.reports == 2 * 150
    assert loop.watchdog_stops() == 0 and loop.late_drives() == 0 and loop.short_steps == 0
    assert [loop.bodies[k].answered for k in PHYSICAL] == [150, 150]
    assert bodies.summary()["late_poses"] == 0


def outcome(sim) -> tuple[float, float, float]:
    f = sim.run(record_every=1000).summary()["final"]
    return float(f["clusters"] == 1), f["max_overlap"], float(f["pairs_over_2pct"])


@pytest.mark.slow
def test_noisy_mixed_outcome_over_seeds_0_9_is_not_told_apart_from_the_all_simulated_one():
    """Pose noise (0.25 mm, 5 mrad) and jitter (up to 5 ms against a 4.9 ms deadline: about 2% of
    the poses late, a few robots lost for a while) on robots 3 and 5, seeds 0-9, the paper's 10,000
    ticks, against the all-simulated runs: for the share of runs ended as one cluster, the final
    max overlap and the pairs over 2%, Welch's test at the 90% level (tools.stats) finds no
    difference (measured: 9 of 10 against 10 of 10 one cluster; max overlap 0.0158 +- 0.0014
    against 0.0155 +- 0.0011). The all-simulated interval of the share is [1, 1] (every seed
    ends as one cluster), so "the mean inside that interval" would ask for no loss at all; a
    mixed model that broke the swarm (a first stand-in, a unicycle that did not meet the
    simulated robots, ended 5 of 10) is told apart. The summary counts the late and lost poses."""
    every, mixed, late, lost = [], [], 0, 0
    for seed in range(10):
        sc = load_scenario(None).with_overrides(seed=seed)
        every.append(outcome(Simulation(sc)))
        sim = Simulation(sc)
        bodies = attach(sim, PHYSICAL, StandIn(sc, PHYSICAL, noise_mm=0.25, noise_rad=0.005, jitter_ms=5.0),
                        deadline_s=0.0049)
        mixed.append(outcome(sim))
        s = bodies.summary()
        late += s["late_poses"]
        lost += s["lost_events"]
    a, m = np.array(every), np.array(mixed)
    stat = lambda v: {"mean": float(v.mean()), "sd": float(v.std(ddof=1)), "n": len(v)}  # noqa: E731
    for j in range(3):
        assert welch(stat(m[:, j]), stat(a[:, j])) == 0, (j, a[:, j], m[:, j])
    assert m[:, 0].sum() >= 8
    assert 0.005 * 2 * 10 * 10_000 < late < 0.05 * 2 * 10 * 10_000  # (lost: 1 event in these runs)


def test_a_pose_off_the_arena_is_clamped_onto_it_and_counted():
    sc = load_scenario(None).with_overrides(ticks=20)

    class Glitch(StandIn):
        def poses(self, tick, wanted, deadline_s):
            got = super().poses(tick, wanted, deadline_s)
            if tick == 10:
                got[2] = (-50.0, 2000.0, 0.0)
            return got

    result, bodies = mixed_run(sc, Glitch(sc, PHYSICAL))
    assert bodies.summary()["clamped_poses"] == 1
    r = sc.robot_radius_mm
    assert result.x[:, 2].min() >= r - 1e-6 and result.y[:, 2].max() <= sc.arena_height_mm - r + 1e-6
