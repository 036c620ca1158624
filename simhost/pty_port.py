"""Pseudo-terminal pairs in this process: a serial line with both ends here.

`pty_pair()` makes a pty in raw mode and returns the slave's path (for pyserial) and the master
as a `PtyPort`, the little of pyserial's API `simhost.serial_link.SerialTransport` uses. `lcn run
--host serial` with local nodes puts the plant on the path and the nodes' thread on the master;
the tests and the simulated robot bodies (simhost.sim_robot) do the same.

Must not import tools.
"""

from __future__ import annotations

import os
import select
import time

from hal.errors import InitError
from simhost.serial_link import SerialLinkTimeout


class PtyPort:
    """The master side of a pty as the little of pyserial's API SerialTransport uses.

    `slave_fd`, if given, is closed with it: a pty pair keeps one slave descriptor open so that
    the master does not read EIO while nobody (yet) holds the slave's path open.
    """

    def __init__(self, fd: int, name: str, slave_fd: int | None = None, write_timeout_s: float = 2.0) -> None:
        os.set_blocking(fd, False)
        self.fd = fd
        self.slave_fd = slave_fd
        self.port = name
        self.is_open = True
        self.timeout = 0.0
        self.write_timeout_s = write_timeout_s

    def fileno(self) -> int:
        return self.fd

    def read(self, size: int = 1) -> bytes:
        try:
            return os.read(self.fd, size)
        except BlockingIOError:
            return b""

    def write(self, data) -> int:
        view = memoryview(data)
        done = 0
        end = time.monotonic() + self.write_timeout_s
        while done < len(view):
            try:
                done += os.write(self.fd, view[done:])
            except BlockingIOError:
                if time.monotonic() > end:
                    raise SerialLinkTimeout("write timed out: the other end does not read") from None
                select.select([], [self.fd], [], 0.05)
        return done

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            os.close(self.fd)
            if self.slave_fd is not None:
                os.close(self.slave_fd)


def pty_pair() -> tuple[str, PtyPort]:
    """A pseudo-terminal in raw mode: (the slave's path, for pyserial; the master, as a PtyPort)."""
    if not hasattr(os, "openpty"):
        raise InitError("this system has no pseudo-terminals: join two socket:// ends with `lcn serial-pair` "
                        "(--nodes external) instead")
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    return path, PtyPort(master, f"pty master of {path}", slave_fd=slave)
