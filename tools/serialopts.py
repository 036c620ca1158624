"""The command-line options that choose a serial line, shared by `lcn run --host serial` and `lcn node`.

    --serial-port URL   anything pyserial opens: /dev/ttyUSB0, /dev/pts/3, COM3, socket://HOST:PORT,
                        rfc2217://HOST:PORT, loop://
    --baud B            the line's bit rate (default 1,000,000; ptys and sockets ignore it, the
                        line-load figures use it)

The default is tools.options' SERIAL_BAUD.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse

from hal.errors import InitError
from simhost.serial_link import SerialTransport, open_serial
from tools.options import SERIAL_BAUD


def add_serial_arguments(p: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    g = p.add_argument_group("serial line (pyserial)")
    g.add_argument("--serial-port", metavar="URL",
                   help="the serial port: /dev/ttyUSB0, a pty path, socket://HOST:PORT, rfc2217://HOST:PORT, ...")
    g.add_argument("--baud", type=int, default=SERIAL_BAUD, metavar="B",
                   help="the line's bit rate, 8N1; also the line-load figures' rate")
    return g


def check_baud(args: argparse.Namespace) -> None:
    if args.baud <= 0:
        raise InitError(f"--baud must be a positive bit rate, got {args.baud}")


def open_port_of(args: argparse.Namespace, url: str | None = None, **kw) -> SerialTransport:
    """Open the port the options name (`url` overrides theirs)."""
    check_baud(args)
    return open_serial(url or args.serial_port, args.baud, **kw)
