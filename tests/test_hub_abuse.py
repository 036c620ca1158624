"""The socketcand hub under abuse (simhost.socketcand): a client that never reads, one that never
reads its replies, a flooder, and running out of file descriptors. Each drops (or pauses) exactly
what misbehaves, in one log line, with memory bounded by max_buffer, while the other clients keep
getting every frame. Network traffic stays on 127.0.0.1; every loop is bounded in count and time."""

from __future__ import annotations

import errno
import logging
import socket
import threading
import time

import can
import pytest

from simhost.socketcand import MIN_BUFFER, SocketcandHub
from tests.test_socketcand import Raw as HubClient, bus, recv_n

pytestmark = pytest.mark.hil

LIMIT = MIN_BUFFER  # 64 KiB: small enough to overflow in a fraction of a second


class Raw(HubClient):
    """tests.test_socketcand's hand-written client, joined to can0 (in raw mode unless raw=False)."""

    def __init__(self, port: int, rcvbuf: int | None = None, raw: bool = True) -> None:
        super().__init__(port, rcvbuf)
        self.addr = self.sock.getsockname()
        self.send(b"< open can0 >")
        assert self.token() == b"< ok >"
        if raw:
            self.send(b"< rawmode >")
            assert self.token() == b"< ok >"


def frames(start: int, n: int) -> bytes:
    """n frame commands of 8 data bytes, numbered from `start` in bytes 0..3."""
    return b"".join(b"< send 123 8 %x %x %x %x 0 0 0 0 >" % tuple(((start + k) >> s) & 0xFF for s in (24, 16, 8, 0))
                    for k in range(n))


def wait_for(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def closed_by_hub(sock: socket.socket) -> bool:
    """True if the connection ends once what is already on its way has been read."""
    sock.settimeout(5.0)
    try:
        for _ in range(10000):
            if not sock.recv(1 << 16):
                return True
    except ConnectionResetError:
        return True
    except socket.timeout:
        return False
    return False


def drops(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "dropping client" in r.getMessage()]


@pytest.mark.slow
def test_a_client_that_never_reads_is_dropped_alone_and_its_queue_never_passes_max_buffer(caplog):
    caplog.set_level(logging.WARNING, logger="simhost.socketcand")
    with SocketcandHub(max_buffer=LIMIT) as hub:
        reader = bus(hub)
        stuck = Raw(hub.port, rcvbuf=4096)  # joins the bus, then never reads again
        sender = Raw(hub.port, raw=False)
        try:
            sent = 0
            for _ in range(200):  # 500 frames (about 24 kB of frame lines) a round
                sender.send(frames(sent, 500))
                got = recv_n(reader, 500, 10.0)
                assert [int.from_bytes(m.data[:4], "big") for m in got] == list(range(sent, sent + 500))
                sent += 500
                if hub.dropped:
                    break
            assert hub.dropped == 1 and hub.flooders == 0 and hub.clients == 2
            assert hub.peak_queue <= LIMIT
            assert closed_by_hub(stuck.sock)
            # the bus goes on without it, and the sender was never blamed
            sender.send(frames(sent, 3))
            assert [int.from_bytes(m.data[:4], "big") for m in recv_n(reader, 3, 10.0)] == [sent, sent + 1, sent + 2]
        finally:
            stuck.close()
            sender.close()
            reader.shutdown()
    lines = drops(caplog)
    assert len(lines) == 1 and str(stuck.addr) in lines[0] and "max_buffer 65536" in lines[0], lines


def test_a_client_that_never_reads_its_replies_is_dropped(caplog):
    caplog.set_level(logging.WARNING, logger="simhost.socketcand")
    with SocketcandHub(max_buffer=LIMIT) as hub:
        a, b = bus(hub), bus(hub)
        asker = Raw(hub.port, rcvbuf=4096, raw=False)
        try:
            burst = b"< echo >" * 4096  # 32 kB of commands, 32 kB of replies it never reads
            for _ in range(100):
                try:
                    asker.send(burst)
                except OSError:  # dropped: the hub closed it
                    break
                if hub.dropped:
                    break
            assert wait_for(lambda: hub.dropped == 1 and hub.clients == 2)
            assert hub.peak_queue <= LIMIT
            a.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=[7]))
            m = recv_n(b, 1, 10.0)[0]
            assert (m.arbitration_id, bytes(m.data)) == (0x42, b"\x07")
        finally:
            asker.close()
            a.shutdown()
            b.shutdown()
    lines = drops(caplog)
    assert len(lines) == 1 and "does not read its replies" in lines[0] and str(asker.addr) in lines[0], lines


