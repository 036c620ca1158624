"""Nodes in a thread of this process: `NodeThread`, the far end of an in-process line.

`lcn run --host serial` with local nodes runs every robot's firmware (a `simhost.node.NodeGroup`)
in a daemon thread on the master end of a pty pair, while the plant holds the other end. The
thread also says, after each burst it handled, how many bytes it had read and written by then
(`settled`): the plant's end compares them with its own counts to know that no more answers can
come for a tick (see `LineSettled`), so a corrupted frame costs a tick no more than the line's
round trip, not the whole deadline.

Must not import tools.
"""

from __future__ import annotations

import threading

from hal.errors import LinkError
from simhost.transport import FrameTransport


class NodeThread:
    """A `simhost.node.NodeGroup` serving on `transport` in a daemon thread: the nodes at the other
    end of an in-process line (`lcn run --host serial` with local nodes).

    It runs until every node got the plant's NMT stop, or `stop()`; `error` holds what ended it
    otherwise (a LinkError when its line was cut and not reopened).
    """

    def __init__(self, transport: FrameTransport, node_ids: list[int], controller: str) -> None:
        from simhost.node import NodeGroup

        self.transport = transport
        self.group = NodeGroup(transport, node_ids, controller)
        self.error: BaseException | None = None
        #: (bytes read, bytes written) by its end when it last had nothing left to handle: every
        #: frame in the bytes read was handled and its answers written (None: no such counts).
        self.settled: tuple[int, int] | None = None
        self._counts = hasattr(transport, "bytes_in") and hasattr(transport, "bytes_out")
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, name="lcn-serial-nodes", daemon=True)

    def start(self) -> NodeThread:
        self.thread.start()
        return self

    def _serve(self) -> None:
        recv = self.transport.recv
        dispatch = self.group.dispatch
        nodes = list(self.group.nodes.values())
        stop = self._stop
        quiet = 0
        end = self.transport
        counts = self._counts
        try:
            while not stop.is_set():
                frame = recv(0)  # (a serial end writes what it buffered before it looks for input)
                if frame is None:
                    if counts:
                        self.settled = (end.bytes_in, end.bytes_out)  # type: ignore[attr-defined]
                    frame = recv(0.05)
                if frame is not None:
                    dispatch(*frame)
                    quiet += 1
                    if quiet < 64:
                        continue
                quiet = 0
                for node in nodes:
                    node.idle()
                if all(n.stopped for n in nodes):
                    break
        except BaseException as exc:  # reported by whoever joins the thread
            self.error = exc
        finally:
            flush = getattr(self.transport, "flush", None)
            if flush is not None:
                try:
                    flush()
                except LinkError:
                    pass

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the thread to end and wait for it (up to timeout_s)."""
        self._stop.set()
        self.join(timeout_s)

    def join(self, timeout_s: float = 5.0) -> bool:
        """Wait for the thread (the plant's NMT stop ends it); True if it ended."""
        if self.thread.is_alive():
            self.thread.join(timeout_s)
        return not self.thread.is_alive()

    @property
    def nodes(self) -> dict:
        return self.group.nodes
