"""Hardware in the loop over CAN: the plant and its nodes give the in-process trajectory, faults
are counted and survived, malformed frames are dropped, the candump log decodes with the DBC."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import can
import cantools
import pytest

from hal import wire
from simhost.plant import BusPlant
from simhost.scenario import load_scenario
from simhost.sim import Simulation
from simhost.transport import FaultSpec, FrameTransport, open_can
from tools.cli import main as lcn

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parents[1]
TABLES = {"hrsf-rl": ROOT / "tables/hrsf-rl/hrsf-rl.qt", "lrsf-rl": ROOT / "tables/lrsf-rl/lrsf-rl.qt"}


def scenario(controller="hrsf-hardcoded", seed=0, ticks=300):
    return load_scenario(None).with_overrides(controller=controller, seed=seed, ticks=ticks)


def stores_for(controller):
    p = TABLES.get(controller)
    return p.read_bytes() if p else None


def virtual_pair():
    ch = f"test-{uuid.uuid4().hex}"
    return open_can("virtual", ch), open_can("virtual", ch)


def run_plant(sc, stores=None, **kwargs):
    a, b = virtual_pair()
    plant = BusPlant(sc, a, local_transport=b, stores=stores, **kwargs)
    try:
        result = plant.run(record_every=50)
        plant.finish()
    finally:
        plant.close()
    return plant, result


@pytest.mark.parametrize("controller", ["hrsf-hardcoded", "lrsf-hardcoded", "hrsf-rl", "lrsf-rl"])
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_virtual_bus_gives_the_in_process_trace(controller, seed):
    sc = scenario(controller, seed, ticks=400)
    stores = stores_for(controller)
    expected = Simulation(sc, stores=stores).run(record_every=50)
    plant, got = run_plant(sc, stores)
    assert got.trace_sha256 == expected.trace_sha256
    assert (got.led == expected.led).all() and (got.state == expected.state).all()
    link = plant.link_summary(got.wall_s)
    assert link["missed_deadlines"] == 0 and link["watchdog_stops"] == 0 and link["malformed_frames"] == 0
    assert link["bus"]["messages"]["DRIVE"]["frames"] == sc.robots * sc.ticks


@pytest.mark.slow
def test_learning_nodes_send_their_tables_back():
    sc = scenario("lrsf-rl", 0, ticks=400)
    stores = stores_for("lrsf-rl")
    sim = Simulation(sc, stores=stores)
    sim.run(record_every=50)
    a, b = virtual_pair()
    plant = BusPlant(sc, a, local_transport=b, stores=stores)
    try:
        plant.run(record_every=50)
        blobs = plant.upload_stores()
    finally:
        plant.close()
    for learner, blob in zip(sim.learners(), blobs):
        learner.save()
        assert blob == bytes(learner.blob)


@pytest.mark.slow
def test_five_percent_drop_completes_counts_and_obeys_the_watchdog():
    sc = scenario(ticks=300)
    for watchdog in (0, 2):
        plant, result = run_plant(sc, faults=FaultSpec(drop=0.05, seed=1), watchdog_ticks=watchdog)
        link = plant.link_summary(result.wall_s)
        f = link["faults"]
        assert f["dropped_to_nodes"] > 0 and f["dropped_from_nodes"] > 0
        assert link["missed_deadlines"] > 0
        assert link["max_command_age_ticks"] <= watchdog
        if watchdog == 0:
            assert link["watchdog_stops"] == link["missed_deadlines"]
        else:
            assert 0 < link["watchdog_stops"] < link["missed_deadlines"]
        assert link["node_side"]["incomplete_syncs"] > 0
        assert result.tick[-1] == sc.ticks


@pytest.mark.slow
def test_delay_and_duplicates_are_seeded_counted_and_survived():
    sc = scenario(ticks=200)
    spec = FaultSpec(delay_ticks=2, delay_p=0.05, duplicate=0.05, seed=3)
    p1, r1 = run_plant(sc, faults=spec)
    p2, r2 = run_plant(sc, faults=spec)
    assert r1.trace_sha256 == r2.trace_sha256  # same seed, same faults, same trajectory
    link = p1.link_summary()
    f = link["faults"]
    assert f["delayed_to_nodes"] > 0 and f["duplicated_from_nodes"] > 0
    assert link["late_frames"] > 0 and link["repeated_frames"] > 0
    assert link["node_side"]["repeated_syncs"] > 0  # a duplicated SYNC is not stepped twice
    p3, r3 = run_plant(sc, faults=FaultSpec(delay_ticks=2, delay_p=0.05, duplicate=0.05, seed=4))
    assert r3.trace_sha256 != r1.trace_sha256


class Injecting(FrameTransport):
    """Sends the plant's frames, plus a set of malformed frames at one tick."""

    def __init__(self, inner, at_tick, frames):
        self.inner, self.at_tick, self.frames, self.tick = inner, at_tick, frames, 0
        self.name = inner.name

    def set_tick(self, tick):
        self.tick = tick

    def send(self, can_id, data):
        if self.tick == self.at_tick and (can_id & 0x780) == wire.SYNC:
            for cid, d in self.frames:
                self.inner.bus.send(can.Message(arbitration_id=cid & 0x1FFFFFFF, data=d,
                                                is_extended_id=cid > 0x7FF, check=False))
        self.inner.send(can_id, data)

    def recv(self, timeout):
        return self.inner.recv(timeout)

    def close(self):
        self.inner.close()


