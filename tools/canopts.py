"""The command-line options that choose a CAN bus, shared by `lcn run --host can` and `lcn node`.

    --can-interface NAME   python-can interface: virtual (default), socketcand, socketcan, pcan,
                           slcan, kvaser, ... (whatever python-can has a driver for here)
    --can-channel NAME     its channel: can0, PCAN_USBBUS1, /dev/ttyACM0@1000000 ...
                           (virtual: a private name per run; socketcand: can0)
    --can-bitrate BPS      bit rate of a real bus, and of the bus-load figures (default 1,000,000)

The defaults are tools.options' (CAN_INTERFACE, CAN_BITRATE, SOCKETCAND_PORT).
    --can-option K=V       any other python-can argument, e.g. host=127.0.0.1 port=29536 for
                           socketcand (repeatable; integers and true/false are converted)

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import os
import uuid

from hal.errors import InitError
from simhost.transport import CanTransport, open_can
from tools.options import CAN_BITRATE, CAN_INTERFACE, SOCKETCAND_PORT


def add_can_arguments(p: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    g = p.add_argument_group("CAN bus (python-can)")
    g.add_argument("--can-interface", default=CAN_INTERFACE, metavar="NAME",
                   help="python-can interface: virtual (in this process), socketcand (lcn can-hub), "
                        "socketcan, pcan, slcan, ...")
    g.add_argument("--can-channel", metavar="NAME",
                   help="the interface's channel (socketcan: can0; socketcand: can0; virtual: a private name)")
    g.add_argument("--can-bitrate", type=int, default=CAN_BITRATE, metavar="BPS",
                   help="bit rate of the bus and of the bus-load figures")
    g.add_argument("--can-option", action="append", default=[], metavar="KEY=VALUE",
                   help="another python-can argument, e.g. --can-option port=29536 (socketcand); repeatable")
    return g


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text, 0)
    except ValueError:
        return text


def can_options(args: argparse.Namespace) -> dict:
    out = {}
    for item in args.can_option:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InitError(f"--can-option {item!r}: write KEY=VALUE, e.g. --can-option port=29536")
        out[key.strip()] = _value(value.strip())
    if args.can_interface == "socketcand":
        out.setdefault("host", "127.0.0.1")
        out.setdefault("port", SOCKETCAND_PORT)
        out.setdefault("tcp_tune", True)  # no Nagle: a lockstep tick is many small frames
    if args.can_bitrate <= 0:
        raise InitError(f"--can-bitrate must be positive, got {args.can_bitrate}")
    return out


def channel_of(args: argparse.Namespace) -> str:
    if args.can_channel:
        return args.can_channel
    if args.can_interface == "virtual":
        return f"lcn-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    if args.can_interface in ("socketcand", "socketcan"):
        return "can0"
    raise InitError(f"--can-interface {args.can_interface}: give its channel with --can-channel")


def open_bus(args: argparse.Namespace, channel: str | None = None) -> CanTransport:
    """Open the bus the options name (`channel` overrides theirs: the local nodes' second handle)."""
    return open_can(args.can_interface, channel or channel_of(args), args.can_bitrate, **can_options(args))
