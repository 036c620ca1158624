"""`lcn serial-pair`: a null-modem cable on 127.0.0.1 for two socket:// serial ends.

    lcn serial-pair --port 29540
    lcn node --node-id 1-8 --controller hrsf-hardcoded --serial-port socket://127.0.0.1:29540 &
    lcn run --host serial --nodes external --serial-port socket://127.0.0.1:29540

pyserial's socket:// is a client, so two programs that each open a serial URL need something in
between: every byte one client sends goes to the other, in order (simhost.null_modem.NullModem).
A third client is turned away; bytes sent while the other end is away are dropped, as on a
cable with one end unplugged, and either end may come back. Serves until Ctrl-C (or SIGTERM),
then prints one line of counts. Listens on this machine only.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import signal
import threading
import time

from hal.errors import InitError
from simhost.loopback import LOCAL_HOSTS
from simhost.null_modem import NullModem
from tools.options import LOCAL_HOST, SERIAL_PAIR_PORT



def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=SERIAL_PAIR_PORT, metavar="PORT", help="TCP port (0 picks a free one)")
    p.add_argument("--bind", default=LOCAL_HOST, metavar="ADDRESS", help="a local address to listen on")


def main(args: argparse.Namespace) -> int:
    if args.bind not in LOCAL_HOSTS:
        raise InitError(f"refusing to listen on {args.bind!r}: the line has no authentication; use 127.0.0.1")
    if not 0 <= args.port <= 65535:
        raise InitError(f"--port must be 0..65535, not {args.port}")
    modem = NullModem(args.bind, args.port)
    print(f"lcn serial-pair: null modem on {modem.url}: open it from both ends (--serial-port {modem.url}); "
          "Ctrl-C stops it", flush=True)
    done = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: done.set())
    t0 = time.monotonic()
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        modem.close()
    print(f"lcn serial-pair: stopped after {time.monotonic() - t0:.1f} s: {modem.connections:,} connection(s), "
          f"{modem.passed:,} bytes passed, {modem.dropped:,} dropped (no other end), {modem.refused:,} turned away",
          flush=True)
    return 0