def test_malformed_frames_are_counted_and_dropped_by_nodes_and_plant():
    sc = scenario(ticks=120)
    bad_for_nodes = [
        (wire.can_id(wire.FLOOR, 1), bytes(5)),  # wrong length
        (0x781, bytes(8)),  # unknown function code
        (wire.can_id(wire.MSG_RX, 3), b"\x01"),  # a radio message without its MSG_FROM
        (wire.can_id(wire.FLOOR, 0), bytes(8)),  # a per-node message for node 0
        (wire.can_id(wire.FLOOR, 2), bytes([60, 0xD0, 0x07, 0, 0, 0, 0, 0])),  # floor 2000 > 1023
        (wire.can_id(wire.XFER_RX, 3), bytes([9, 0, 0, 0, 0, 0, 0, 0])),  # an XFER command that does not exist
        (0x1234567, bytes(8)),  # extended id
    ]
    bad_for_plant = [
        (wire.can_id(wire.DRIVE, 99), bytes(8)),  # a node outside the swarm
        (wire.can_id(wire.DRIVE, 1), bytes(3)),  # wrong length
        (wire.can_id(wire.DRIVE, 2), bytes([0, 0, 0, 0, 9, 0, 60, 0])),  # led 9
        (wire.can_id(wire.HEARTBEAT, 4), bytes([7, 0, 0, 0, 0, 0])),  # status 7
        (wire.can_id(wire.MSG_TX, 2), b""),  # a radio message of no bytes
    ]
    expected = Simulation(sc).run(record_every=50)
    a, b = virtual_pair()
    plant = BusPlant(sc, Injecting(a, 60, bad_for_nodes), local_transport=Injecting(b, -1, []))
    nodes_bus = plant.local.transport
    try:
        for _ in range(30):
            plant.step()
        for cid, d in bad_for_plant:  # "from a node": sent on the nodes' side of the bus
            nodes_bus.inner.bus.send(can.Message(arbitration_id=cid, data=d, is_extended_id=False, check=False))
        result = plant.run(record_every=50)
    finally:
        plant.close()
    # Dropped, never acted on: the trajectory is the in-process one (other ticks' frames were fine).
    link = plant.link_summary()
    assert link["malformed_frames"] == len(bad_for_plant)
    nodes = plant.local.nodes
    # Broadcast-looking frames reach node 1 (the group routes unknown ones once); per-node ones their node.
    assert sum(n.hal.bad_frames for n in nodes.values()) == len(bad_for_nodes)
    assert nodes[1].hal.bad_by_error[1] == 1  # wrong length
    assert nodes[2].hal.bad_by_error[2] == 1  # out of range
    assert nodes[3].hal.bad_by_error[-wire.ERR_MUX] == 1  # MSG_RX without its sender
    # Dropped, never acted on: the trajectory is the in-process one (that tick's good frames came too).
    assert result.trace_sha256 == expected.trace_sha256


