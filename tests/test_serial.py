"""Hardware in the loop over a serial line (simhost.serial_link): the same trace as in-process over a
pty pair and over socket:// between processes, flipped bytes counted and survived, a cut line in
one line with the watchdog stopping the robots, a pulled cable reopened, bad options in one line.

Above 400 lines: each fault of a serial line (flips, a cut, a pulled cable, a killed node, a stalled
port) gets its own test on the same rig.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hal import wire
from hal.errors import InitError, LinkError
from simhost.links import LinkOptions, open_host
from simhost.plant import BusPlant
from simhost.byte_flip import ByteFlipper
from simhost.node_thread import NodeThread
from simhost.null_modem import NullModem
from simhost.pty_port import pty_pair
from simhost.serial_link import SerialLinkTimeout, SerialTransport, open_serial
from simhost.sim import Simulation
from tools.cli import main as lcn

from tests.test_hil import ROOT, TABLES, scenario, stores_for

pytestmark = pytest.mark.hil

CONTROLLERS = ["hrsf-hardcoded", "lrsf-hardcoded", "hrsf-rl", "lrsf-rl"]


def passes(tx, rx, data: bytes) -> bool:
    """A SYNC with `data` sent on tx now arrives on rx."""
    tx.send(wire.SYNC, data)
    tx.flush()
    return rx.recv(2.0) == (wire.SYNC, data)


class PtyRig:
    """A plant on the pyserial end of a pty pair, the nodes in a thread on the master end."""

    def __init__(self, sc, stores=None, flip=0.0, deadline_s=1.0, reopen_s=1.0, **kwargs):
        path, master = pty_pair()
        self.plant_end = open_serial(path, flip=flip, flip_seed=sc.seed, reopen_s=reopen_s)
        self.plant_end.flipping = False
        self.node_end = SerialTransport(master, "pty master", reopen_s=None)
        self.nodes = NodeThread(self.node_end, list(range(1, sc.robots + 1)), sc.controller).start()
        try:
            self.plant = BusPlant(sc, self.plant_end, stores=stores, deadline_s=deadline_s, **kwargs)
        except BaseException:
            self.close()
            raise

    def close(self):
        self.plant_end.close()
        self.nodes.stop()
        self.node_end.close()


def run_over_pty(sc, stores=None, **kwargs):
    rig = PtyRig(sc, stores, **kwargs)
    try:
        result = rig.plant.run(record_every=50)
        rig.plant.finish()
        rig.plant_end.flush()
        assert rig.nodes.join(5.0)
    finally:
        rig.close()
    return rig, result


# -- the trace ------------------------------------------------------------------------------


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_pty_pair_gives_the_in_process_trace(controller, seed):
    sc = scenario(controller, seed, ticks=300)
    stores = stores_for(controller)
    expected = Simulation(sc, stores=stores).run(record_every=50)
    # A deadline no loaded CI machine reaches: a tick past it would be the watchdog's (another,
    # correct, trajectory), and this test is about the line carrying the in-process one.
    rig, got = run_over_pty(sc, stores, deadline_s=10.0)
    link = rig.plant.link_summary(got.wall_s)
    assert link["missed_deadlines"] == 0 and link["watchdog_stops"] == 0 and link["malformed_frames"] == 0, link
    assert got.trace_sha256 == expected.trace_sha256
    assert (got.led == expected.led).all() and (got.state == expected.state).all()
    s = rig.plant_end.summary()
    assert s["refused_frames"] == 0 and s["skipped_bytes"] == 0 and s["cuts"] == 0
    assert s["frames_in"] == link["bus"]["frames"] - s["frames_out"]
    assert rig.node_end.decoder.refused() == 0 and rig.nodes.error is None
    assert all(n.stopped and n.steps == sc.ticks for n in rig.nodes.nodes.values())


def start_node_process(url: str, controller: str, ids: str = "1-8") -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "node", "--node-id", ids, "--controller", controller, "--quiet",
         "--serial-port", url, "--timeout", "120"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


@pytest.mark.slow
def test_socket_between_processes_gives_the_in_process_trace(tmp_path):
    """`lcn node --serial-port socket://...` in another process, `lcn run --host serial --nodes
    external` here, joined by a null modem; the Q-table travels there and back."""
    sc = scenario("lrsf-rl", 2, ticks=300)
    with NullModem() as modem:
        node = start_node_process(modem.url, sc.controller)
        try:
            out = tmp_path / "run"
            rc = lcn(["run", "--host", "serial", "--nodes", "external", "--serial-port", modem.url,
                      "--controller", sc.controller, "--seed", "2", "--ticks", "300", "--qtable",
                      str(TABLES["lrsf-rl"]), "--record-every", "50", "--boot-timeout", "60", "--no-png", "--quiet",
                      "--out", str(out)])
            stdout, stderr = node.communicate(timeout=60)
        finally:
            node.kill()
    assert rc == 0 and node.returncode == 0, stderr[-800:]
    summary = json.loads((out / "summary.json").read_text())
    expected = Simulation(sc, stores=stores_for(sc.controller)).run(record_every=50)
    assert summary["trace_sha256"] == expected.trace_sha256
    link = summary["link"]
    assert link["host"] == "serial" and link["nodes"] == "external" and link["missed_deadlines"] == 0
    assert link["serial"]["port"] == modem.url and link["serial"]["refused_frames"] == 0
    assert len(list((out / "qtables").glob("robot-*.qt"))) == sc.robots
    assert "300 steps" in stdout and "stopped by the plant" in stdout


def test_cli_local_nodes_write_the_serial_link_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert lcn(["run", "--host", "serial", "--ticks", "100", "--record-every", "50", "--no-png", "--quiet",
                "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "line serial:/dev/" in text and "% of the line in simulated time" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trace_sha256"] == Simulation(scenario(ticks=100)).run(record_every=50).trace_sha256
    link = summary["link"]
    s = link["serial"]
    assert link["host"] == "serial" and link["nodes"] == "local" and "bitrate" not in link
    assert s["baudrate"] == 1_000_000 and s["bits_per_byte"] == 10
    assert s["frames_in"] > 8 * 100 and s["frames_out"] + s["frames_in"] == link["bus"]["frames"]
    assert link["bus"]["messages"]["DRIVE"]["frames"] == 8 * 100
    assert s["load_out"] == pytest.approx(s["bytes_out"] * 10 / (100 / 30 * 1_000_000))
    assert 0 < s["load_in"] < s["load_out"] < 1
    assert link["node_side"]["refused_frames"] == 0 and s["refused"] == {}


# -- faults ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_one_percent_of_bytes_flipped_completes_and_counts(tmp_path, capsys):
    out = tmp_path / "run"
    rc = lcn(["run", "--host", "serial", "--ticks", "150", "--fault-flip", "0.01", "--deadline-ms", "20",
              "--watchdog-ticks", "1", "--no-png", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0 and "Traceback" not in err
    link = json.loads((out / "summary.json").read_text())["link"]
    s = link["serial"]
    total = s["bytes_out"] + s["bytes_in"]
    assert s["flip_p"] == 0.01 and 0.005 * total < s["flipped_out"] + s["flipped_in"] < 0.02 * total
    assert s["refused_frames"] > 0 and link["node_side"]["refused_frames"] > 0
    assert set(s["refused"]) <= {"bad CRC", "bad COBS code", "frame too long", "bad length", "unknown id"}
    assert link["watchdog_stops"] > 0 and link["missed_deadlines"] >= link["watchdog_stops"]
    assert link["node_side"]["incomplete_syncs"] > 0  # a flipped sensor frame: that SYNC goes unanswered
    assert link["max_command_age_ticks"] <= 1


def run_serial_host(sc, **options):
    """A run through simhost.links' serial host with local nodes (what `lcn run --host serial` does)."""
    with open_host("serial", sc, LinkOptions(**options)) as host:
        plant = host.simulation(None)
        result = host.run(plant, 50)
        host.finish(plant)
    assert host.warnings == []
    return plant.link_summary(result.wall_s), result


