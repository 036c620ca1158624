"""When the socketcand hub goes away mid-run, everything on it stops with one line and a non-zero
exit: `lcn node` (it spun at 96% CPU before), `lcn run --host can` with local or external nodes
(it exited 0 in silence before: the CLI reads a BrokenPipeError as a closed stdout), and a
CanTransport in this process. Network traffic stays on 127.0.0.1; every wait is bounded."""

from __future__ import annotations

import os
import resource
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hal.errors import LinkError
from simhost.socketcand import MIN_BUFFER, SocketcandHub
from simhost.transport import open_can
from tests.test_hub_abuse import wait_for

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parents[1]
LCN = [sys.executable, "-m", "tools.cli"]


def hub_option(hub: SocketcandHub) -> list[str]:
    return ["--can-interface", "socketcand", "--can-option", f"port={hub.port}"]


def the_end_line(hub: SocketcandHub) -> str:
    return f"the connection to the CAN hub at 127.0.0.1:{hub.port} ended"


def check_exit(proc: subprocess.Popen, command: str, hub: SocketcandHub, timeout: float = 30.0) -> str:
    """The process exits 2 within `timeout` with one error line naming the hub; returns stderr."""
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"lcn {command} did not exit within {timeout} s of the hub's end")
    assert proc.returncode == 2, err
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if line.startswith(f"lcn {command}: error:")]
    assert len(errors) == 1 and errors[0] == err.strip().splitlines()[-1], err
    assert errors[0].startswith(f"lcn {command}: error: socketcand:can0: {the_end_line(hub)}"), err
    assert "lcn can-hub" in errors[0]  # says what to do
    return err


