"""hal/framing.py on real MicroPython: frames encoded and a byte stream decoded under heap_lock(),
byte for byte the same as CPython (the PyPI-checked codec of tests/test_framing.py)."""

from __future__ import annotations

import random

import pytest

from tests.mpy.test_wire_mpy import run_in_cpython
from tests.test_framing import catalog_frames
from tools.mprun import run_script

pytestmark = pytest.mark.mpy

SCRIPT = r'''
import micropython
from hal import framing

FRAMES = %(frames)r
STREAM = %(stream)r


def main():
    out = bytearray(framing.MAX_WIRE)
    enc = bytearray(framing.MAX_WIRE * len(FRAMES))
    lens = bytearray(len(FRAMES))
    got = bytearray(10 * len(FRAMES))
    count = [0]
    dec = framing.FrameDecoder()

    def sink(can_id, data, n):
        k = count[0]
        if k < len(FRAMES):
            got[10 * k] = can_id >> 8
            got[10 * k + 1] = can_id & 0xFF
            for i in range(n):
                got[10 * k + 2 + i] = data[i]
        count[0] = k + 1

    ok = False
    micropython.heap_lock()
    try:
        for k in range(len(FRAMES)):
            f = FRAMES[k]
            n = framing.encode_frame(f[0], f[1], len(f[1]), out)
            lens[k] = n
            for i in range(n):
                enc[framing.MAX_WIRE * k + i] = out[i]
        dec.feed(STREAM, len(STREAM), sink)
        ok = True
    except MemoryError:
        pass
    micropython.heap_unlock()
    print("LOCKED", "ok" if ok else "MemoryError")
    for k in range(len(FRAMES)):
        print("ENC", list(enc[framing.MAX_WIRE * k:framing.MAX_WIRE * k + lens[k]]))
    print("GOT", count[0], dec.frames, list(dec.errors), dec.skipped)
    print("BYTES", list(got[:10 * min(count[0], len(FRAMES))]))


main()
print("DONE")
'''


def test_framing_under_micropython_equals_cpython_without_allocating():
    rng = random.Random(21)
    frames = catalog_frames(rng, 60)
    stream = bytearray()
    from tests.test_framing import encode

    for i, (can_id, payload) in enumerate(frames):
        e = bytearray(encode(can_id, payload))
        if i % 9 == 4:
            e[2] ^= 0x10  # a refused frame now and then
        stream += e
    code = SCRIPT % {"frames": tuple(frames), "stream": bytes(stream)}
    res = run_script(code, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    mp = res.stdout.splitlines()
    assert mp[0] == "LOCKED ok" and mp[-1] == "DONE"
    assert mp == run_in_cpython(code)
    got = [ln for ln in mp if ln.startswith("GOT")][0].split()
    assert int(got[1]) == len(frames) - sum(1 for i in range(len(frames)) if i % 9 == 4)