def test_a_flipped_frame_costs_the_lines_round_trip_not_the_deadline():
    """With local nodes the plant knows when the line has settled: a tick whose frames were lost
    ends then, not after the deadline, so a flipped run reproduces (no tick ran out of time)."""
    sc = scenario(ticks=40, seed=3)
    first, a = run_serial_host(sc, fault_flip=0.01, deadline_s=3.0)
    again, b = run_serial_host(sc, fault_flip=0.01, deadline_s=3.0)
    assert first["missed_deadlines"] > 0 and first["ticks_settled_early"] > 0
    assert first["ticks_waited_out"] == 0 and again["ticks_waited_out"] == 0
    assert a.trace_sha256 == b.trace_sha256 and first["missed_deadlines"] == again["missed_deadlines"]
    assert first["late_frames"] == 0  # every answer that came was taken in its own tick
    clean, c = run_serial_host(sc, deadline_s=3.0)
    assert c.trace_sha256 == Simulation(sc).run(record_every=50).trace_sha256
    assert clean["ticks_settled_early"] == 0 and clean["missed_deadlines"] == 0


def test_byte_flips_depend_on_the_ordinal_not_the_chunking():
    data = bytes(range(256)) * 40
    whole = bytearray(data)
    ByteFlipper(0.01, 7, 0).apply(whole)
    pieces = bytearray()
    f = ByteFlipper(0.01, 7, 0)
    i = 0
    for size in [1, 2, 3, 500, 7, 4096, 13] * 10:
        chunk = bytearray(data[i:i + size])
        f.apply(chunk)
        pieces += chunk
        i += size
        if i >= len(data):
            break
    assert bytes(pieces) == bytes(whole)
    flipped = sum(a != b for a, b in zip(whole, data))
    assert flipped == f.count and 50 < flipped < 160  # ~102 of 10,240
    assert all(bin(a ^ b).count("1") == 1 for a, b in zip(whole, data) if a != b)
    other = bytearray(data)
    ByteFlipper(0.01, 7, 1).apply(other)
    assert other != whole


