"""hal/wire.py on real MicroPython: every message encoded and decoded under heap_lock(), same as CPython.

One script runs under the WebAssembly MicroPython (a 32-bit port: small ints have 31 bits) and,
with a stub `micropython` module, under CPython. It encodes and decodes every logical message
(edges and seeded random values, u32 fields below 2**30), decodes malformed frames and classifies
frames, all inside micropython.heap_lock(), recording the results in buffers allocated before the
lock; after heap_unlock() it prints them. The two printouts must be equal line for line.
Separately, with the heap unlocked, u32 values >= 2**30 round-trip the same on both, and under the
lock they raise MemoryError on MicroPython only: the big-int limit hal/wire.py documents.
"""

from __future__ import annotations

import contextlib
import io
import random
import sys
import types

import pytest

from hal import catalog, wire
from tools.mprun import run_script

pytestmark = pytest.mark.mpy

SCRIPT = r'''
import micropython
from hal import wire
from hal.compat import zeros

CASES = %(cases)r
FRAMES = %(frames)r
IDS = %(ids)r
BIG = %(big)r


def locked():
    nc = len(CASES)
    nf = len(FRAMES)
    ni = len(IDS)
    buf = bytearray(8)
    out = [0] * 8
    enc = zeros("i", nc)
    enc_bytes = bytearray(8 * nc)
    dec = zeros("i", nc + nf)
    dec_vals = zeros("i", 8 * (nc + nf))
    cls = zeros("i", nc + ni)
    stage = 0
    where = 0
    micropython.heap_lock()
    try:
        for i in range(nc):
            where = i
            case = CASES[i]
            msg = case[0]
            for k in range(8):
                buf[k] = 0xA5
            n = wire.encode(msg, case[1], buf)
            enc[i] = n
            for k in range(8):
                enc_bytes[8 * i + k] = buf[k]
                out[k] = -7
            dec[i] = wire.decode(msg, buf, n, out)
            for k in range(8):
                dec_vals[8 * i + k] = out[k]
            cls[i] = wire.classify(case[2], buf, n)
        stage = 1
        for i in range(nf):
            where = i
            f = FRAMES[i]
            for k in range(8):
                out[k] = -7
            dec[nc + i] = wire.decode(f[0], f[1], f[2], out)
            for k in range(8):
                dec_vals[8 * (nc + i) + k] = out[k]
        stage = 2
        for i in range(ni):
            where = i
            f = IDS[i]
            cls[nc + i] = wire.classify(f[0], f[1], f[2])
        stage = 3
    except MemoryError:
        pass
    micropython.heap_unlock()
    names = ("cases", "frames", "ids")
    print("LOCKED", "ok" if stage == 3 else "MemoryError in " + names[stage] + " " + str(where))
    for i in range(nc):
        print("ENC", i, enc[i], list(enc_bytes[8 * i:8 * i + 8]))
    for i in range(nc + nf):
        print("DEC", i, dec[i], list(dec_vals[8 * i:8 * i + 8]))
    for i in range(nc + ni):
        print("CLS", i, cls[i])


def big():
    buf = bytearray(8)
    out = [0] * 8
    for v in BIG:
        for msg in (wire.M_SYNC, wire.M_HEARTBEAT):
            vals = [v] if msg == wire.M_SYNC else [2, 0, v]
            n = wire.encode(msg, vals, buf)
            r = wire.decode(msg, buf, n, out)
            print("BIG", msg, v, n, list(buf[:n]), r, out[len(vals) - 1] == v)
    n = wire.encode(wire.M_SYNC, [BIG[0]], buf)
    r = 0
    micropython.heap_lock()
    try:
        r = wire.decode(wire.M_SYNC, buf, n, out)
        r = 100 + r
    except MemoryError:
        r = -100
    micropython.heap_unlock()
    print("BIGLOCKED", "MemoryError" if r == -100 else "ok")


locked()
big()
print("DONE")
'''


def cases() -> tuple:
    """(msg, values, can_id): edges and seeded random values of every message, u32 below 2**30."""
    rng = random.Random(7)
    out = []
    for msg in range(wire.MESSAGE_COUNT):
        sigs = catalog.LAYOUT[msg][5]
        his = [min(s[4], (1 << 30) - 1) for s in sigs]
        sets = [[s[3] for s in sigs], his] + [[rng.randint(s[3], h) for s, h in zip(sigs, his)] for _ in range(8)]
        for k, values in enumerate(sets):
            node = 0 if msg in (wire.M_NMT, wire.M_SYNC) else 1 + (k * 37) % wire.NODE_MAX
            base = wire.base_of(msg) if k % 2 or catalog.LAYOUT[msg][2] < 0 else wire.XFER_TX
            out.append((msg, tuple(values), wire.can_id(base, node)))
    return tuple(out)