def test_a_transport_raises_one_line_when_the_hub_stops_on_recv_and_on_send():
    hub = SocketcandHub()
    hub.start()
    a = open_can("socketcand", "can0", host="127.0.0.1", port=hub.port, tcp_tune=True)
    b = open_can("socketcand", "can0", host="127.0.0.1", port=hub.port, tcp_tune=True)
    try:
        assert wait_for(lambda: hub.clients == 2, 5)
        time.sleep(hub.join_quiet_s + 0.05)
        a.send(0x123, b"\x01")
        assert b.recv(5.0) == (0x123, b"\x01")
        hub.stop()
        with pytest.raises(LinkError, match=the_end_line(hub)) as info:
            b.recv(5.0)  # at once, not after 5 s of None
        assert "\n" not in str(info.value)
        with pytest.raises(LinkError, match=the_end_line(hub)):
            for _ in range(50):  # the first send after the peer closed may still be accepted by the kernel
                a.send(0x123, b"\x02")
                time.sleep(0.01)
    finally:
        a.close()
        b.close()
        hub.stop()


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_a_node_whose_hub_dies_exits_with_one_line():
    hub = SocketcandHub()
    hub.start()
    node = subprocess.Popen(LCN + ["node", "--node-id", "1-8", "--controller", "hrsf-hardcoded", *hub_option(hub),
                                   "--timeout", "120"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        ready, _, _ = select.select([node.stderr], [], [], 30)
        assert ready and "waiting for the plant" in node.stderr.readline()  # type: ignore[union-attr]
        hub.stop()
        check_exit(node, "node", hub)
    finally:
        if node.poll() is None:
            node.kill()
            node.communicate()
        hub.stop()


@pytest.mark.slow
@pytest.mark.parametrize("nodes", ["local", "external"])
def test_lcn_run_whose_hub_dies_mid_run_exits_2_with_one_line(tmp_path, nodes):
    hub = SocketcandHub()
    hub.start()
    procs: list[subprocess.Popen] = []
    try:
        if nodes == "external":
            procs.append(subprocess.Popen(LCN + ["node", "--node-id", "1-8", "--controller", "hrsf-hardcoded",
                                                 *hub_option(hub), "--timeout", "120", "--quiet"],
                                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        run = subprocess.Popen(LCN + ["run", "--host", "can", "--nodes", nodes, *hub_option(hub), "--ticks", "100000",
                                      "--out", str(tmp_path / "run"), "--no-png", "--quiet", "--deadline-ms", "2000"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(run)
        # mid-run: the boot is over and ticks are flowing
        assert wait_for(lambda: hub.frames_in > 3000 or run.poll() is not None, 60), hub.counters()
        assert run.poll() is None, run.communicate()
        hub.stop()
        check_exit(run, "run", hub)
        if nodes == "external":
            check_exit(procs[0], "node", hub)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
        hub.stop()


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the hub's CPU time from /proc")
def test_lcn_can_hub_out_of_file_descriptors_keeps_serving_and_logs_once():
    """A real EMFILE: the hub's process may open 40 files; 60 clients try to join."""
    def low_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (40, 40))

    hub = subprocess.Popen(LCN + ["can-hub", "--port", "0"], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, preexec_fn=low_limit)
    clients: list[socket.socket] = []
    try:
        first = hub.stdout.readline()  # type: ignore[union-attr]
        assert first.startswith("lcn can-hub: socketcand hub on 127.0.0.1:"), first
        port = int(first.split("127.0.0.1:")[1].split()[0])
        started = cpu_seconds(hub.pid)
        for _ in range(60):
            s = socket.create_connection(("127.0.0.1", port), timeout=5)  # the kernel's backlog takes them all
            clients.append(s)
        time.sleep(1.5)  # the hub has been out of descriptors for a while
        assert hub.poll() is None
        assert cpu_seconds(hub.pid) - started < 0.75  # not a busy loop (a whole core for 1.5 s before)
        served = 0
        for s in clients[:20]:
            try:
                if s.recv(16) == b"< hi >":
                    served += 1
            except OSError:
                pass
        assert served >= 10  # those it could take were served
        for s in clients:
            s.close()
        clients.clear()
        hub.send_signal(2)
        out, err = hub.communicate(timeout=20)
    finally:
        for s in clients:
            s.close()
        if hub.poll() is None:
            hub.kill()
            hub.communicate()
    lines = err.strip().splitlines()
    assert len([ln for ln in lines if "cannot accept" in ln]) >= 1
    assert len(lines) <= 5, lines  # once per episode, not once per try (54 MB of log before)
    assert "failed accepts" in out.strip().splitlines()[-1]


@pytest.mark.slow
def test_a_flood_does_not_get_the_plant_or_a_node_dropped(tmp_path, caplog):
    """Before, the hub dropped the plant (the slowest reader of the flood) and the plant exited 0.
    Now the flooder is held back (and dropped if it keeps on): the run ends as in process."""
    import json
    import logging

    from simhost.scenario import load_scenario
    from simhost.sim import Simulation

    caplog.set_level(logging.WARNING, logger="simhost.socketcand")
    hub = SocketcandHub(max_buffer=MIN_BUFFER)  # the old hub dropped whichever receiver passed it first
    hub.start()
    out = tmp_path / "run"
    procs: list[subprocess.Popen] = []
    flooder = None
    try:
        procs.append(subprocess.Popen(LCN + ["node", "--node-id", "1-8", "--controller", "hrsf-hardcoded",
                                             *hub_option(hub), "--timeout", "120", "--quiet"],
                                      cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        run = subprocess.Popen(LCN + ["run", "--host", "can", "--nodes", "external", *hub_option(hub), "--ticks", "600",
                                      "--out", str(out), "--no-png", "--quiet", "--deadline-ms", "5000"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(run)
        assert wait_for(lambda: hub.frames_in > 2000 or run.poll() is not None, 60), hub.counters()
        assert run.poll() is None, run.communicate()
        flooder = socket.create_connection(("127.0.0.1", hub.port), timeout=10)
        flooder.sendall(b"< open can0 >")
        flood = b"< send 7ff 8 1 2 3 4 5 6 7 8 >" * 20000  # 600 kB a go, as fast as TCP takes it
        try:
            for _ in range(5):
                flooder.sendall(flood)
        except OSError:  # dropped as a flooder
            pass
        stdout, err = run.communicate(timeout=120)
        assert run.returncode == 0, (hub.counters(), err[-2000:], [r.getMessage() for r in caplog.records])
        procs[0].communicate(timeout=60)
    finally:
        if flooder is not None:
            flooder.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
        hub.stop()
    assert run.returncode == 0, err[-2000:]
    assert procs[0].returncode == 0
    assert hub.dropped == hub.flooders <= 1  # the flooder at most: never the plant or the node
    lines = [r.getMessage() for r in caplog.records if "dropping client" in r.getMessage()]
    assert all("flooded" in line for line in lines), lines
    summary = json.loads((out / "summary.json").read_text())
    assert summary["link"]["missed_deadlines"] == 0
    sc = load_scenario(None).with_overrides(ticks=600)
    assert summary["trace_sha256"] == Simulation(sc).run(record_every=10).trace_sha256
    assert len(err.strip().splitlines()) <= 40  # the plant's log of the flood's frames stays short
