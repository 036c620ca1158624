"""Frame transports for hardware in the loop: one interface, a python-can implementation, faults.

A `FrameTransport` moves frames of the wire catalog (hal.wire) as (can_id, data) pairs:
`send(can_id, data)`, `recv(timeout) -> (can_id, data) | None`, `close()`. The plant
(simhost.plant) and the nodes (simhost.node) talk only to this interface, so a CAN bus and a
serial line are interchangeable under them.

- `CanTransport`: a python-can bus of any interface (virtual, socketcand, socketcan, pcan,
  slcan, ...); `open_can()` opens one and turns python-can's errors into one-line `InitError`s.
  Frames python-can hands up that are not classic data frames with an 11-bit id (extended ids,
  remote and error frames) come through with their id | FOREIGN_ID, so the receiver counts and
  drops them as unknown ids. A link that fails or ends (a socket error, the hub closing the
  connection) is a one-line `LinkError` from send() or recv(), never an OSError: the CLI reads
  a BrokenPipeError as "the reader of stdout went away" and would exit 0 in silence.
  python-can's socketcand client reads an ended connection as "no frame yet" (recv() returns
  None at once, forever: a node spun at 96% CPU on it), so on a socketcand bus recv() waits on
  the socket itself and raises when it reaches the end.
- `FaultyTransport`: wraps another transport and, seeded, drops, delays (by whole ticks) and
  duplicates frames in both directions. Each decision is a hash of (seed, tick, direction, id,
  the frame's ordinal among that id's frames in this tick), so it does not depend on the order
  in which frames from other processes happen to arrive.

Must not import tools or firmware.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import time
from dataclasses import dataclass

from hal.errors import InitError, LinkError

#: Added to the id of a frame that is not a classic 11-bit data frame (never a valid catalog id).
FOREIGN_ID = 1 << 31


class FrameTransport:
    """Moves (can_id, data) frames. Subclasses implement send, recv and close."""

    name = "transport"
    #: What the frames cross, for the plant's link summary: "can" (a bus: the plant's bit counts
    #: and the load at the bit rate describe it) or "serial" (a byte line: see line_summary).
    host = "can"

    def line_summary(self, sim_seconds: float | None = None, wall_s: float | None = None) -> dict | None:
        """The line's own counts for the plant's link summary (a serial line: bytes, refusals and
        load at its baud rate); None for a CAN bus, whose frames and bits the plant counts."""
        return None

    def send(self, can_id: int, data: bytes) -> None:
        raise NotImplementedError

    def recv(self, timeout: float | None) -> tuple[int, bytes] | None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def set_tick(self, tick: int) -> None:
        """The plant's tick starts (FaultyTransport releases delayed frames); others ignore it."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class CanTransport(FrameTransport):
    """A python-can bus as a FrameTransport.

    :param hub: (host, port) of a socketcand hub (interface "socketcand"): its errors name it,
        and recv() notices the connection's end (see the module docstring).
    """

    def __init__(self, bus, description: str, hub: tuple[str, int] | None = None) -> None:
        import can

        self._can = can
        self.bus = bus
        self.name = description
        self._message = can.Message
        self.hub = hub
        # python-can keeps the client's socket private; without it recv() falls back to bus.recv()
        sock = getattr(bus, "_SocketCanDaemonBus__socket", None) if hub is not None else None
        self._sock: socket.socket | None = sock if isinstance(sock, socket.socket) else None
        if hub is not None and self._sock is None:  # checked once: another python-can moved it
            logging.getLogger(__name__).warning(
                "%s: python-can %s's socketcand client hides its socket elsewhere: a hub that stops will not "
                "be noticed (the run waits for its deadlines); install the python-can in the lock",
                description, getattr(can, "__version__", "?"))

    def _ended(self, exc: BaseException | None) -> LinkError:
        """The one-line error for a link that failed or ended under us."""
        detail = "closed by the other end" if exc is None else (getattr(exc, "strerror", None) or str(exc).splitlines()[0])
        if self.hub is not None:
            host, port = self.hub
            return LinkError(f"{self.name}: the connection to the CAN hub at {host}:{port} ended ({detail}): was "
                             "`lcn can-hub` stopped, or did it drop this client (its log says which)? Start the hub "
                             "again, then this command")
        return LinkError(f"{self.name}: the CAN link failed ({detail}): check the interface and the cable, "
                         "then run again")

    def send(self, can_id: int, data: bytes) -> None:
        try:
            self.bus.send(self._message(arbitration_id=can_id, data=data, is_extended_id=False, check=False))
        except self._can.CanError as exc:
            if isinstance(exc.__cause__, OSError):
                raise self._ended(exc.__cause__) from exc
            raise LinkError(f"{self.name}: sending frame 0x{can_id:03X} failed: {_first_line(exc)}") from exc
        except OSError as exc:  # BrokenPipeError, ConnectionResetError, ENOBUFS, ...
            raise self._ended(exc) from exc

    def _recv_bus(self, timeout: float | None):
        try:
            return self.bus.recv(timeout)
        except self._can.CanError as exc:
            if isinstance(exc.__cause__, OSError):
                raise self._ended(exc.__cause__) from exc
            raise LinkError(f"{self.name}: receiving failed: {_first_line(exc)}") from exc
        except OSError as exc:
            raise self._ended(exc) from exc

    def _recv_stream(self, sock: socket.socket, timeout: float | None):
        """bus.recv() on a socketcand bus, waiting on its socket so that its end is seen."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            msg = self._recv_bus(0)  # a frame python-can already parsed, or one read of the socket
            if msg is not None:
                return msg
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                return None
            try:
                if not select.select([sock], [], [], left)[0]:
                    return None
                if sock.recv(1, socket.MSG_PEEK) == b"":
                    raise self._ended(None)
            except (BlockingIOError, InterruptedError):
                continue
            except (OSError, ValueError) as exc:  # reset by the peer, or the socket closed here
                raise self._ended(exc) from exc

    def recv(self, timeout: float | None) -> tuple[int, bytes] | None:
        sock = self._sock
        msg = self._recv_bus(timeout) if sock is None else self._recv_stream(sock, timeout)
        if msg is None:
            return None
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            return (msg.arbitration_id | FOREIGN_ID, bytes(msg.data))
        return (msg.arbitration_id, bytes(msg.data))

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except Exception:  # closing a bus that already failed: nothing left to report
            pass


def _first_line(exc: BaseException) -> str:
    # python-can's socketcand client puts a whole traceback into its CanError's message
    text = str(exc).strip()
    return text.splitlines()[0].strip() if text else type(exc).__name__


def open_can(interface: str, channel: str | None, bitrate: int | None = None, **options) -> CanTransport:
    """Open a python-can bus; InitError in one line if the interface or channel cannot be opened."""
    import can

    kwargs = dict(options)
    if bitrate and interface not in ("virtual", "socketcand"):
        kwargs["bitrate"] = bitrate
    if interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
    where = f"CAN interface {interface!r} channel {channel!r}"
    if interface == "socketcand":
        # Its client warns on every TCP read that splits a frame (TCP is a stream, not news), and
        # logs a traceback for a failed read before raising: CanTransport raises that as one line.
        logging.getLogger("can.interfaces.socketcand").setLevel(logging.CRITICAL)
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanInterfaceNotImplementedError, ImportError) as exc:
        raise InitError(f"{where}: not available here ({exc}); see python-can's list of interfaces") from exc
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        hint = ""
        if interface == "socketcand":
            hint = "; is `lcn can-hub --port PORT` (or socketcand) running, and are --can-option host=/port= right?"
        elif interface == "socketcan":
            hint = "; does `ip link show` list it, and is it up (`sudo ip link set CHANNEL up type can bitrate 1000000`)?"
        raise InitError(f"{where}: cannot open: {exc}{hint}") from exc
    hub = (str(kwargs.get("host")), int(kwargs.get("port", 0))) if interface == "socketcand" else None
    return CanTransport(bus, f"{interface}:{channel}", hub)


@dataclass(frozen=True)
class FaultSpec:
    """Seeded link faults. Probabilities per frame, in [0, 1]; delay in whole ticks."""

    drop: float = 0.0
    delay_ticks: int = 0
    delay_p: float = 0.05
    duplicate: float = 0.0
    seed: int = 0

    def validate(self) -> None:
        for name in ("drop", "delay_p", "duplicate"):
            p = getattr(self, name)
            if not (isinstance(p, (int, float)) and math.isfinite(p) and 0.0 <= p <= 1.0):
                raise InitError(f"fault {name.replace('_', '-')}: a probability 0..1, got {p!r}")
        if type(self.delay_ticks) is not int or not 0 <= self.delay_ticks <= 1000:
            raise InitError(f"fault delay: whole ticks 0..1000, got {self.delay_ticks!r}")

    @property
    def any(self) -> bool:
        return self.drop > 0 or self.duplicate > 0 or (self.delay_ticks > 0 and self.delay_p > 0)


_MASK64 = (1 << 64) - 1


def _unit(*words: int) -> float:
    """A deterministic uniform number in [0, 1) from integers (splitmix64 over their mix)."""
    z = 0x9E3779B97F4A7C15
    for w in words:
        z = (z ^ (w & _MASK64)) * 0xBF58476D1CE4E5B9 & _MASK64
        z ^= z >> 31
    z = (z + 0x9E3779B97F4A7C15) & _MASK64
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9 & _MASK64
    z = (z ^ (z >> 27)) * 0x94D049BB133111EB & _MASK64
    z ^= z >> 31
    return (z >> 11) * (1.0 / (1 << 53))


_SEND, _RECV = 0, 1
_DROP, _DELAY, _DUP = 1, 2, 3


class FaultyTransport(FrameTransport):
    """Injects `FaultSpec` faults into every frame crossing `inner`, in both directions."""

    def __init__(self, inner: FrameTransport, spec: FaultSpec) -> None:
        spec.validate()
        self.inner = inner
        self.spec = spec
        self.name = inner.name + " (faults)"
        self.host = inner.host
        self.tick = 0
        self._ordinal: dict[tuple[int, int], int] = {}
        self._held_out: list[tuple[int, int, bytes]] = []  # (release tick, id, data)
        self._held_in: list[tuple[int, int, bytes]] = []
        self._ready_in: list[tuple[int, bytes]] = []
        self.active = True  # False: frames pass untouched (the plant's boot and upload)
        self.dropped = [0, 0]  # frames lost, [sent by the plant, sent to it]
        self.delayed = [0, 0]
        self.duplicated = [0, 0]

    def _fate(self, direction: int, can_id: int) -> tuple[bool, bool, int]:
        key = (direction, can_id)
        k = self._ordinal.get(key, 0)
        self._ordinal[key] = k + 1
        s = self.spec
        words = (s.seed, self.tick, direction, can_id, k)
        drop = s.drop > 0 and _unit(_DROP, *words) < s.drop
        dup = s.duplicate > 0 and _unit(_DUP, *words) < s.duplicate
        delay = s.delay_ticks if s.delay_ticks > 0 and _unit(_DELAY, *words) < s.delay_p else 0
        return drop, dup, delay

    def set_tick(self, tick: int) -> None:
        self.tick = tick
        self._ordinal.clear()
        if self._held_out:
            due = [f for f in self._held_out if f[0] <= tick]
            self._held_out = [f for f in self._held_out if f[0] > tick]
            for _, can_id, data in due:
                self.inner.send(can_id, data)
        if self._held_in:
            due = [f for f in self._held_in if f[0] <= tick]
            self._held_in = [f for f in self._held_in if f[0] > tick]
            self._ready_in.extend((can_id, data) for _, can_id, data in due)

    def send(self, can_id: int, data: bytes) -> None:
        if not self.active:
            self.inner.send(can_id, data)
            return
        drop, dup, delay = self._fate(_SEND, can_id)
        if drop:
            self.dropped[_SEND] += 1
            return
        copies = 2 if dup else 1
        self.duplicated[_SEND] += copies - 1
        for _ in range(copies):
            if delay:
                self.delayed[_SEND] += 1
                self._held_out.append((self.tick + delay, can_id, data))
            else:
                self.inner.send(can_id, data)

    def recv(self, timeout: float | None) -> tuple[int, bytes] | None:
        while True:
            if self._ready_in:
                return self._ready_in.pop(0)
            frame = self.inner.recv(timeout)
            if frame is None or not self.active:
                return frame
            drop, dup, delay = self._fate(_RECV, frame[0])
            if drop:
                self.dropped[_RECV] += 1
                continue
            if dup:
                self.duplicated[_RECV] += 1
                if delay:
                    self._held_in.append((self.tick + delay, *frame))
                else:
                    self._ready_in.append(frame)
            if delay:
                self.delayed[_RECV] += 1
                self._held_in.append((self.tick + delay, *frame))
                continue
            return frame

    def close(self) -> None:
        self.inner.close()

    def line_summary(self, sim_seconds: float | None = None, wall_s: float | None = None) -> dict | None:
        return self.inner.line_summary(sim_seconds, wall_s)

    def summary(self) -> dict:
        return {
            "drop_p": self.spec.drop, "delay_ticks": self.spec.delay_ticks, "delay_p": self.spec.delay_p,
            "duplicate_p": self.spec.duplicate,
            "dropped_to_nodes": self.dropped[_SEND], "dropped_from_nodes": self.dropped[_RECV],
            "delayed_to_nodes": self.delayed[_SEND], "delayed_from_nodes": self.delayed[_RECV],
            "duplicated_to_nodes": self.duplicated[_SEND], "duplicated_from_nodes": self.duplicated[_RECV],
        }