def frames() -> tuple:
    """(msg, data, n) for decode: wrong lengths, out-of-range fields, padding, wrong mux, bad msg."""
    return (
        (wire.M_FLOOR, bytes([1, 0, 4, 0, 0, 0, 0, 0]), 8),          # floor_a 1024
        (wire.M_FLOOR, bytes(8), 7),                                # wrong length
        (wire.M_DRIVE, bytes([0, 0, 0, 0, 8, 0, 0, 0]), 8),          # led 8
        (wire.M_DRIVE, bytes([0x00, 0x80, 0xFF, 0x7F, 7, 255, 255, 255]), 8),  # signed edges
        (wire.M_POSE, bytes([0, 0, 0, 0, 0, 0x8B, 0x18]), 7),        # heading 6283
        (wire.M_TRACK, bytes([0, 0, 0, 0, 0]), 5),                   # cluster_size 0
        (wire.M_XFER_BEGIN, bytes([1, 3, 0, 0, 0, 0, 0, 0]), 8),     # kind 3
        (wire.M_XFER_BEGIN, bytes([2, 1, 0, 0, 0, 0, 0, 0]), 8),     # wrong mux
        (wire.M_XFER_UPLOAD, bytes([3, 1, 0, 0, 0, 0, 0, 1]), 8),    # padding
        (wire.M_XFER_ACK, bytes([4, 2, 0, 0, 0, 9, 0, 0]), 8),       # padding
        (wire.M_HEARTBEAT, bytes([5, 0, 0, 0, 0, 0]), 6),            # status 5
        (wire.M_TRACK_DELIVER, bytes([0, 1, 0, 0, 0, 1, 0, 0]), 6),  # TRACK and a mask: no who byte
        (99, bytes(8), 8),                                          # unknown msg
    )


def ids() -> tuple:
    """(can_id, data, n) for classify: an unknown function code, node 0, NMT with a node, a robot's own
    SYNC (0x085: robot 5's, a SYNC), bad cmd."""
    data = bytes([9, 1, 0, 0, 0, 0, 0, 0])
    return (
        (0x680, data, 8), (0x781, data, 8), (0x100, data, 8), (0x180, data, 8), (0x085, data, 4),
        (0x001, data, 2), (0x583, data, 8), (0x603, bytes([0, 1, 0, 0, 0, 0, 0, 0]), 8), (0x603, data, 0),
        (0x800, data, 8), (0x7FF, data, 8),
    )


BIG = (1 << 30, (1 << 31) + 5, 0xFFFFFFFF)


def script() -> str:
    return SCRIPT % {"cases": cases(), "frames": frames(), "ids": ids(), "big": BIG}


def run_in_cpython(code: str) -> list[str]:
    stub = types.ModuleType("micropython")
    stub.heap_lock = stub.heap_unlock = lambda: None
    stub.const = lambda x: x
    saved = sys.modules.get("micropython")
    sys.modules["micropython"] = stub
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(code, "wire_script", "exec"), {"__name__": "wire_script"})
    finally:
        if saved is None:
            del sys.modules["micropython"]
        else:
            sys.modules["micropython"] = saved
    return out.getvalue().splitlines()


def test_wire_under_micropython_equals_cpython_without_allocating():
    code = script()
    res = run_script(code, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    mp = res.stdout.splitlines()
    cp = run_in_cpython(code)
    assert mp[-1] == "DONE" and cp[-1] == "DONE"
    assert mp[0] == "LOCKED ok", mp[0]
    mp_locked = [ln for ln in mp if not ln.startswith("BIGLOCKED")]
    cp_locked = [ln for ln in cp if not ln.startswith("BIGLOCKED")]
    assert len(mp_locked) == len(cp_locked)
    for a, b in zip(mp_locked, cp_locked):
        assert a == b
    n_cases = len(cases())
    assert n_cases == 10 * wire.MESSAGE_COUNT
    # The CPython side is itself right: every case encoded, decoded back and classified.
    for i, (msg, values, _fid) in enumerate(cases()):
        assert f"ENC {i} {wire.dlc_of(msg)} " in cp[1 + i]
        assert cp[1 + n_cases + i].startswith(f"DEC {i} {len(values)} {list(values) + [-7] * (8 - len(values))}")
    cls = [int(ln.split()[2]) for ln in cp if ln.startswith("CLS")]
    assert cls[:n_cases] == [c[0] for c in cases()]
    assert cls[n_cases:] == [wire.ERR_UNKNOWN] * 4 + [wire.M_SYNC] + [wire.ERR_UNKNOWN] * 3 + [
        wire.ERR_LENGTH, wire.ERR_UNKNOWN, wire.ERR_UNKNOWN]
    dec = [int(ln.split()[2]) for ln in cp if ln.startswith("DEC")][n_cases:]
    R, L, M, U = wire.ERR_RANGE, wire.ERR_LENGTH, wire.ERR_MUX, wire.ERR_UNKNOWN
    assert dec == [R, L, R, 5, R, R, R, M, R, R, R, L, U]
    big = [ln for ln in mp if ln.startswith("BIG ")]
    assert len(big) == 2 * len(BIG) and all(ln.endswith(" 3 True") or ln.endswith(" 1 True") for ln in big)
    # Documented limit: a u32 >= 2**30 is a big int on the 32-bit port, so decoding it allocates.
    assert "BIGLOCKED MemoryError" in mp and "BIGLOCKED ok" in cp


def test_the_catalog_gives_wires_codec_tables_under_micropython_too():
    code = ("from hal import catalog, wire\n"
            "got = (wire._MSG, wire._SIG, wire._LO, wire._HI, wire._BY_FUNCTION, wire._BY_CMD)\n"
            "print('TABLES', [a == b for a, b in zip(catalog.codec_columns(), got)])\n")
    res = run_script(code, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.lines("TABLES") == ["TABLES [True, True, True, True, True, True]"]
