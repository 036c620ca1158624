"""What a board loads: an `lcn export` bundle's main.py imported, as a board runs it, under the npm MicroPython.

    python -m tools.mp.board_heap BUNDLE_DIR [BUNDLE_DIR ...]

lcn export's size report measures the modules main.py imports and one controller; a board also
compiles main.py itself from source at boot (every name in it interned, its locals too) and builds
its TrackLink, BoardHal and controller. This imports the bundle's main.py (its `if __name__ ==
"__main__"` does not run), builds those three, and prints the live heap (gc.mem_alloc() after a
collection, parts split as tools/mp/run_micropython.mjs does) and the runtime names (qstrs). The
board's `machine` is a stub here, imported first and left out of the heap figures; its names (a
board holds them in ROM) are counted apart. The README (Flashing-ready bundles) quotes the figures.
Not part of `make test`.

Host code: imports tools only.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

from tools import mprun

MACHINE_STUB = '''
class Pin:
    IN = 0
    OUT = 1
    PULL_UP = 2

    def __init__(self, *a, **k):
        pass

    def value(self, *a):
        return 1


class ADC:
    def __init__(self, pin):
        pass

    def read_u16(self):
        return 0


class PWM:
    def __init__(self, pin, freq=0):
        pass

    def duty_u16(self, d):
        pass


class UART:
    def __init__(self, *a, **k):
        pass

    def any(self):
        return 0

    def readinto(self, b):
        return 0


def unique_id():
    return b"\\x01\\x02"
'''

# One part per step (see run_micropython.mjs): each starts with a collection, then reports.
SCRIPT = """import gc
import micropython
#--- top level
import machine
#--- top level
gc.collect()
micropython.qstr_info()
print(gc.mem_alloc())
import main
#--- top level
gc.collect()
micropython.qstr_info()
print(gc.mem_alloc())
main.ctrl = main.Controller(main.BoardHal(main.TrackLink(main.NODE_ID, neighbor_capacity=32)), main.Params())
#--- top level
gc.collect()
micropython.qstr_info()
print(gc.mem_alloc())
"""


def measure(bundle: Path) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        stub = Path(tmp) / "machine.py"
        stub.write_text(MACHINE_STUB)
        files = {"/machine.py": stub, "/main.py": bundle / "main.py"}
        if (bundle / "qtable.qt").is_file():
            files["/qtable.qt"] = bundle / "qtable.qt"
        res = mprun.run_script(SCRIPT, files=files, modules=bundle, timeout=120)
    if res.returncode != 0:
        raise SystemExit(f"board_heap: {bundle}: {res.stderr.strip().splitlines()[-1:]}")
    names = [int(n) for n in re.findall(r"n_qstr=(\d+)", res.stdout)]
    heap = [int(ln) for ln in res.stdout.split() if ln.isdigit()]
    return (f"{bundle.name}: main.py and its imports {heap[1] - heap[0]:,} B, its TrackLink, BoardHal and "
            f"controller {heap[2] - heap[1]:,} B: {heap[2] - heap[0]:,} B live; {names[2]} runtime names "
            f"({names[0]} of them the machine stub's and this script's, {names[2] - names[0]} the bundle's)")


def main(argv: list[str]) -> int:
    for arg in argv:
        print(measure(Path(arg)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
