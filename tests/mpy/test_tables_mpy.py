"""firmware/_tables.py under real MicroPython, from its .mpy: the tables read back exactly as on
CPython, and importing them costs little heap (bytes literals read in place, not tuples of ints:
the tuple form took 17,824 B of heap at import, array copies of the bytes 4,128 B; issue 18's
board budget)."""

from __future__ import annotations

import pytest

from firmware._tables import ATAN, EXP, LENS
from tools.mprun import compile_mpy, run_script

pytestmark = pytest.mark.mpy

#: The import's heap may grow to this (bytes; 3,488 measured with MicroPython 1.27 reading the bytes
#: in place, 4,128 with array copies of them: this bound fails the copies).
TABLES_HEAP_MAX = 3_800

SCRIPT = """
import gc
import hal.compat  # what _tables imports, measured apart (hal's package and the import machinery)
gc.collect()
before = gc.mem_alloc()
import firmware._tables as t
gc.collect()
print("HEAP", gc.mem_alloc() - before)
for name in ("LENS", "EXP", "ATAN"):
    a = getattr(t, name)
    s = 0
    for k in range(257):  # an in-place table has no len(): the firmware only indexes 0..256
        s = (s * 31 + a[k]) & 0xFFFFFF
    print(name, type(a).__name__, a[0], a[256], s)
"""


def digest(a) -> int:
    s = 0
    for v in a:
        s = (s * 31 + v) & 0xFFFFFF
    return s


def test_the_tables_read_back_exactly_and_import_cheaply(tmp_path):
    compile_mpy(tmp_path)
    # as in an lcn export bundle: no firmware/__init__ (it imports every controller, and so the tables)
    (tmp_path / "firmware" / "__init__.mpy").unlink()
    res = run_script(SCRIPT, modules=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.split("\n")
    heap = int(next(ln for ln in lines if ln.startswith("HEAP ")).split()[1])
    rows = {ln.split()[0]: ln.split()[1:] for ln in lines if ln[:4] in ("LENS", "EXP ", "ATAN")}
    # under MicroPython the tables are read in place from the bytes literals, not array copies
    got = {name: [row[0]] + [int(x) for x in row[1:]] for name, row in rows.items()}
    assert {row[0] for row in rows.values()} == {"_InPlace"}, rows
    for name, a in (("LENS", LENS), ("EXP", EXP), ("ATAN", ATAN)):
        assert len(a) == 257 and got[name][1:] == [a[0], a[-1], digest(a)], name
    assert 0 < heap <= TABLES_HEAP_MAX, f"importing firmware._tables took {heap} B of heap"
