"""`lcn can-hub`: serve a socketcand-protocol CAN hub, so nodes in other processes share one bus.

    lcn can-hub --port 29536
    python -c "import can; can.Bus(interface='socketcand', host='127.0.0.1', port=29536, channel='can0')"

Every frame a client sends reaches every other client that opened the same channel (any name).
Serves until Ctrl-C (or SIGTERM), then prints one line of counts. Listens on this machine only
unless --allow-remote is given: a CAN hub has no authentication, so any process that can reach
the port (on 127.0.0.1: any local process, any user) can send frames to every node and plant.
No client's queue passes --max-buffer-mib; which client is dropped when one would is
simhost.socketcand's rule (a stalled reader, or a flooder), logged in one line.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time

from hal.errors import InitError
from simhost.scenario import check_range
from simhost.loopback import LOCAL_HOSTS
from simhost.socketcand import MIN_BUFFER, SocketcandHub
from tools.options import HUB_BUFFER_MIB, LOCAL_HOST, SOCKETCAND_PORT

MIN_MIB = MIN_BUFFER / (1 << 20)
MAX_MIB = 4096.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=SOCKETCAND_PORT, metavar="PORT", help="TCP port (0 picks a free one)")
    p.add_argument("--bind", default=LOCAL_HOST, metavar="ADDRESS", help="address to listen on")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a --bind address other than 127.0.0.1, localhost or ::1 (anyone who reaches it joins the bus)")
    p.add_argument("--max-buffer-mib", type=float, default=HUB_BUFFER_MIB, metavar="MIB",
                   help=f"the most MiB queued for one client, {MIN_MIB:g}..{MAX_MIB:g} (default %(default)g); a frame "
                        "that does not fit drops the client that stalls, or the one flooding the bus")
    p.add_argument("--verbose", action="store_true", help="log every connect and disconnect on stderr")


def main(args: argparse.Namespace) -> int:
    if args.bind not in LOCAL_HOSTS and not args.allow_remote:
        raise InitError(f"refusing to listen on {args.bind!r}: a CAN hub has no authentication; "
                        f"use 127.0.0.1, or add --allow-remote")
    if not 0 <= args.port <= 65535:
        raise InitError(f"--port must be 0..65535, not {args.port}")
    check_range("command line", "--max-buffer-mib", args.max_buffer_mib, MIN_MIB, MAX_MIB, unit=" MiB",
                what="the queue the hub keeps for one client")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="lcn can-hub: %(message)s")
    hub = SocketcandHub(args.bind, args.port, max_buffer=int(args.max_buffer_mib * (1 << 20)))
    port = hub.listen()
    host = args.bind
    print(f"lcn can-hub: socketcand hub on {host}:{port} (channel any; python-can: interface=socketcand "
          f"host={host} port={port} channel=can0)", flush=True)
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: hub.stop())
    t0 = time.monotonic()
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    c = hub.counters()
    print(f"lcn can-hub: stopped after {time.monotonic() - t0:.1f} s: {c['accepted']:,} clients, "
          f"{c['frames_in']:,} frames in, {c['frames_out']:,} frames out, {c['errors']:,} errors, "
          f"{c['dropped']:,} dropped ({c['flooders']:,} for flooding), {c['accept_errors']:,} failed accepts, "
          f"peak queue {c['peak_queue']:,} bytes", flush=True)
    return 0
