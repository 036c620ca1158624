"""Hardware in the loop over a serial line: the wire catalog's frames through pyserial, COBS-framed.

`SerialTransport` is a `FrameTransport` (simhost.transport) over any port pyserial opens
(`serial.serial_for_url`: /dev/ttyUSB0, a pty path, loop://, socket://HOST:PORT,
rfc2217://HOST:PORT, ...), so the plant (simhost.plant) and the nodes (simhost.node) run over
it unchanged. Each frame travels as hal.framing writes it: id (2 bytes, big-endian), payload,
CRC-16/CCITT-FALSE (2 bytes), COBS-stuffed, one 0x00 after it.

- Sending appends the frame to an output buffer; the buffer goes out in one write when the
  transport is about to wait for input (recv finds nothing decoded), on `flush()`, or past 4 KiB:
  a lockstep tick is one write each way instead of one per frame.
- Receiving reads whatever the port holds (non-blocking), decodes every frame in it at once
  (hal.framing.FrameDecoder: refused frames and skipped bytes counted, never raised) into a
  small deque, and waits on the port's file descriptor only when that is empty.
- A cut line (the port closes, a read or write raises, a socket:// peer goes away) is one
  warning line ("serial PORT: line cut while reading: why (what to do)"); a write that blocks
  past pyserial's `write_timeout` (2 s) is one too ("stopped answering", `SerialLinkTimeout`). With `reopen_s` set (open_serial's default, 1 s) the transport then keeps the
  caller running: frames sent while cut are dropped and counted, recv returns None after its
  timeout, and it tries to open the port again every `reopen_s` s ("serial PORT: reopened after
  N s", or one line at the first failure); the plant's watchdog stops the robots meanwhile, and
  nodes that come back announce themselves and are configured again. With `reopen_s=None` a cut
  raises `LinkError` (one line) from the call that found it. `reopen()` tries once by hand.
- `silence_s`: a line that has carried bytes and then stays silent that long is reported once
  ("nothing received for N s"), and again when bytes come back.
- `flip`: seeded fault injection on the line (simhost.byte_flip.ByteFlipper), one stream per
  direction, applied only while `flipping` is True (the plant's run, not its boot or upload).

`open_serial(url)` opens a pyserial port (simhost.serial_ports.open_port) as a SerialTransport.
The other pieces of a serial line have their own modules: simhost.pty_port (a pty pair in this
process), simhost.node_thread (local nodes in a thread), simhost.null_modem (two socket://
clients joined on 127.0.0.1).

Must not import tools.
"""

from __future__ import annotations

import logging
import queue
import select
import socket
import time
from collections import deque

from hal import framing
from hal.errors import InitError, LinkError, LinkTimeout
from simhost.byte_flip import ByteFlipper
from simhost.serial_ports import open_port, why_cut
from simhost.transport import FrameTransport

log = logging.getLogger("lcn.serial")

BITS_PER_BYTE = 10  #: 8N1: a start bit, 8 data bits, a stop bit
_READ_CHUNK = 4096
_FLUSH_AT = 4096
_EVENTS_KEPT = 100  # one-line reports kept for the summary (all of them are logged)


def _line_error(exc: BaseException) -> bool:
    """What a port raises when the line fails (pyserial's SerialException is an OSError; loop://
    raises queue.Full when nobody reads), as against a bug."""
    return isinstance(exc, (OSError, TimeoutError, queue.Full)) or type(exc).__module__.split(".")[0] == "serial"


class SerialLinkTimeout(LinkTimeout, TimeoutError):
    """A write blocked past its timeout: the other end stopped reading."""


