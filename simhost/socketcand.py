"""A socketcand-protocol CAN hub on 127.0.0.1: CAN nodes in other processes share one virtual bus.

Holds `SocketcandHub`, a TCP server speaking enough of the socketcand protocol (ASCII tokens
`< ... >`, github.com/linux-can/socketcand) for python-can's own client to join it::

    can.Bus(interface="socketcand", host="127.0.0.1", port=P, channel="can0")

Protocol, as python-can's client (can/interfaces/socketcand/socketcand.py) uses it:

    hub -> client   < hi >                         on connect
    client -> hub   < open CHANNEL >               any name; -> < ok >   (BCM mode: no frames yet)
    client -> hub   < rawmode >                    -> < ok >; from now on the client receives frames
    client -> hub   < send ID LEN B0 B1 ... >      ID 3 hex digits (standard) or 8 (extended);
                                                   LEN 0..8; bytes in hex, with or without leading 0
    hub -> client   < frame ID SEC.USEC HEX >      to every OTHER raw client on the same channel;
                                                   ID 3 or 8 upper-case hex digits, HEX the data
                                                   as one run of 2-digit hex (empty for 0 bytes)
    client -> hub   < echo >                       -> < echo >
    client -> hub   < bcmmode >                    -> < ok >; stops receiving frames
    anything else   -> < error TEXT >              the client stays connected

Quirks of python-can's client the hub is built around: it reads each handshake reply with one
recv(256) and compares it to "< hi >" / "< ok >" exactly, so a frame that arrived in the same
read would fail the handshake; the hub therefore holds (queues, never drops) frames for a newly
raw client for `join_quiet_s`. It tells an extended id from a standard one only by the id's
length (8 digits vs 3), and it splits a frame at its first three spaces, so the data must be one
unspaced hex run and a 0-byte frame must still carry the space before the empty run. It treats
`< error ... >` as an error frame and raises CanError from recv(), which is why only the client
that sent a bad command is told. The timestamp is the hub's wall-clock time when it read the
frame (one per socket read). Without `tcp_tune=True` the client leaves Nagle's algorithm on, so
its second small send waits for the hub's ACK; the hub sets TCP_QUICKACK after every read so that
ACK is not delayed (about 5x less latency per tick of small frames in a lockstep loop).

One thread, non-blocking sockets and `selectors`; each client has an output queue flushed when
its socket is writable, and no queue (frames, replies) ever grows past `max_buffer`:

- a receiver whose queue passes half of `max_buffer` while its socket has taken nothing for
  `stall_s` is not reading: it is dropped;
- otherwise the channel's dominant sender (more than half of its frame bytes in the last
  0.5..1 s) is paused: the hub stops reading from it, so TCP holds it back, until every
  receiver is under a quarter of `max_buffer` again. A sender held back for `stall_s` in all
  by receivers that kept reading is a flooder: it is dropped. A receiver that holds it back
  and stops reading is dropped after `stall_s`, and the sender goes on;
- a frame that does not fit a queue at all drops that receiver (it is slower than even the
  traffic left after the pause).

A lockstep plant sends a tick's frames and waits for the answers, so its traffic never fills a
reading node's queue; a burst (a Q-table transfer) is paused for a moment at most. Each drop is
one log line and counted.

A client that does not read its own replies (`< echo >` on and on) is dropped when they pass
`max_buffer`. Running out of file descriptors (EMFILE on accept) pauses accepting with a
back-off (0.05 s doubling to 1 s) and logs once per episode (at most once a minute), instead of
a busy loop. The hub has no authentication: any process that reaches its port can send frames
to every client.

The hub is one class of about 550 lines because its loop, its per-client queues and its flow
control (pausing a sender, dropping a stalled reader) share the clients' state on the hot path;
the protocol's grammar is the part above, the local-only addresses are simhost.loopback.

Standard library only; it must not import `tools`.
"""

from __future__ import annotations

import errno
import logging
import selectors
import socket
import threading
import time

from hal.errors import InitError

__all__ = ["SocketcandHub", "MIN_BUFFER"]

log = logging.getLogger(__name__)