def test_cut_line_mid_run_is_one_line_and_the_watchdog_stops_the_robots(caplog):
    sc = scenario(ticks=10_000)
    caplog.set_level(logging.WARNING, logger="lcn")
    rig = PtyRig(sc, deadline_s=0.2, reopen_s=0.3)
    try:
        for _ in range(100):
            rig.plant.step()
        # the line worked before the cut (a 0.2 s deadline: a loaded 2-core CI box may miss one or two)
        assert all(st.missed <= 5 for st in rig.plant.nodes)
        rig.nodes.stop()
        rig.node_end.close()  # the other end closes its port: the pty is gone
        for _ in range(60):
            rig.plant.step()
        # Step on until the transport has tried to reopen the port twice (once every reopen_s)
        # and failed both times: a count, not a sleep; the bound only stops a broken build.
        end = time.monotonic() + 30
        while rig.plant_end.reopen_failures < 2 and time.monotonic() < end:
            rig.plant.step()
        for _ in range(10):
            rig.plant.step()
    finally:
        rig.close()
    lines = [r.getMessage() for r in caplog.records if r.name == "lcn.serial"]
    cut = [m for m in lines if "line cut" in m]
    assert len(cut) == 1 and "\n" not in cut[0] and cut[0].startswith(f"serial {rig.plant_end.url}: line cut")
    failed = [m for m in lines if "reopening failed" in m]
    assert len(failed) == 1 and "no such port" in failed[0]
    s = rig.plant_end.summary()
    assert s["cuts"] == 1 and s["reopens"] == 0 and s["reopen_failures"] >= 2 and s["dropped_while_cut"] > 0
    link = rig.plant.link_summary()
    assert link["watchdog_stops"] >= 8 * 69 and all(rig.plant.lost)
    assert rig.plant.cmd_v == [0] * 8 and rig.plant.cmd_w == [0] * 8


@pytest.mark.slow
def test_pulled_cable_reopens_and_the_robots_rejoin(caplog):
    sc = scenario(ticks=100_000)
    caplog.set_level(logging.WARNING, logger="lcn")
    with NullModem() as modem:
        node_end = open_serial(modem.url, reopen_s=0.2)
        nodes = NodeThread(node_end, list(range(1, 9)), sc.controller).start()
        plant_end = open_serial(modem.url, reopen_s=0.2)
        try:
            plant = BusPlant(sc, plant_end, deadline_s=0.2, boot_timeout_s=10)
            for _ in range(50):
                plant.step()
            modem.cut()
            t_end = time.monotonic() + 15
            while time.monotonic() < t_end:  # until both ends are back and a tick is answered by all
                before = [st.missed for st in plant.nodes]
                plant.step()
                if plant_end.reopens and node_end.reopens and [st.missed for st in plant.nodes] == before:
                    break
            missed = [st.missed for st in plant.nodes]
            assert min(missed) > 0
            for _ in range(50):
                plant.step()
            plant.finish()
            plant_end.flush()
            assert nodes.join(5.0)
        finally:
            plant_end.close()
            nodes.stop()
            node_end.close()
    assert plant_end.cuts == 1 and plant_end.reopens == 1 and node_end.reopens == 1
    lines = [r.getMessage() for r in caplog.records if r.name == "lcn.serial" and plant_end.url in r.getMessage()]
    assert sum("line cut" in m for m in lines) == 2 and sum("reopened after" in m for m in lines) == 2  # each end
    link = plant.link_summary()
    assert link["watchdog_stops"] > 0 and link["restarts"] == 0
    assert [st.missed for st in plant.nodes] == missed  # back in step: the last 50 ticks all answered
    assert all(n.steps > 50 for n in nodes.nodes.values())


