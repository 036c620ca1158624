"""simhost.socketcand: python-can's own socketcand client talks through the hub (ids, data, DLC,
channels, no echo to the sender, no loss, order), bad clients are answered or dropped without
hurting the others, and `lcn can-hub` starts, reports, and fails in one line."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from simhost.socketcand import SocketcandHub

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parent.parent


def bus(hub: SocketcandHub, channel: str = "can0", **kw) -> can.BusABC:
    return can.Bus(interface="socketcand", host="127.0.0.1", port=hub.port, channel=channel, **kw)


def recv_n(b: can.BusABC, n: int, timeout: float = 5.0) -> list[can.Message]:
    got = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        m = b.recv(0.2)
        if m is not None:
            got.append(m)
    return got


def assert_nothing(b: can.BusABC, wait: float = 0.3) -> None:
    m = b.recv(wait)
    assert m is None, m


def same(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id == b.arbitration_id and a.is_extended_id == b.is_extended_id
            and a.dlc == b.dlc and bytes(a.data) == bytes(b.data))


MSGS = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=[1, 2, 3]),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=[]),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=[0x00, 0x0A, 0xFF, 0x10, 0x01, 0xA0, 0x5A, 0xFE]),
    can.Message(arbitration_id=0x005, is_extended_id=False, data=[0]),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=[0xDE, 0xAD]),
    can.Message(arbitration_id=0x00000001, is_extended_id=True, data=[]),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=list(range(8))),
    can.Message(arbitration_id=0x00000123, is_extended_id=True, data=[9]),  # same number, extended
]


class Raw:
    """A hand-written socketcand client on a plain TCP socket."""

    def __init__(self, hub: SocketcandHub | int, rcvbuf: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(5.0)
        self.sock.connect(("127.0.0.1", hub if isinstance(hub, int) else hub.port))
        self.buf = b""
        assert self.token() == b"< hi >"

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def token(self) -> bytes:
        while b">" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("hub closed the connection")
            self.buf += chunk
        end = self.buf.index(b">") + 1
        tok, self.buf = self.buf[:end].strip(), self.buf[end:]
        return tok

    def ask(self, data: bytes) -> bytes:
        self.send(data)
        return self.token()

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def hub():
    with SocketcandHub() as h:
        yield h


def test_two_clients_both_directions_exact_frames(hub):
    a, b = bus(hub), bus(hub)
    try:
        for m in MSGS:
            a.send(m)
        got = recv_n(b, len(MSGS))
        assert len(got) == len(MSGS)
        for sent, rx in zip(MSGS, got):
            assert same(sent, rx), (sent, rx)
            assert rx.is_rx and rx.channel == "can0"
            assert abs(rx.timestamp - time.time()) < 60  # the hub's wall clock
        assert_nothing(a)  # the sender does not hear itself
        for m in reversed(MSGS):
            b.send(m)
        got = recv_n(a, len(MSGS))
        assert [(r.arbitration_id, r.is_extended_id, r.dlc, bytes(r.data)) for r in got] == \
            [(m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data)) for m in reversed(MSGS)]
        assert_nothing(b)
        assert hub.frames_in == 2 * len(MSGS) and hub.frames_out == 2 * len(MSGS) and hub.errors == 0
    finally:
        a.shutdown()
        b.shutdown()


def test_three_clients_each_hears_the_other_two(hub):
    buses = [bus(hub) for _ in range(3)]
    try:
        for k, b in enumerate(buses):
            b.send(can.Message(arbitration_id=0x100 + k, is_extended_id=False, data=[k, 0xAA]))
            b.send(can.Message(arbitration_id=0x18DA0000 + k, is_extended_id=True, data=[]))
        for k, b in enumerate(buses):
            got = recv_n(b, 4)
            assert len(got) == 4
            others = [j for j in range(3) if j != k]
            assert sorted((m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got) == sorted(
                [(0x100 + j, False, bytes([j, 0xAA])) for j in others]
                + [(0x18DA0000 + j, True, b"") for j in others])
            assert_nothing(b, 0.1)
        assert hub.clients == 3 and hub.frames_out == 12
    finally:
        for b in buses:
            b.shutdown()


def test_channels_are_separate_buses(hub):
    a0, b0, a1, b1 = bus(hub, "can0"), bus(hub, "can0"), bus(hub, "can1"), bus(hub, "can1")
    try:
        a0.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=[0]))
        a1.send(can.Message(arbitration_id=0x11, is_extended_id=False, data=[1]))
        assert [m.arbitration_id for m in recv_n(b0, 1)] == [0x10]
        assert [m.arbitration_id for m in recv_n(b1, 1)] == [0x11]
        for b in (a0, b0, a1, b1):
            assert_nothing(b, 0.15)
    finally:
        for b in (a0, b0, a1, b1):
            b.shutdown()


def test_garbage_gets_an_error_and_the_others_keep_working(hub):
    a, b = bus(hub), bus(hub)
    raw = Raw(hub)
    try:
        assert raw.ask(b"< send 123 1 1 >").startswith(b"< error ")  # before open
        assert raw.ask(b"< rawmode >").startswith(b"< error ")
        assert raw.ask(b"< open can0 >") == b"< ok >"
        assert raw.ask(b"< open can1 >").startswith(b"< error ")
        for bad in (b"hello >", b"<>", b"< frobnicate now >", b"< send >", b"< send xyz 1 1 >",
                    b"< send 123 2 1 >", b"< send 123 9 1 2 3 4 5 6 7 8 9 >", b"< send 800 0 >",
                    b"< send 12345 0 >", b"< send 123 1 100 >", b"< send 123 1 zz >",
                    b"\xff\xfe\x00 garbage < \x80 >", b"< send 3FFFFFFF 0 >"):
            reply = raw.ask(bad)
            assert reply.startswith(b"< error ") and reply.endswith(b" >"), (bad, reply)
            assert reply.count(b"<") == 1, reply
        assert raw.ask(b"< echo >") == b"< echo >"
        a.send(MSGS[2])
        assert same(recv_n(b, 1)[0], MSGS[2])
        assert raw.ask(b"< rawmode >") == b"< ok >"
        raw.send(b"< send 7ff 2 a 0b >\n< send 1abcdef0 0  >")  # lower case, unpadded bytes, newline between
        got = recv_n(a, 2) + recv_n(b, 0)
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == \
            [(0x7FF, False, b"\x0a\x0b"), (0x1ABCDEF0, True, b"")]
        assert len(recv_n(b, 2)) == 2
        b.send(MSGS[4])
        assert raw.token().startswith(b"< frame 1ABCDEF0 ") and same(recv_n(a, 1)[0], MSGS[4])
        assert hub.errors == 3 + 13
        # a run of bytes with no '>' at all is told off once it passes max_line, and discarded
        raw.send(b"x" * (hub.max_line + 10))
        assert raw.token().startswith(b"< error ")
        assert raw.ask(b"< echo >") == b"< echo >"
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()


def test_client_leaving_mid_stream_does_not_stop_the_hub(hub):
    a, b = bus(hub), bus(hub)
    leaver = Raw(hub)
    try:
        assert leaver.ask(b"< open can0 >") == b"< ok >"
        assert leaver.ask(b"< rawmode >") == b"< ok >"
        stop = threading.Event()
        midway = threading.Event()

        def stream() -> None:
            for k in range(3000):
                a.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=k.to_bytes(2, "big")))
                if k == 300:
                    midway.set()
            stop.set()

        t = threading.Thread(target=stream)
        t.start()
        # Leave once the stream is under way (an event, not a sleep): the hub then holds
        # frames for the leaver, which never reads them.
        assert midway.wait(30)
        leaver.send(b"< send 123 4 1 2")  # half a command, then gone with frames still queued for it
        leaver.close()
        t.join(30)
        assert stop.is_set()
        got = recv_n(b, 3000, timeout=20)
        assert [int.from_bytes(m.data, "big") for m in got] == list(range(3000))
        late = bus(hub)  # the hub still accepts newcomers
        b.send(MSGS[0])
        assert same(recv_n(late, 1)[0], MSGS[0])
        late.shutdown()
        deadline = time.monotonic() + 5
        while hub.clients != 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hub.clients == 2 and hub.accepted == 4 and hub.dropped == 0
    finally:
        a.shutdown()
        b.shutdown()


def test_twenty_thousand_frames_in_order_to_two_receivers(hub):
    tx, r1, r2 = bus(hub), bus(hub), bus(hub)
    n = 20000
    try:
        for k in range(n):
            ext = k % 5 == 0
            tx.send(can.Message(arbitration_id=(0x1000000 + k) if ext else (k & 0x7FF), is_extended_id=ext,
                                data=k.to_bytes(3, "big")[: k % 4]))
        for r in (r1, r2):
            got = recv_n(r, n, timeout=60)
            assert len(got) == n
            for k, m in enumerate(got):
                ext = k % 5 == 0
                assert m.is_extended_id == ext
                assert m.arbitration_id == ((0x1000000 + k) if ext else (k & 0x7FF))
                assert bytes(m.data) == k.to_bytes(3, "big")[: k % 4] and m.dlc == k % 4
        assert hub.frames_in == n and hub.frames_out == 2 * n and hub.dropped == 0
    finally:
        for b in (tx, r1, r2):
            b.shutdown()


def test_joining_while_traffic_flows(hub):
    """python-can reads the rawmode reply with one recv(); frames must not ride along with it."""
    a, b = bus(hub), bus(hub)
    stop = threading.Event()

    def stream() -> None:
        k = 0
        while not stop.is_set():
            a.send(can.Message(arbitration_id=0x300, is_extended_id=False, data=[k & 0xFF]))
            k += 1
            if k % 50 == 0:
                time.sleep(0.001)

    t = threading.Thread(target=stream)
    t.start()
    joined = []
    try:
        for _ in range(5):
            joined.append(bus(hub))  # raises CanError if "< ok >" came with a frame stuck to it
        for j in joined:
            assert len(recv_n(j, 10)) == 10
    finally:
        stop.set()
        t.join(10)
        for x in [a, b] + joined:
            x.shutdown()


@pytest.mark.slow
def test_a_reader_that_stalls_is_dropped():
    with SocketcandHub(max_buffer=64 << 10) as hub:
        b = bus(hub)
        stuck = Raw(hub, rcvbuf=4096)
        sender = Raw(hub)
        try:
            assert stuck.ask(b"< open can0 >") == b"< ok >"
            assert stuck.ask(b"< rawmode >") == b"< ok >"
            assert sender.ask(b"< open can0 >") == b"< ok >"
            # 500 frames (24 kB of frame lines) at a time: one burst alone never overflows 64 KiB
            batch = b"".join(b"< send 123 8 %x 1 2 3 4 5 6 7 >" % (k & 0xFF) for k in range(500))
            deadline = time.monotonic() + 20
            rounds = 0
            while hub.dropped == 0 and time.monotonic() < deadline:
                sender.send(batch)
                assert len(recv_n(b, 500, timeout=10)) == 500  # b keeps up
                rounds += 1
            assert hub.dropped == 1 and rounds > 1
            assert hub.clients == 2
            sender.send(b"< send 42 1 7 >")
            m = recv_n(b, 1)[0]  # the bus goes on without it
            assert (m.arbitration_id, bytes(m.data)) == (0x42, b"\x07")
        finally:
            stuck.close()
            sender.close()
            b.shutdown()


def test_stop_closes_clients_and_frees_the_port():
    hub = SocketcandHub()
    port = hub.start()
    raw = Raw(hub)
    hub.stop()
    assert raw.sock.recv(100) == b""  # closed by the hub
    raw.close()
    again = SocketcandHub(port=port)  # the port is free again
    assert again.start() == port
    again.stop()


def lcn_command() -> list[str]:
    script = Path(sys.executable).parent / "lcn"
    return [str(script)] if script.exists() else [sys.executable, "-m", "tools.cli"]


def test_lcn_can_hub_port_in_use_is_one_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        proc = subprocess.run(lcn_command() + ["can-hub", "--port", str(port)], cwd=ROOT, capture_output=True,
                              text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lcn can-hub: error: cannot listen on 127.0.0.1:"), proc.stderr


def test_lcn_can_hub_refuses_a_remote_host_without_allow_remote():
    proc = subprocess.run(lcn_command() + ["can-hub", "--bind", "0.0.0.0", "--port", "0"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--allow-remote" in lines[0], proc.stderr


def test_lcn_can_hub_serves_then_reports_on_interrupt():
    proc = subprocess.Popen(lcn_command() + ["can-hub", "--port", "0"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first.startswith("lcn can-hub: socketcand hub on 127.0.0.1:"), first
        port = int(first.split("127.0.0.1:")[1].split()[0])
        assert f"interface=socketcand host=127.0.0.1 port={port} channel=can0" in first
        a = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can0")
        b = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can0")
        a.send(MSGS[0])
        assert same(recv_n(b, 1)[0], MSGS[0])
        a.shutdown()
        b.shutdown()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert out.strip().splitlines()[-1].startswith("lcn can-hub: stopped after ")
    assert "2 clients, 1 frames in, 1 frames out, 0 errors, 0 dropped" in out