def test_candump_log_decodes_with_the_dbc_alone(tmp_path):
    sc = scenario(ticks=60)
    log_path = tmp_path / "bus.log"
    run_plant(sc, can_log=log_path)
    db = cantools.database.load_file(str(ROOT / "hal/lcn.dbc"), frame_id_mask=0x780)
    floors, drives = {}, {}
    for msg in can.LogReader(str(log_path)):
        message = db.get_message_by_frame_id(msg.arbitration_id)  # masked: any node's frame
        node = msg.arbitration_id & 0x7F
        if message.name == "FLOOR":
            f = message.decode(msg.data, decode_choices=False)
            assert abs(msg.timestamp * 30 - f["seq"]) < 0.5  # stamped in simulated time (ticks < 256 here)
            floors[(f["seq"], node)] = f
        elif message.name == "DRIVE":
            d = message.decode(msg.data, decode_choices=False)
            drives[(d["tick16"], node)] = d
    sim = Simulation(sc)
    checked = 0
    for t in range(sc.ticks):
        frame = sim.sense()
        sim.think()
        for k in range(sc.robots):
            f = floors[(t, k + 1)]
            assert [f["floor_a"], f["floor_b"], f["floor_c"], f["obstacle"]] == [*frame.floor[3 * k : 3 * k + 3], frame.obstacle[k]]
            d = drives[(t, k + 1)]
            assert (d["v"], d["w"], d["led"]) == (sim.cmd_v[k], sim.cmd_w[k], sim.cmd_led[k])
            checked += 1
        sim.act()
    assert checked == sc.ticks * sc.robots


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_can_log_other_formats_read_back(tmp_path, suffix):
    path = tmp_path / f"bus{suffix}"
    plant, _ = run_plant(scenario(ticks=20), can_log=path)
    frames = list(can.LogReader(str(path)))
    assert len(frames) == plant.bus.frames
    assert {m.arbitration_id for m in frames} >= {wire.SYNC, wire.can_id(wire.DRIVE, 8)}


def test_hosts_come_from_the_registry_by_name():
    """simhost.links.HOSTS names every host lcn run --host offers; each imports as its class."""
    import argparse

    from hal.errors import InitError
    from simhost.links import HOSTS, Host, host_class
    from tools.run import add_arguments

    assert set(HOSTS) == {"sim", "can", "serial"}
    for name in HOSTS:
        cls = host_class(name)
        assert issubclass(cls, Host) and cls.name == name
    with pytest.raises(InitError, match="no host 'usb': choose one of can, serial, sim"):
        host_class("usb")
    run = argparse.ArgumentParser()
    add_arguments(run)
    assert next(a for a in run._actions if a.dest == "host").choices == tuple(HOSTS)  # what lcn run offers


@pytest.mark.slow
def test_cli_host_can_writes_the_link_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert lcn(["run", "--host", "can", "--ticks", "100", "--no-png", "--quiet", "--out", str(out),
                "--fault-drop", "0.05"]) == 0
    text = capsys.readouterr().out
    assert "deadline(s) missed" in text and "faults injected" in text
    link = json.loads((out / "summary.json").read_text())["link"]
    assert link["faults"]["drop_p"] == 0.05 and link["bus"]["load"] > 0


