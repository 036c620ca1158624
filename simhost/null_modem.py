"""A null-modem cable on 127.0.0.1: `NullModem` joins two socket:// serial clients.

pyserial's socket:// is a client, so two programs that each open a serial URL need something in
between (`lcn serial-pair`, the tests, nodes in another process). Standard library only.

Must not import tools.
"""

from __future__ import annotations

import socket
import threading

from hal.errors import InitError


class NullModem:
    """A null-modem cable between two socket:// clients: a TCP server on `host` (127.0.0.1) that
    passes every byte one client sends to the other, in order.

    A third client is turned away; bytes sent while the other end is not connected are dropped
    (counted in `dropped`), as on a cable with one end unplugged. Either end may leave and come
    back. `port=0` picks a free port (`self.port`). `cut()` disconnects both ends (a pulled
    cable; they may reconnect). Runs in a daemon thread until `close()`.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        import selectors

        self._selectors = selectors
        try:
            self.server = socket.create_server((host, port))
        except OSError as exc:
            raise InitError(f"null modem on {host}:{port}: cannot listen: {exc.strerror or exc}") from exc
        self.server.setblocking(False)
        self.host, self.port = self.server.getsockname()[:2]
        self.url = f"socket://{self.host}:{self.port}"
        self.clients: list[socket.socket] = []
        self.passed = 0
        self.dropped = 0
        self.refused = 0
        self.connections = 0
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = socket.socketpair()
        self._cut = False
        self._closing = False
        self.thread = threading.Thread(target=self._serve, name="lcn-null-modem", daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        sel = self._selectors.DefaultSelector()
        sel.register(self.server, self._selectors.EVENT_READ)
        sel.register(self._wake_r, self._selectors.EVENT_READ)
        try:
            while not self._closing:
                for key, _ in sel.select(0.5):
                    s = key.fileobj
                    if s is self._wake_r:
                        self._wake_r.recv(64)
                        if self._cut:
                            self._cut = False
                            for c in list(self.clients):
                                self._drop(sel, c)
                    elif s is self.server:
                        self._accept(sel)
                    else:
                        self._pass(sel, s)  # type: ignore[arg-type]
        finally:
            for c in list(self.clients):
                self._drop(sel, c)
            sel.close()
            self.server.close()

    def _accept(self, sel) -> None:
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        if len(self.clients) >= 2:
            self.refused += 1
            conn.close()
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(2.0)  # a client that stops reading is dropped, not waited for
        with self._lock:
            self.clients.append(conn)
            self.connections += 1
        sel.register(conn, self._selectors.EVENT_READ)

    def _drop(self, sel, conn: socket.socket) -> None:
        try:
            sel.unregister(conn)
        except (KeyError, ValueError):
            pass
        with self._lock:
            if conn in self.clients:
                self.clients.remove(conn)
        try:
            conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        conn.close()

    def _pass(self, sel, conn: socket.socket) -> None:
        try:
            data = conn.recv(65536)
        except OSError:
            data = b""
        if not data:
            self._drop(sel, conn)
            return
        others = [c for c in self.clients if c is not conn]
        if not others:
            self.dropped += len(data)
            return
        for other in others:
            try:
                other.sendall(data)
                self.passed += len(data)
            except OSError:
                self._drop(sel, other)

    def cut(self) -> None:
        """Disconnect both ends now (they see their socket closed; they may connect again)."""
        self._cut = True
        self._wake_w.send(b"x")

    def close(self) -> None:
        self._closing = True
        self._wake_w.send(b"x")
        self.thread.join(5.0)
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> NullModem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