_HI = b"< hi >"
_OK = b"< ok >"
_ECHO = b"< echo >"
_QUICKACK = getattr(socket, "TCP_QUICKACK", None)
_PRINTABLE = frozenset(range(0x20, 0x7F)) - {ord("<"), ord(">")}
#: Seconds per window of the senders' byte counts (a flooder is judged on the last one or two).
_SHARE_WINDOW_S = 0.5
#: Accept back-off after EMFILE and the like: first pause, longest pause (seconds).
_ACCEPT_PAUSE_S = 0.05
_ACCEPT_PAUSE_MAX_S = 1.0
#: An episode is logged if none was in this many seconds (a limit that flaps would log each time).
_ACCEPT_LOG_EVERY_S = 60.0
#: accept() errors that concern one connection only (it went away before it was taken).
_ACCEPT_TRANSIENT = frozenset({errno.ECONNABORTED, errno.EPROTO, errno.EINTR})
#: How often (seconds) paused senders are judged while any is paused.
_PAUSE_CHECK_S = 0.05
#: Error replies per socket read; more in the same read are counted, not answered.
_ERRORS_PER_READ = 16
#: The smallest max_buffer: a tick of 127 robots' frames must fit with room to spare.
MIN_BUFFER = 64 << 10


def _error_line(text: str) -> bytes:
    clean = bytes(b if b in _PRINTABLE else 0x3F for b in text.encode("ascii", "replace")[:80])
    return b"< error " + clean + b" >"


class _Client:
    """One TCP connection and its protocol state (plain attributes: this is the hot path)."""

    __slots__ = ("sock", "addr", "inbuf", "out", "channel", "raw", "hold_until", "writing", "closed",
                 "progress", "window", "fed_cur", "fed_prev", "paused", "registered", "held_s", "checked", "resumed")

    def __init__(self, sock: socket.socket, addr: object, now: float) -> None:
        self.sock = sock
        self.addr = addr
        #: bytes after the last '>' read so far
        self.inbuf = b""
        #: bytes queued for this client, not yet accepted by its socket
        self.out = bytearray()
        #: the channel it opened (None before `< open >`)
        self.channel: str | None = None
        #: True in raw mode: it receives the channel's frames
        self.raw = False
        #: monotonic time until which frames for it are held (0: not held)
        self.hold_until = 0.0
        #: registered for EVENT_WRITE
        self.writing = False
        self.closed = False
        #: monotonic time its socket last took bytes (or it connected)
        self.progress = now
        #: frame bytes it sent in share window `window` and in the one before
        self.window = 0
        self.fed_cur = 0
        self.fed_prev = 0
        #: not read from (its receivers are behind); registered with the selector at all
        self.paused = False
        self.registered = True
        #: seconds it was held back by receivers that kept reading; when that was last judged;
        #: when it was last let go
        self.held_s = 0.0
        self.checked = 0.0
        self.resumed = 0.0