@pytest.mark.parametrize("argv, needle", [
    (["--fault-drop", "0.1"], "add --host can"),
    (["--host", "can", "--fault-drop", "1.5"], "probability 0..1"),
    (["--host", "can", "--nodes", "external"], "virtual bus lives in one process"),
    (["--host", "can", "--can-option", "nonsense"], "KEY=VALUE"),
    (["--host", "can", "--can-interface", "no-such-bus", "--can-channel", "x"], "no-such-bus"),
    (["--host", "can", "--can-log", "bus.txt"], ".log (candump), .asc or .blf"),
    (["--host", "can", "--robots", "128"], "addresses nodes 1..127 only"),
    (["--host", "can", "--deadline-ms", "nan"], "'--deadline-ms' must be a finite number in (0, 600000] ms"),
    (["--host", "can", "--deadline-ms", "inf"], "got inf"),
    (["--host", "can", "--deadline-ms", "1e400"], "got inf"),
    (["--host", "can", "--deadline-ms", "-5"], "got -5.0"),
    (["--host", "can", "--boot-timeout", "nan"], "'--boot-timeout' must be a finite number in (0, 3600] s"),
])
def test_cli_host_can_refuses_bad_options_in_one_line(tmp_path, capsys, argv, needle):
    rc = lcn(["run", "--ticks", "10", "--no-png", "--quiet", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert needle in err[-1] and err[-1].startswith("lcn run: error:")


def socketcan_interfaces() -> list[str]:
    """CAN network interfaces that are up (ARPHRD_CAN = 280), e.g. can0 or vcan0."""
    found = []
    for dev in Path("/sys/class/net").glob("*"):
        try:
            if (dev / "type").read_text().strip() == "280" and (dev / "operstate").read_text().strip() != "down":
                found.append(dev.name)
        except OSError:
            continue
    return sorted(found)


def test_socketcan_bus_gives_the_in_process_trace_where_one_exists():
    names = socketcan_interfaces()
    if not names:
        pytest.skip("no SocketCAN interface is up on this machine (ip link add vcan0 type vcan; ip link set vcan0 up)")
    sc = scenario(ticks=100)
    a, b = open_can("socketcan", names[0]), open_can("socketcan", names[0])
    plant = BusPlant(sc, a, local_transport=b)
    try:
        result = plant.run(record_every=50)
        plant.finish()
    finally:
        plant.close()
    assert result.trace_sha256 == Simulation(sc).run(record_every=50).trace_sha256


def test_a_reading_that_does_not_fit_its_frame_is_one_line_naming_the_robot_field_and_value(tmp_path, capsys,
                                                                                            monkeypatch):
    real = BusPlant.sense

    def sense(self):
        frame = real(self)
        if self.clock.tick == 15:  # robot 7 is seen left of the arena's edge
            _, y, h = frame.pose[7]
            frame.pose[7] = (-1, y, h)
        return frame

    monkeypatch.setattr(BusPlant, "sense", sense)
    rc = lcn(["run", "--host", "can", "--ticks", "40", "--no-png", "--quiet", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3, err
    assert err[-1] == ("lcn run: error: tick 15: the POSE frame for robot 7 (node 8): field x = -1 does not fit its "
                       "range (0..65535 mm); the robot left the arena or the physics is wrong")
    assert not any("Traceback" in line or "internal" in line for line in err)


def test_unfit_reading_names_the_first_field_out_of_range_and_a_value_of_the_wrong_type():
    import numpy as np

    from simhost.reading_range import ReadingRangeError, unfit_reading

    e = unfit_reading(wire.M_FLOOR, [3, 512, 2000, -4, 0, 0, 0, 0], 2, 9)
    assert isinstance(e, ReadingRangeError) and e.exit_code == 3
    assert str(e).startswith("tick 9: the FLOOR frame for robot 1 (node 2): field floor_b = 2000 does not fit its range "
                             "(0..1023 adc); the floor model")
    e = unfit_reading(wire.M_POSE, [3, np.int64(5), 7, 0, 0, 0, 0, 0], 1, 0)
    assert "field x = np.int64(5) (int64, not an int)" in str(e) or "field x = 5 (int64, not an int)" in str(e)
    e = unfit_reading(wire.M_SYNC, [-1, 0, 0, 0, 0, 0, 0, 0], 0, 4)
    assert str(e).startswith("tick 4: the SYNC frame for every node: field tick = -1 does not fit its range")
