"""Hardware in the loop across processes: `lcn node` processes on a socketcand hub (simhost.socketcand),
the plant in this process. Slow (process start-up), kept in CI."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from simhost.plant import BusPlant
from simhost.scenario import load_scenario
from simhost.sim import Simulation
from simhost.socketcand import SocketcandHub
from simhost.transport import open_can

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.hil]


def start_nodes(port: int, ids: str, controller: str = "hrsf-hardcoded") -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "node", "--node-id", ids, "--controller", controller, "--quiet",
         "--can-interface", "socketcand", "--can-option", f"port={port}", "--timeout", "300"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


@pytest.fixture
def hub():
    with SocketcandHub() as h:
        yield h


def plant_bus(port: int):
    return open_can("socketcand", "can0", host="127.0.0.1", port=port, tcp_tune=True)


def run_node_processes(hub, sc, groups: list[str]):
    """One `lcn node` process per id group on the hub, the plant here for sc.ticks; the plant (its
    summary), the result and each process's (stdout, stderr), every process having exited 0."""
    procs = [start_nodes(hub.port, ids) for ids in groups]
    try:
        plant = BusPlant(sc, plant_bus(hub.port), deadline_s=5.0, boot_timeout_s=60.0)
        try:
            result = plant.run(record_every=100)
            plant.finish()
        finally:
            plant.close()
        outs = [p.communicate(timeout=60) for p in procs]
    finally:
        for p in procs:
            p.kill()
    assert all(p.returncode == 0 for p in procs), [o[1][-500:] for o in outs]
    return plant, result, outs


def test_eight_node_processes_give_the_in_process_trace(hub):
    sc = load_scenario(None).with_overrides(ticks=1000)
    plant, result, outs = run_node_processes(hub, sc, [str(i) for i in range(1, 9)])
    assert result.trace_sha256 == Simulation(sc).run(record_every=100).trace_sha256
    link = plant.link_summary(result.wall_s)
    assert link["missed_deadlines"] == 0 and link["nodes"] == "external"
    assert "1,000 steps" in outs[0][0] and "stopped by the plant" in outs[0][0]


def test_a_node_killed_and_restarted_mid_run_is_stopped_then_rejoins(hub):
    sc = load_scenario(None).with_overrides(ticks=100000)
    others = start_nodes(hub.port, "1,2,4-8")
    third = start_nodes(hub.port, "3")
    restarted = None
    try:
        # A lost node is not waited for, so a generous deadline costs only lost_after ticks of it, and
        # keeps a 2-core machine starting a new Python process from starving the live nodes.
        plant = BusPlant(sc, plant_bus(hub.port), deadline_s=1.0, boot_timeout_s=60.0)
        try:
            for _ in range(100):
                plant.step()
            st = plant.nodes[2]
            assert st.missed == 0 and st.answered == 100
            third.send_signal(signal.SIGKILL)  # power cut: no goodbye
            third.wait(timeout=10)
            for _ in range(30):
                plant.step()
            assert st.missed >= 25 and plant.lost[2]
            killed_answers = st.answered
            restarted = start_nodes(hub.port, "3")
            t_end = time.monotonic() + 90
            while st.answered == killed_answers and time.monotonic() < t_end:
                plant.step()
            for _ in range(50):
                plant.step()
            plant.finish()
        finally:
            plant.close()
        others.communicate(timeout=60)
        out, err = restarted.communicate(timeout=60)
    finally:
        for p in (others, third, restarted):
            if p is not None:
                p.kill()
    assert st.restarts == 1
    assert st.answered >= killed_answers + 50, err[-500:]
    assert st.watchdog_stops == st.missed and st.missed >= 30
    assert plant.max_command_age == 0
    assert not plant.lost[2]
    # The other robots never missed a tick.
    assert all(plant.nodes[k].missed == 0 for k in range(8) if k != 2)


@pytest.mark.parametrize("loss", [0.0, 0.1])
def test_tracker_free_node_processes_read_the_messages_off_the_hub_with_the_in_process_trace(hub, loss):
    """Messages through the socketcand hub: two node processes of four nodes each, so that a node
    hears its peers' MSG_TX both from its own process (simhost.node.NodeGroup) and from the other
    (the hub), and the plant names them in TRACK_DELIVER (one or two messages) and MSG_DELIVER
    frames (hal.link)."""
    sc = load_scenario(None).with_overrides(ticks=400, params=(("tracker", 0),), radio_loss=loss)
    plant, result, outs = run_node_processes(hub, sc, ["1-4", "5-8"])
    sim = Simulation(sc)
    assert result.trace_sha256 == sim.run(record_every=100).trace_sha256
    link = plant.link_summary(result.wall_s)
    assert link["missed_deadlines"] == 0 and link["malformed_frames"] == 0 and link["nodes"] == "external"
    r = link["radio"]
    assert r["messages_sent"] == sim.radio.sent == 8 * sc.ticks
    assert r["deliveries_direct"] > 0 and r["deliveries_relayed"] == 0 and "MSG_RX" not in link["bus"]["messages"]
    assert r["track_delivers"] == link["bus"]["messages"]["TRACK_DELIVER"]["frames"] > 0
    assert "malformed" not in outs[0][1] + outs[1][1]
    if loss:
        assert sim.radio.lost > 0