@pytest.mark.slow
def test_a_node_process_killed_is_silence_then_it_rejoins(caplog):
    """Kill `lcn node` mid-run: the line goes silent (one line), the watchdog stops every robot; a
    new `lcn node` on the same line boots, is configured again and the robots move again."""
    sc = scenario(ticks=100_000)
    caplog.set_level(logging.WARNING, logger="lcn")
    with NullModem() as modem:
        first = start_node_process(modem.url, sc.controller)
        again = None
        plant_end = open_serial(modem.url, silence_s=0.5)
        try:
            plant = BusPlant(sc, plant_end, deadline_s=1.0, boot_timeout_s=60)
            for _ in range(50):
                plant.step()
            first.kill()
            first.wait(timeout=10)
            t_end = time.monotonic() + 5
            while not all(plant.lost) and time.monotonic() < t_end:
                plant.step()
            assert plant_end.silences == 1
            assert all(plant.lost) and plant.cmd_v == [0] * 8
            stops = plant.link_summary()["watchdog_stops"]
            again = start_node_process(modem.url, sc.controller)
            t_end = time.monotonic() + 60
            while any(st.restarts == 0 or plant.lost[k] for k, st in enumerate(plant.nodes)) \
                    and time.monotonic() < t_end:
                plant.step()
            for _ in range(20):
                plant.step()
            plant.finish()
            plant_end.flush()
            out, err = again.communicate(timeout=30)
        finally:
            plant_end.close()
            for p in (first, again):
                if p is not None:
                    p.kill()
    lines = [r.getMessage() for r in caplog.records if r.name == "lcn.serial"]
    assert sum("nothing received" in m for m in lines) == 1 and sum("receiving again" in m for m in lines) == 1
    link = plant.link_summary()
    assert link["restarts"] == 8 and link["watchdog_stops"] >= stops >= 8 * 3 and not any(plant.lost)
    assert again.returncode == 0 and "stopped by the plant" in out, err[-500:]


def test_a_port_that_stops_reading_is_one_line_timeout():
    path, master = pty_pair()
    t = open_serial(path, reopen_s=None, write_timeout=0.2)
    try:
        with pytest.raises(SerialLinkTimeout) as info:
            for _ in range(100_000):
                t.send(wire.SYNC, bytes(4))
                t.flush()
    finally:
        t.close()
        master.close()
    text = str(info.value)
    assert "\n" not in text and "stopped answering while writing" in text and isinstance(info.value, TimeoutError)


@pytest.mark.slow
def test_silence_and_its_end_are_reported_once_each():
    with NullModem() as modem:
        a = open_serial(modem.url, silence_s=0.2)
        b = open_serial(modem.url)
        try:
            assert a.recv(0.3) is None and not a.events  # nothing yet: not a silence
            assert passes(b, a, bytes([8, 0, 0, 0]))
            assert a.recv(0.3) is None and a.recv(0.3) is None
            assert passes(b, a, bytes([9, 0, 0, 0]))
        finally:
            a.close()
            b.close()
    assert [e.split(": ", 1)[1] for e in a.events] == [
        "nothing received for 0.2 s (is the other end running?)", "receiving again"]
    assert a.silences == 1


# -- the transport --------------------------------------------------------------------------


def test_loop_url_round_trips_frames_and_decodes_many_per_read():
    t = open_serial("loop://")
    frames = [(wire.SYNC, bytes([k & 255, k >> 8, 0, 0])) for k in range(150)]  # loop:// holds 4 KiB
    frames += [(wire.can_id(wire.DRIVE, 1 + k % 8), bytes([k % 256] * 7 + [0])) for k in range(100)]
    frames += [(wire.NMT, bytes([1, 0]))]
    try:
        for f in frames:
            t.send(*f)
        got = [t.recv(1.0) for _ in frames]
        assert got == frames and t.recv(0) is None
    finally:
        t.close()
    s = t.summary(sim_seconds=1.0, wall_s=1.0)
    assert s["frames_out"] == s["frames_in"] == len(frames) and s["bytes_out"] == s["bytes_in"]
    assert s["writes"] == 1 and s["reads"] < 10 and s["refused_frames"] == 0
    assert s["load_out"] == pytest.approx(s["bytes_out"] * 10 / 1e6)


