"""A mixed run a real robot can take part in: the plant paced at TICK_HZ (simhost.pacing, `lcn run
--realtime`) and a camera's unstamped poses on the UDP input (simhost.mixed.UdpPoseInput).

No timed assertions that a loaded machine could break: the pacer runs on a fake clock; the one
run on the wall clock asserts only a lower bound (a busy machine makes it slower, never faster)."""

from __future__ import annotations

import json
import socket
import time

import pytest

from hal.contract import TICK_HZ
from simhost.mixed import UdpPoseInput, attach, pose_line
from simhost.pacing import Pacer
from simhost.scenario import load_scenario
from simhost.sim import Simulation
from tools import cli


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += s


def test_pacer_holds_each_sync_until_due_and_counts_the_ticks_that_overran():
    clock = FakeClock()
    pacer = Pacer(TICK_HZ, clock=clock, sleep=clock.sleep)
    sent = []
    for t in range(10):
        pacer.wait(t)
        sent.append(clock.now)
        clock.now += 0.1 if t == 5 else 0.01  # tick 5's work takes three periods
    start = sent[0]
    assert all(s >= start + t / TICK_HZ - 1e-9 for t, s in enumerate(sent))  # never before its tick is due
    assert sent[1] == pytest.approx(start + 1 / TICK_HZ) and sent[9] == pytest.approx(start + 9 / TICK_HZ)
    # 6, 7 and 8 were already due when asked for: sent at once, the schedule kept (9 is on time again).
    assert pacer.overruns == 3 and pacer.ticks == 10 and len(clock.sleeps) == 6
    s = pacer.summary()
    assert s["overruns"] == 3 and s["max_late_ms"] == pytest.approx(1000 * (0.1 - 1 / TICK_HZ), abs=1e-3)  # tick 6


def test_lcn_run_realtime_paces_the_bus_plant_and_says_so(tmp_path, capsys):
    """Ten ticks paced take at least 9 periods of wall time (a lower bound only) and give the
    unpaced run's trace; the link line and summary.json say how many ticks overran."""
    ticks = 10
    args = ["run", "--host", "can", "--ticks", str(ticks), "--no-png", "--quiet"]
    assert cli.main([*args, "--out", str(tmp_path / "free")]) == 0
    t0 = time.monotonic()
    assert cli.main([*args, "--realtime", "--out", str(tmp_path / "paced")]) == 0
    wall = time.monotonic() - t0
    out = capsys.readouterr().out
    assert wall >= (ticks - 1) / TICK_HZ * 0.99
    paced = json.loads((tmp_path / "paced" / "summary.json").read_text())
    free = json.loads((tmp_path / "free" / "summary.json").read_text())
    r = paced["link"]["realtime"]
    assert r["ticks"] == ticks and r["tick_hz"] == TICK_HZ and 0 <= r["overruns"] < ticks
    assert free["link"]["realtime"] is None
    assert paced["trace_sha256"] == free["trace_sha256"]
    assert f"paced at 30 Hz: {r['overruns']:,} of {ticks} tick(s) overran their period" in out


def test_lcn_run_realtime_without_a_bus_is_refused_in_one_line(capsys):
    assert cli.main(["run", "--ticks", "5", "--no-png", "--quiet", "--realtime"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--realtime is a hardware-in-the-loop option" in lines[0]


def send(inp: UdpPoseInput, text: str) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        out.sendto(text.encode(), inp.address)


def test_unstamped_poses_are_taken_newest_first_reused_while_fresh_and_late_when_too_old():
    clock = FakeClock()
    inp = UdpPoseInput("127.0.0.1", 0, clock=clock)
    try:
        send(inp, "- 3 1.0 2.0 0.5\n- 3 1.5 2.5 0.25\n5 9.0 9.0 0.0\n- x 1 1 1\n3 1 2\n- 5 1 nan 0\n")
        assert inp.poses(1, [2, 4], 1.0) == {2: (1.5, 2.5, 0.25), 4: (9.0, 9.0, 0.0)}  # the newest of robot 3
        assert inp.bad == 3 and inp.unstamped == 3 and inp.taken_unstamped == 2 and inp.reused == 0
        clock.now += 0.02  # no new frame, the last one 20 ms old: taken again
        assert inp.poses(2, [2, 4], 0.05) == {2: (1.5, 2.5, 0.25), 4: (9.0, 9.0, 0.0)}
        assert inp.reused == 2 and inp.too_old == 0
        clock.now += 0.1  # now 120 ms old, over the deadline: late (waits 0 s here)
        assert inp.poses(3, [2, 4], 0.0) == {} and inp.too_old == 2
        send(inp, "- 3 7.0 7.0 0.0\n" + pose_line(4, 3, (5.0, 5.0, 0.0)) + "4 5 8.0 8.0 0.0\n")
        assert inp.poses(4, [2, 4], 0.05) == {2: (5.0, 5.0, 0.0), 4: (8.0, 8.0, 0.0)}  # stamped for the tick wins
        assert inp.stale == 0 and inp.lines == 6
    finally:
        inp.close()


class Camera:
    """A camera in front of the tracker input: before each tick's poses are asked for, it sends
    robots 3 and 5 unstamped, moved 1 mm in x per tick from where they started."""

    def __init__(self, inp: UdpPoseInput, start: dict[int, tuple[float, float, float]]) -> None:
        self.inp, self.start, self.address = inp, start, inp.address
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def drive(self, k, v, w, tick) -> None:
        pass

    def poses(self, tick, wanted, deadline_s):
        lines = "".join(f"{k + 1} {x + tick!r} {y!r} {h!r}\n" for k, (x, y, h) in self.start.items())
        self.out.sendto(lines.encode(), self.address)
        return self.inp.poses(tick, wanted, deadline_s)

    def close(self) -> None:
        self.out.close()
        self.inp.close()


def test_unstamped_camera_poses_move_the_physical_bodies():
    sc = load_scenario(None).with_overrides(ticks=40)
    sim = Simulation(sc)
    start = {k: tuple(float(v) for v in sim.world.state[k, 0:3]) for k in (2, 4)}
    camera = Camera(UdpPoseInput("127.0.0.1", 0), start)
    try:
        bodies = attach(sim, [2, 4], camera, deadline_s=1.0)
        result = sim.run(record_every=10)
    finally:
        camera.close()
    s = bodies.summary()
    assert s["late_poses"] == 0 and bodies.reports == [40, 40]
    inp = camera.inp
    assert inp.unstamped == 2 * 41 and inp.taken_unstamped == 2 * 41 and inp.bad == 0 and inp.reused == 0
    last = list(result.tick).index(40)
    for k in (2, 4):  # where the camera saw it at tick 40 (within the contact solver's 1e-6 mm)
        assert result.x[last, k] == pytest.approx(start[k][0] + 40, abs=1e-6)
        assert result.y[last, k] == pytest.approx(start[k][1], abs=1e-6)