class SlowReader(threading.Thread):
    """A raw client that reads, but only about 400 kB/s: it keeps up with a plant, not a flood."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.client = Raw(port, rcvbuf=4096)
        self.data = bytearray()
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        deadline = time.monotonic() + 60
        self.client.sock.settimeout(0.2)
        try:
            while not self.stop.is_set() and time.monotonic() < deadline:
                try:
                    chunk = self.client.sock.recv(1024)
                except socket.timeout:
                    continue
                if not chunk:
                    raise ConnectionError("the hub closed a slow reader")
                self.data += chunk
                time.sleep(0.0025)
        except BaseException as exc:  # reported by the test
            self.error = exc

    def ids(self) -> list[int]:
        return [int(line.split()[2], 16) for line in bytes(self.data).split(b">")[:-1] if line.strip().startswith(b"< frame")]


@pytest.mark.slow
def test_a_flooder_is_dropped_not_the_receivers_it_swamped(caplog):
    caplog.set_level(logging.WARNING, logger="simhost.socketcand")
    with SocketcandHub(max_buffer=LIMIT) as hub:
        readers = [SlowReader(hub.port) for _ in range(2)]
        plant = Raw(hub.port, raw=False)
        flooder = Raw(hub.port, raw=False)
        for r in readers:
            r.start()
        try:
            plant.send(b"< send 101 1 1 >")
            flood = b"< send 7ff 8 1 2 3 4 5 6 7 8 >" * 2000  # 60 kB a go, on and on
            deadline = time.monotonic() + 20
            try:
                while hub.dropped == 0 and time.monotonic() < deadline:
                    flooder.send(flood)
            except OSError:  # dropped while it was sending
                pass
            assert wait_for(lambda: hub.dropped == 1, timeout=5), hub.counters()
            assert hub.flooders == 1
            plant.send(b"< send 102 1 2 >")  # the bus goes on: the readers get it after the backlog
            assert wait_for(lambda: all(0x102 in r.ids() for r in readers), timeout=30), hub.counters()
            for r in readers:
                assert r.error is None, r.error
                ids = r.ids()
                assert ids[0] == 0x101 and ids[-1] == 0x102 and set(ids) == {0x101, 0x7FF, 0x102}
            assert hub.clients == 3 and hub.dropped == 1
            assert hub.peak_queue <= LIMIT
        finally:
            for r in readers:
                r.stop.set()
                r.join(10)
                r.client.close()
            plant.close()
            flooder.close()
    lines = drops(caplog)
    assert len(lines) == 1 and "flooded" in lines[0] and str(flooder.addr) in lines[0], lines


class _FailingListener:
    """The hub's listening socket, with accept() failing as it does out of file descriptors."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.failing = True
        self.calls = 0

    def accept(self):
        self.calls += 1
        if self.failing:
            raise OSError(errno.EMFILE, "Too many open files")
        return self.sock.accept()

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


@pytest.mark.slow
def test_out_of_file_descriptors_backs_off_logs_once_and_keeps_serving(caplog):
    caplog.set_level(logging.WARNING, logger="simhost.socketcand")
    hub = SocketcandHub()
    hub.listen()
    a, b = None, None
    listener = _FailingListener(hub._lsock)  # type: ignore[arg-type]
    try:
        hub.start()
        a, b = bus(hub), bus(hub)
        hub._lsock = listener  # type: ignore[assignment]
        pending = socket.create_connection(("127.0.0.1", hub.port), timeout=5)  # waits in the backlog
        for k in range(20):  # the clients already in are served as before, over about 1.5 s
            a.send(can.Message(arbitration_id=0x100 + k, is_extended_id=False, data=[k]))
            m = recv_n(b, 1, 10.0)[0]
            assert (m.arbitration_id, bytes(m.data)) == (0x100 + k, bytes([k]))
            time.sleep(0.075)
        # a busy loop would have called accept() hundreds of thousands of times, and logged each
        assert 1 <= listener.calls <= 20, listener.calls
        warnings = [r.getMessage() for r in caplog.records if "cannot accept" in r.getMessage()]
        assert len(warnings) == 1 and "Too many open files" in warnings[0], warnings
        assert hub.accept_errors == listener.calls and hub.clients == 2
        listener.failing = False  # descriptors free again: the waiting client gets in
        assert pending.recv(16) == b"< hi >"
        assert wait_for(lambda: hub.clients == 3)
        pending.close()
    finally:
        for x in (a, b):
            if x is not None:
                x.shutdown()
        hub.stop()


@pytest.mark.parametrize("bad", [0, 4096, MIN_BUFFER - 1, 2.5e6])
def test_max_buffer_is_refused_below_the_minimum_or_not_whole(bad):
    with pytest.raises(ValueError, match="max_buffer"):
        SocketcandHub(max_buffer=bad)  # type: ignore[arg-type]