def test_garbage_on_the_line_is_counted_and_skipped():
    path, master = pty_pair()
    t = open_serial(path, reopen_s=None)
    node = SerialTransport(master, "master", reopen_s=None)
    try:
        master.write(b"\x11\x22\x33\x00\xff\x00" + bytes(range(1, 40)) + b"\x00")
        assert passes(node, t, bytes([1, 2, 0, 0]))
    finally:
        t.close()
        node.close()
    assert t.decoder.refused() == 3 and t.summary()["refused"]


@pytest.mark.parametrize("url, needle", [
    ("/dev/no-such-tty", "no such port"),
    ("nope://somewhere", "pyserial takes a device path"),
    ("socket://127.0.0.1:1", "is the other end listening"),
])
def test_open_serial_refuses_in_one_line_with_a_hint(url, needle):
    with pytest.raises(InitError) as info:
        open_serial(url)
    assert needle in str(info.value) and "\n" not in str(info.value) and str(info.value).startswith(f"serial {url}")


def test_a_cut_without_reopen_raises_link_error():
    path, master = pty_pair()
    t = open_serial(path, reopen_s=None)
    master.close()
    with pytest.raises(LinkError) as info:
        t.recv(1.0)
    t.close()
    assert "line cut while" in str(info.value) and "\n" not in str(info.value)


# -- the command line -----------------------------------------------------------------------


@pytest.mark.parametrize("argv, needle", [
    (["--serial-port", "loop://"], "add --host serial"),
    (["--fault-flip", "0.01"], "add --host serial"),
    (["--host", "can", "--serial-port", "loop://"], "--serial-port is a serial-line option"),
    (["--host", "can", "--baud", "9600"], "--baud is a serial-line option"),
    (["--host", "serial", "--can-interface", "socketcand"], "--can-interface is a CAN-bus option"),
    (["--host", "serial", "--can-bitrate", "500000"], "--can-bitrate is a CAN-bus option"),
    (["--host", "serial", "--serial-port", "loop://"], "with --nodes local the nodes run in this process"),
    (["--host", "serial", "--nodes", "external"], "give the plant's end with --serial-port"),
    (["--host", "serial", "--fault-flip", "1.5"], "--fault-flip: a probability 0..1"),
    (["--host", "serial", "--baud", "0"], "--baud must be a positive"),
    (["--host", "serial", "--record-io", "x.rec"], "run it without --host serial"),
    (["--host", "serial", "--nodes", "external", "--serial-port", "/dev/no-such-tty"], "no such port"),
    (["--host", "serial", "--nodes", "external", "--serial-port", "nope://x"], "pyserial takes a device path"),
    (["--host", "serial", "--nodes", "external", "--serial-port", "socket://127.0.0.1:1"],
     "is the other end listening"),
    (["--host", "serial", "--nodes", "external", "--serial-port", "loop://", "--boot-timeout", "0.3"],
     "not ready after 0.3 s"),
])
def test_cli_host_serial_refuses_bad_options_in_one_line(tmp_path, capsys, argv, needle):
    rc = lcn(["run", "--ticks", "10", "--no-png", "--quiet", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert needle in err[-1] and err[-1].startswith("lcn run: error:")


@pytest.mark.parametrize("argv, needle", [
    (["node", "--node-id", "1", "--controller", "hrsf-hardcoded", "--serial-port", "loop://", "--can-interface",
      "socketcand"], "--can-interface is a CAN-bus option"),
    (["node", "--node-id", "1", "--controller", "hrsf-hardcoded", "--baud", "9600"], "add --serial-port"),
    (["node", "--node-id", "1", "--controller", "hrsf-hardcoded", "--serial-port", "/dev/no-such-tty"],
     "no such port"),
    (["node", "--node-id", "1", "--controller", "hrsf-hardcoded", "--serial-port", "loop://", "--baud", "-5"],
     "--baud must be a positive"),
    (["serial-pair", "--bind", "10.1.2.3"], "refusing to listen"),
    (["serial-pair", "--port", "70000"], "--port must be 0..65535"),
])
def test_cli_node_and_serial_pair_refuse_bad_options_in_one_line(capsys, argv, needle):
    rc = lcn(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert needle in err[-1] and err[-1].startswith(f"lcn {argv[0]}: error:")