class SocketcandHub:
    """A socketcand-protocol hub: every frame a client sends goes to every other raw client that
    opened the same channel, in the order the hub read them.

    :param host: address to listen on; "127.0.0.1" keeps it on this machine.
    :param port: TCP port; 0 picks a free one (`listen()` and `start()` return the one bound).
    :param max_buffer: bytes that may be queued for one client (at least `MIN_BUFFER`); a frame
        or reply that does not fit drops a client (see the module docstring for which).
    :param join_quiet_s: seconds frames are held for a client that just entered raw mode, so its
        `< ok >` arrives alone (see the module docstring); they are delivered afterwards.
    :param max_line: bytes a client may send without a '>' before it is told off and they are
        discarded.
    :param stall_s: a receiver whose socket took nothing for this long is not reading.

    Counters (plain ints, read them any time): `clients` connected now, `accepted` in all,
    `frames_in` valid frames received, `frames_out` frame copies queued to receivers, `errors`
    bad commands, `dropped` clients dropped (not reading, too slow, or flooding), `flooders`
    those of them dropped for flooding, `accept_errors` failed accepts (out of descriptors),
    `peak_queue` the most bytes ever queued for one client.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, max_buffer: int = 4 << 20,
                 join_quiet_s: float = 0.1, max_line: int = 4096, stall_s: float = 1.0) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be 0..65535, not {port}")
        if type(max_buffer) is not int or max_buffer < MIN_BUFFER:
            raise ValueError(f"max_buffer must be an int >= {MIN_BUFFER}, not {max_buffer!r}")
        self.host = host
        self.port = port
        self.max_buffer = max_buffer
        self.join_quiet_s = join_quiet_s
        self.max_line = max_line
        self.stall_s = stall_s
        # one read's frame lines (up to ~3x the bytes read) stay well under max_buffer
        self._read_size = min(1 << 18, max_buffer // 16)
        self._sndbuf = min(1 << 18, max_buffer // 4)
        self.clients = 0
        self.accepted = 0
        self.frames_in = 0
        self.frames_out = 0
        self.errors = 0
        self.dropped = 0
        self.flooders = 0
        self.accept_errors = 0
        self.peak_queue = 0
        self._read_errors = 0  # error replies in the current read
        self._accept_failures = 0  # in the current episode
        self._accept_resume = 0.0  # monotonic time to listen again (0: listening)
        self._accept_logged = -_ACCEPT_LOG_EVERY_S  # when an episode was last logged
        self._lsock: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._channels: dict[str, list[_Client]] = {}
        self._all: set[_Client] = set()
        self._held: set[_Client] = set()
        self._dirty: set[_Client] = set()
        self._paused: set[_Client] = set()
        self._next_check = 0.0

    # -- life cycle -------------------------------------------------------------------------

    def listen(self) -> int:
        """Bind and listen (once); returns the bound port.

        :raises InitError: the address cannot be bound (port in use, bad host).
        """
        if self._lsock is not None:
            return self.port
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        lsock = socket.socket(family, socket.SOCK_STREAM)
        try:
            lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            lsock.bind((self.host, self.port))
            lsock.listen(128)
        except OSError as exc:
            lsock.close()
            raise InitError(f"cannot listen on {self.host}:{self.port}: {exc.strerror or exc}") from exc
        lsock.setblocking(False)
        self._lsock = lsock
        self.port = lsock.getsockname()[1]
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(lsock, selectors.EVENT_READ, None)
        self._sel.register(self._wake_r, selectors.EVENT_READ, self._wake_r)
        return self.port

    def start(self) -> int:
        """Listen and serve in a background (daemon) thread; returns the bound port."""
        port = self.listen()
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name=f"socketcand-hub:{port}", daemon=True)
            self._thread.start()
        return port

    def serve_forever(self) -> None:
        """Listen and serve in this thread until `stop()` (from another thread or a signal
        handler) or KeyboardInterrupt, which propagates after the hub has closed."""
        self.listen()
        self._serve()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop serving and close every connection; waits for the background thread."""
        self._stopping = True
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            self._thread = None

    def __enter__(self) -> "SocketcandHub":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def counters(self) -> dict[str, int]:
        """A snapshot of the counters."""
        return {"clients": self.clients, "accepted": self.accepted, "frames_in": self.frames_in,
                "frames_out": self.frames_out, "errors": self.errors, "dropped": self.dropped,
                "flooders": self.flooders, "accept_errors": self.accept_errors, "peak_queue": self.peak_queue}

    # -- the loop ---------------------------------------------------------------------------

    def _serve(self) -> None:
        sel = self._sel
        assert sel is not None
        monotonic = time.monotonic
        try:
            while not self._stopping:
                timeout = None
                if self._held:
                    timeout = max(0.0, min(c.hold_until for c in self._held) - monotonic())
                if self._paused:
                    timeout = _PAUSE_CHECK_S if timeout is None else min(timeout, _PAUSE_CHECK_S)
                if self._accept_resume:
                    wait = self._accept_resume - monotonic()
                    if wait <= 0:
                        self._accept_resume = 0.0
                        sel.register(self._lsock, selectors.EVENT_READ, None)  # type: ignore[arg-type]
                    else:
                        timeout = wait if timeout is None else min(timeout, wait)
                for key, mask in sel.select(timeout):
                    client = key.data
                    if client is None:
                        self._accept()
                    elif client is self._wake_r:
                        try:
                            self._wake_r.recv(64)
                        except OSError:
                            pass
                    else:
                        if mask & selectors.EVENT_READ and not client.closed:
                            self._read(client)
                        if mask & selectors.EVENT_WRITE and not client.closed:
                            self._flush(client)
                if self._held:
                    now = monotonic()
                    for c in [c for c in self._held if c.hold_until <= now]:
                        self._held.discard(c)
                        c.hold_until = 0.0
                        self._dirty.add(c)
                if self._dirty:
                    dirty = self._dirty
                    self._dirty = set()
                    for c in dirty:
                        if not c.closed:
                            self._flush(c)
                if self._paused and monotonic() >= self._next_check:
                    self._judge_paused()
        finally:
            self._close_all()

    def _close_all(self) -> None:
        for c in list(self._all):
            self._close(c, "hub stopped")
        for s in (self._lsock, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        if self._sel is not None:
            self._sel.close()
        self._lsock = self._wake_r = self._wake_w = None
        self._sel = None

    def _accept(self) -> None:
        assert self._lsock is not None and self._sel is not None
        while True:
            try:
                sock, addr = self._lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in _ACCEPT_TRANSIENT:
                    continue
                self._pause_accepting(exc)
                return
            if self._accept_failures:
                log.info("socketcand hub: accepting connections again after %d failed tries", self._accept_failures)
                self._accept_failures = 0
            sock.setblocking(False)
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                # Left alone, Linux grows a send buffer to megabytes, which hides from the hub
                # whether a client reads (its socket turns writable only when a third is free)
                # and holds that much kernel memory per client outside max_buffer.
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self._sndbuf)
            except OSError:
                pass
            c = _Client(sock, addr, time.monotonic())
            self._all.add(c)
            self.clients += 1
            self.accepted += 1
            self._sel.register(sock, selectors.EVENT_READ, c)
            log.info("socketcand hub: client %s connected", addr)
            c.out += _HI
            self._flush(c)

    def _pause_accepting(self, exc: OSError) -> None:
        """Stop listening for a while: the pending connection keeps the listening socket readable,
        so retrying at once would spin (and log) as fast as the loop turns."""
        assert self._lsock is not None and self._sel is not None
        self.accept_errors += 1
        self._accept_failures += 1
        pause = min(_ACCEPT_PAUSE_MAX_S, _ACCEPT_PAUSE_S * 2 ** min(self._accept_failures - 1, 16))
        now = time.monotonic()
        if self._accept_failures == 1 and now - self._accept_logged >= _ACCEPT_LOG_EVERY_S:
            self._accept_logged = now
            log.warning("socketcand hub: cannot accept a connection: %s (%d clients connected); new clients wait, "
                        "retried every %g..%g s (raise the limit: ulimit -n)", exc.strerror or exc, self.clients,
                        _ACCEPT_PAUSE_S, _ACCEPT_PAUSE_MAX_S)
        self._sel.unregister(self._lsock)
        self._accept_resume = now + pause

    def _close(self, c: _Client, why: str) -> None:
        if c.closed:
            return
        c.closed = True
        self._all.discard(c)
        self._held.discard(c)
        self._dirty.discard(c)
        if c.raw and c.channel is not None:
            self._leave(c)
        self._paused.discard(c)
        if self._sel is not None and c.registered:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
        c.sock.close()
        self.clients -= 1
        log.info("socketcand hub: client %s closed (%s)", c.addr, why)

    def _leave(self, c: _Client) -> None:
        members = self._channels.get(c.channel)  # type: ignore[arg-type]
        if members is not None and c in members:
            members.remove(c)
            if not members:
                del self._channels[c.channel]  # type: ignore[arg-type]
        c.raw = False

    def _flush(self, c: _Client) -> None:
        out = c.out
        if c.hold_until:
            out = b""  # held: write nothing, and do not wait for writability
        elif out:
            try:
                sent = c.sock.send(out)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                self._close(c, f"send failed: {exc}")
                return
            if sent:
                del out[:sent]
                c.progress = time.monotonic()
        want = bool(out)
        if want != c.writing:
            c.writing = want
            self._events(c)

    def _events(self, c: _Client) -> None:
        """Tell the selector what to wait for on `c`: reads unless paused, writes while it has a queue."""
        if self._sel is None or c.closed:
            return
        events = (0 if c.paused else selectors.EVENT_READ) | (selectors.EVENT_WRITE if c.writing else 0)
        if not events:
            if c.registered:
                self._sel.unregister(c.sock)
                c.registered = False
        elif c.registered:
            self._sel.modify(c.sock, events, c)
        else:
            self._sel.register(c.sock, events, c)
            c.registered = True

    def _reply(self, c: _Client, line: bytes) -> None:
        if len(c.out) + len(line) > self.max_buffer:
            self._flush(c)
            if c.closed:
                return
            if len(c.out) + len(line) > self.max_buffer:
                self._drop(c, f"it does not read its replies: {len(c.out)} bytes unsent (max_buffer {self.max_buffer})")
                return
        c.out += line
        if len(c.out) > self.peak_queue:
            self.peak_queue = len(c.out)
        self._dirty.add(c)

    def _error(self, c: _Client, text: str) -> None:
        self.errors += 1
        self._read_errors += 1
        if self._read_errors <= _ERRORS_PER_READ:
            self._reply(c, _error_line(text))

    def _read(self, c: _Client) -> None:
        self._read_errors = 0
        try:
            data = c.sock.recv(self._read_size)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._close(c, f"recv failed: {exc}")
            return
        if not data:
            self._close(c, "disconnected")
            return
        if _QUICKACK is not None:
            try:
                c.sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
            except OSError:
                pass
        buf = c.inbuf + data if c.inbuf else data
        end = buf.rfind(b">")
        if end < 0:
            if len(buf) > self.max_line:
                self._error(c, f"no '>' in {len(buf)} bytes: discarded")
                buf = b""
            c.inbuf = buf
            return
        rest = buf[end + 1:]
        if len(rest) > self.max_line:
            self._error(c, f"no '>' in {len(rest)} bytes: discarded")
            rest = b""
        c.inbuf = rest
        frames: list[bytes] = []
        stamp = b"%.6f" % time.time()
        for token in buf[:end].split(b">"):
            if c.closed:  # dropped for not reading its replies
                return
            start = token.find(b"<")
            if start < 0 or (start and token[:start].strip()):
                self._error(c, "expected '< command ... >'")
                continue
            parts = token[start + 1:].split()
            if not parts:
                self._error(c, "empty command")
                continue
            cmd = parts[0]
            if cmd == b"send":
                line = self._frame_line(c, parts, stamp)
                if line is not None:
                    frames.append(line)
            else:
                self._command(c, cmd, parts)
        if frames:
            self.frames_in += len(frames)
            chunk = b"".join(frames)
            _roll(c, self._window())
            c.fed_cur += len(chunk)
            self._broadcast(c, chunk, len(frames))

    def _frame_line(self, c: _Client, parts: list[bytes], stamp: bytes) -> bytes | None:
        """`< frame ... >` for a `< send ID LEN B0 ... >`, or None after an error reply."""
        if c.channel is None:
            self._error(c, "send before open")
            return None
        if len(parts) < 3:
            self._error(c, "send needs ID LEN [BYTES]")
            return None
        ident = parts[1]
        try:
            can_id = int(ident, 16)
            dlc = int(parts[2], 16)
            data = bytes([int(x, 16) for x in parts[3:]])
        except ValueError:
            self._error(c, "send: ID, LEN and BYTES must be hex")
            return None
        if len(ident) == 8:
            if not 0 <= can_id <= 0x1FFFFFFF:
                self._error(c, "send: extended id out of range")
                return None
            id_text = b"%08X" % can_id
        elif len(ident) <= 3:
            if not 0 <= can_id <= 0x7FF:
                self._error(c, "send: standard id out of range")
                return None
            id_text = b"%03X" % can_id
        else:
            self._error(c, "send: ID must be 3 hex digits (standard) or 8 (extended)")
            return None
        if not 0 <= dlc <= 8 or dlc != len(data):
            self._error(c, f"send: LEN {dlc} but {len(data)} data bytes (classic CAN: 0..8)")
            return None
        return b"< frame " + id_text + b" " + stamp + b" " + data.hex().upper().encode() + b" >"

    def _command(self, c: _Client, cmd: bytes, parts: list[bytes]) -> None:
        if cmd == b"open":
            if len(parts) != 2:
                self._error(c, "open needs one CHANNEL")
            elif c.channel is not None:
                self._error(c, f"channel {c.channel} already open")
            else:
                c.channel = parts[1].decode("ascii", "replace")
                self._reply(c, _OK)
        elif cmd == b"rawmode":
            if c.channel is None:
                self._error(c, "rawmode before open")
                return
            self._reply(c, _OK)
            if c.closed:
                return
            if not c.raw:
                c.raw = True
                c.progress = time.monotonic()  # it has read nothing of this channel yet
                self._channels.setdefault(c.channel, []).append(c)
                self._flush(c)  # the < ok > goes out alone, then frames are held for a moment
                if self.join_quiet_s > 0 and not c.closed:
                    c.hold_until = time.monotonic() + self.join_quiet_s
                    self._held.add(c)
            else:
                self._dirty.add(c)
        elif cmd == b"bcmmode":
            if c.channel is None:
                self._error(c, "bcmmode before open")
                return
            if c.raw:
                self._leave(c)
            self._reply(c, _OK)
        elif cmd == b"echo":
            self._reply(c, _ECHO)
        else:
            self._error(c, f"unknown command {cmd.decode('ascii', 'replace')}")

    def _broadcast(self, sender: _Client, chunk: bytes, count: int) -> None:
        members = self._channels.get(sender.channel)  # type: ignore[arg-type]
        if not members:
            return
        limit = self.max_buffer
        soft = limit // 2
        for peer in tuple(members):  # a flush or a drop below edits the list
            if peer is sender or peer.closed:
                continue
            out = peer.out
            if len(out) + len(chunk) > limit:
                self._flush(peer)  # what its socket takes at once does not count
                if peer.closed:
                    continue
                if len(out) + len(chunk) > limit:
                    self._drop(peer, f"it reads slower than the traffic: {len(out)} bytes unsent (max_buffer {limit})")
                    continue
            out += chunk
            self.frames_out += count
            if len(out) > self.peak_queue:
                self.peak_queue = len(out)
            self._dirty.add(peer)
            if len(out) > soft:
                self._behind(peer)

    def _behind(self, r: _Client) -> None:
        """Receiver `r`'s queue passed half of max_buffer: drop it if it is not reading, else
        pause the channel's dominant sender."""
        self._flush(r)
        if r.closed or len(r.out) <= self.max_buffer // 2:
            return
        now = time.monotonic()
        if now - r.progress >= self.stall_s:
            self._drop(r, self._stall_reason(r, now))
            return
        top = self._dominant(r.channel)  # type: ignore[arg-type]
        if top is None or top is r or top.paused:
            return
        if now - top.resumed > 2 * self.stall_s:
            top.held_s = 0.0  # an old episode
        if not self._paused:
            self._next_check = now + _PAUSE_CHECK_S
        top.paused = True
        top.checked = now
        self._paused.add(top)
        self._events(top)

    def _dominant(self, channel: str) -> _Client | None:
        """The client that sent more than half of `channel`'s frame bytes lately, if one did."""
        window = self._window()
        total = top_fed = 0
        top = None
        for c in self._all:
            if c.channel == channel:
                _roll(c, window)
                fed = c.fed_prev + c.fed_cur
                total += fed
                if fed > top_fed:
                    top, top_fed = c, fed
        return top if 2 * top_fed > total else None

    def _judge_paused(self) -> None:
        """Each paused sender: let it go once its receivers caught up; drop those of them that
        stopped reading; drop it once it was held back `stall_s` by receivers that kept reading."""
        now = time.monotonic()
        self._next_check = now + _PAUSE_CHECK_S
        low = self.max_buffer // 4
        for d in list(self._paused):
            if d.closed:
                continue
            since, d.checked = d.checked, now
            blockers = [m for m in self._channels.get(d.channel, ()) if m is not d and len(m.out) > low]  # type: ignore[arg-type]
            for m in blockers:
                if now - m.progress >= self.stall_s:
                    self._drop(m, self._stall_reason(m, now))
            blockers = [m for m in blockers if not m.closed]
            if not blockers:
                d.paused = False
                d.resumed = now
                self._paused.discard(d)
                self._events(d)
                continue
            if any(m.progress > since for m in blockers):  # they read: it is sending too fast
                d.held_s += now - since
                if d.held_s >= self.stall_s:
                    self.flooders += 1
                    self._drop(d, f"it flooded the channel: held back {d.held_s:.1f} s while its receivers "
                               f"read as fast as they could (max_buffer {self.max_buffer})")

    def _window(self) -> int:
        return int(time.monotonic() / _SHARE_WINDOW_S)

    def _stall_reason(self, c: _Client, now: float) -> str:
        return (f"it has read nothing for {now - c.progress:.1f} s: {len(c.out)} bytes unsent "
                f"(max_buffer {self.max_buffer})")

    def _drop(self, c: _Client, why: str) -> None:
        log.warning("socketcand hub: dropping client %s on %s: %s", c.addr, c.channel, why)
        self._close(c, "dropped")
        self.dropped += 1


def _roll(c: _Client, window: int) -> None:
    """Move `c`'s byte counts on to share window `window` (the previous one kept, older ones gone)."""
    if c.window != window:
        c.fed_prev = c.fed_cur if c.window == window - 1 else 0
        c.fed_cur = 0
        c.window = window