class SerialTransport(FrameTransport):
    """Frames of the wire catalog over a serial port (see the module docstring).

    :param port: an open pyserial port (or a PtyPort); its timeout is set to 0 (non-blocking).
    :param url: what the port was opened from, for messages and reopen().
    :param baudrate: the line's rate, for the line-load figures (and pyserial, on reopen).
    :param opener: makes a new port for reopen() (open_serial passes pyserial's); None: no reopen.
    :param reopen_s: after a cut, try to reopen every reopen_s s and keep going; None: raise LinkError.
    :param silence_s: report once when nothing arrives for this long (None: never).
    :param flip: probability that a byte on the line is corrupted (ByteFlipper), each direction.
    :param flip_seed: the seed of the flips.
    """

    def __init__(self, port, url: str, baudrate: int = 1_000_000, *, opener=None, reopen_s: float | None = 1.0,
                 silence_s: float | None = None, flip: float = 0.0, flip_seed: int = 0) -> None:
        self.port = port
        self.url = url
        self.baudrate = int(baudrate)
        self.name = f"serial:{url}"
        self._opener = opener
        self.reopen_s = reopen_s
        self.silence_s = silence_s
        self.decoder = framing.FrameDecoder()
        self._frames: deque[tuple[int, bytes]] = deque()
        self._sink = self._append
        self._frame = bytearray(framing.MAX_WIRE)
        self._out = bytearray(b"\x00")  # a delimiter first: the other end resyncs at once
        self._fd = self._fileno(port)
        self.flips = (ByteFlipper(flip, flip_seed, 0), ByteFlipper(flip, flip_seed, 1)) if flip > 0 else None
        self.flipping = self.flips is not None  # False: bytes pass untouched (the plant's boot and upload)
        self.frames_out = 0
        self.bytes_out = 0
        self.bytes_in = 0
        self.writes = 0
        self.reads = 0
        self.cuts = 0
        self.reopens = 0
        self.reopen_failures = 0
        self.dropped_while_cut = 0
        self.silences = 0
        self.events: list[str] = []  # the first one-line reports, in order
        self._cut_since: float | None = None
        self._next_reopen = 0.0
        self._last_rx: float | None = None  # None: nothing yet (silence counts from the first byte)
        self._silent = False
        self._t0 = time.monotonic()
        self._prepare(port)

    # -- the port ---------------------------------------------------------------------------

    @staticmethod
    def _fileno(port) -> int | None:
        try:
            return port.fileno()
        except (AttributeError, NotImplementedError, OSError, ValueError):
            return None  # loop:// and friends: wait through pyserial's own timeout

    def _prepare(self, port) -> None:
        try:
            port.timeout = 0
        except (AttributeError, ValueError):
            pass
        sock = getattr(port, "_socket", None)  # socket://: no Nagle, a tick is many small writes
        if sock is not None:
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass

    def _report(self, level: int, text: str) -> None:
        line = f"serial {self.url}: {text}"
        if len(self.events) < _EVENTS_KEPT:
            self.events.append(line)
        log.log(level, "%s", line)

    def _cut(self, exc: BaseException, doing: str) -> None:
        why = why_cut(exc)
        timed_out = isinstance(exc, (TimeoutError, queue.Full)) or type(exc).__name__ == "SerialTimeoutException"
        if timed_out:
            what, hint = "stopped answering", "is the other end still running and reading?"
        else:
            what, hint = "line cut", "the other end closed the port, the cable is out or the peer went away"
        self.cuts += 1
        self._cut_since = time.monotonic()
        self._next_reopen = self._cut_since + (self.reopen_s or 0.0)
        self._out.clear()
        self._frames.clear()
        try:
            self.port.close()
        except Exception:  # a port that just failed: nothing more to learn from closing it
            pass
        if self.reopen_s is None or self._opener is None:
            cls = SerialLinkTimeout if timed_out else LinkError
            raise cls(f"serial {self.url}: {what} while {doing}: {why} ({hint})") from exc
        self._report(logging.WARNING, f"{what} while {doing}: {why} ({hint}); dropping frames, reopening every "
                                      f"{self.reopen_s:g} s")

    def reopen(self) -> bool:
        """Try once to open the port again; True if it is open (the decoder starts afresh)."""
        if self._opener is None:
            raise LinkError(f"serial {self.url}: cannot reopen a port this transport did not open")
        try:
            self.port.close()
        except Exception:  # already closed or failed
            pass
        since = self._cut_since
        try:
            port = self._opener()
        except (InitError, OSError) as exc:
            self.reopen_failures += 1
            self._next_reopen = time.monotonic() + (self.reopen_s or 0.0)
            if self.reopen_failures == 1 or self.reopen_failures % 100 == 0:
                text = str(exc).removeprefix(f"serial {self.url}: ")
                self._report(logging.WARNING, f"reopening failed ({self.reopen_failures} tries so far): {text}")
            return False
        self.port = port
        self._fd = self._fileno(port)
        self._prepare(port)
        self.decoder.reset()
        self._out[:] = b"\x00"
        self._cut_since = None
        self.reopens += 1
        self._last_rx = None
        gone = f" after {time.monotonic() - since:.1f} s" if since is not None else ""
        self._report(logging.WARNING, f"reopened{gone}")
        return True

    def _still_cut(self) -> bool:
        if self._cut_since is None:
            return False
        if time.monotonic() >= self._next_reopen:
            return not self.reopen()
        return True

    # -- frames -----------------------------------------------------------------------------

    def send(self, can_id: int, data: bytes) -> None:
        n = framing.encode_frame(can_id, data, len(data), self._frame)
        if n < 0:
            raise ValueError(f"frame 0x{can_id:X} [{len(data)} bytes]: {framing.ERROR_NAMES[-n]}")
        self.frames_out += 1
        if self._cut_since is not None and self._still_cut():
            self.dropped_while_cut += 1
            return
        self._out += memoryview(self._frame)[:n]
        if len(self._out) >= _FLUSH_AT:
            self.flush()

    def buffered(self) -> int:
        """Bytes send() has buffered and not yet written."""
        return len(self._out)

    def flush(self) -> None:
        """Write what send() has buffered."""
        out = self._out
        if not out:
            return
        if self.flipping:
            self.flips[0].apply(out)  # type: ignore[index]
        try:
            self.port.write(out)
        except Exception as exc:
            if not _line_error(exc):
                raise
            self._cut(exc, "writing")
            return
        self.writes += 1
        self.bytes_out += len(out)
        out.clear()

    def _append(self, can_id: int, data, length: int) -> None:
        self._frames.append((can_id, bytes(data[:length])))

    def _read_waiting(self) -> int:
        """Read and decode what the port holds now; return the bytes read (-1: the line was cut)."""
        try:
            chunk = self.port.read(_READ_CHUNK)
        except Exception as exc:
            if not _line_error(exc):
                raise
            self._cut(exc, "reading")
            return -1
        n = len(chunk)
        if n:
            self.reads += 1
            self.bytes_in += n
            if self.flipping:
                chunk = bytearray(chunk)
                self.flips[1].apply(chunk)  # type: ignore[index]
            self.decoder.feed(chunk, n, self._sink)
            self._last_rx = time.monotonic()
            if self._silent:
                self._silent = False
                self._report(logging.WARNING, "receiving again")
        return n

    def _wait(self, timeout: float) -> None:
        """Block until the port is readable or `timeout` s passed."""
        if self._fd is not None:
            try:
                select.select([self._fd], [], [], timeout)
            except (OSError, ValueError):  # closed under us: the next read says how
                pass
            return
        port = self.port  # no descriptor: one byte through pyserial's own timeout
        try:
            port.timeout = timeout
            b = port.read(1)
        except Exception as exc:
            if not _line_error(exc):
                raise
            self._cut(exc, "reading")
            return
        finally:
            if port.is_open:
                port.timeout = 0
        if b:
            self.bytes_in += 1
            chunk = bytearray(b)
            if self.flipping:
                self.flips[1].apply(chunk)  # type: ignore[index]
            self.decoder.feed(chunk, 1, self._sink)
            self._last_rx = time.monotonic()

    def recv(self, timeout: float | None) -> tuple[int, bytes] | None:
        frames = self._frames
        if frames:
            return frames.popleft()
        if self._out:
            self.flush()
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._cut_since is not None and self._still_cut():
                left = self.reopen_s if end is None else min(end - time.monotonic(), self._next_reopen - time.monotonic())
                if left > 0:
                    time.sleep(left)
                if end is not None and time.monotonic() >= end:
                    return None
                continue
            if self._read_waiting() > 0 and frames:
                return frames.popleft()
            now = time.monotonic()
            last = self._last_rx
            if self.silence_s is not None and not self._silent and last is not None and now - last > self.silence_s:
                self._silent = True
                self.silences += 1
                self._report(logging.WARNING, f"nothing received for {self.silence_s:g} s (is the other end running?)")
            if end is not None and now >= end:
                return None
            self._wait(0.5 if end is None else end - now)

    def close(self) -> None:
        if self._cut_since is None:
            try:
                self.flush()
            except LinkError:
                pass
        try:
            self.port.close()
        except Exception:  # closing a port that already failed
            pass

    # -- accounting -------------------------------------------------------------------------

    host = "serial"

    def line_summary(self, sim_seconds: float | None = None, wall_s: float | None = None) -> dict | None:
        return self.summary(sim_seconds, wall_s)

    def summary(self, sim_seconds: float | None = None, wall_s: float | None = None) -> dict:
        """A JSON-ready dict: bytes and frames each way, refusals by reason, cuts and reopens,
        flips, and (given the simulated or wall seconds) line load at `baudrate` (8N1)."""
        d = self.decoder
        out: dict = {
            "port": self.url,
            "baudrate": self.baudrate,
            "bits_per_byte": BITS_PER_BYTE,
            "frames_out": self.frames_out,
            "frames_in": d.frames,
            "bytes_out": self.bytes_out,
            "bytes_in": self.bytes_in,
            "writes": self.writes,
            "reads": self.reads,
            "refused_frames": d.refused(),
            "refused": {framing.ERROR_NAMES[k]: c for k, c in enumerate(d.errors) if c},
            "skipped_bytes": d.skipped,
            "cuts": self.cuts,
            "reopens": self.reopens,
            "reopen_failures": self.reopen_failures,
            "dropped_while_cut": self.dropped_while_cut,
            "silences": self.silences,
            "events": list(self.events),
        }
        if self.flips is not None:
            out["flip_p"] = self.flips[0].p
            out["flipped_out"] = self.flips[0].count
            out["flipped_in"] = self.flips[1].count
        capacity = self.baudrate / BITS_PER_BYTE  # bytes/s
        if sim_seconds:
            out["sim_seconds"] = sim_seconds
            out["load_out"] = self.bytes_out / (sim_seconds * capacity)
            out["load_in"] = self.bytes_in / (sim_seconds * capacity)
        if wall_s:
            out["wall_s"] = wall_s
            out["frames_per_wall_s"] = round((self.frames_out + d.frames) / wall_s, 1)
            out["bytes_per_wall_s"] = round((self.bytes_out + self.bytes_in) / wall_s, 1)
        return out


def open_serial(url: str, baudrate: int = 1_000_000, *, reopen_s: float | None = 1.0, silence_s: float | None = None,
                flip: float = 0.0, flip_seed: int = 0, **kw) -> SerialTransport:
    """Open `url` (anything pyserial's serial_for_url takes) as a SerialTransport.

    :param baudrate: bits/s on the line (ignored by ptys and sockets, but used for the line load).
    :param reopen_s: after a cut, reopen every reopen_s s; None: a cut raises LinkError.
    :param kw: passed on to pyserial (rtscts=True, exclusive=True, write_timeout=S, ...).
    :raises InitError: the port cannot be opened, in one line with a hint.
    """
    port = open_port(url, baudrate, **kw)
    return SerialTransport(port, url, baudrate, opener=lambda: open_port(url, baudrate, **kw), reopen_s=reopen_s,
                           silence_s=silence_s, flip=flip, flip_seed=flip_seed)
