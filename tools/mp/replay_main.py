# Runs under MicroPython (tools/mp/run_micropython.mjs): replay a recording robot by robot, every
# step() inside heap_lock(), and print one line per robot. `lcn replay` and the tests parse them:
#   VERSION <sys.version>
#   HEAP robot=K bytes=B            gc.mem_alloc() growth from constructing the controller
#   RESULT robot=K ticks=T calls=C mismatch=M code=E tick=T0 call=C0 done=D table=HEX|-
#   MEMERR robot=K tick=T           step() allocated at that tick (no traceback under heap_lock)
#   ERROR robot=K tick=T <exception>
import gc
import sys

import micropython

from firmware import CONTROLLERS
from firmware.params import Params
from firmware.qtable import blob_size, pack_blob
from hal.replay import Recording, ReplayHal

def hexlify(buf, n):
    digits = "0123456789abcdef"
    return "".join([digits[b >> 4] + digits[b & 15] for b in buf[:n]])


def table_hex(ctrl):
    learner = getattr(ctrl, "learner", None)
    if learner is None:
        return "-"
    q = learner.q
    buf = bytearray(blob_size(q.states, q.actions, len(learner.name)))
    n = pack_blob(buf, learner.name, q.states, q.actions, q.values)
    return hexlify(buf, n)


def replay_robot(rec, k, cls):
    hal = ReplayHal(rec.stream(k))
    params = rec.apply_params(Params(), Params.FIELDS)
    gc.collect()
    before = gc.mem_alloc()
    ctrl = cls(hal, params)
    gc.collect()
    print("HEAP robot=%d bytes=%d" % (k, gc.mem_alloc() - before))
    step = ctrl.step
    ticks = 0
    while True:
        t = hal.begin_tick()
        if t < 0:
            break
        micropython.heap_lock()
        try:
            step()
        except MemoryError:
            micropython.heap_unlock()
            print("MEMERR robot=%d tick=%d" % (k, t))
            return
        except Exception as e:
            micropython.heap_unlock()
            print("ERROR robot=%d tick=%d %s: %s" % (k, t, type(e).__name__, e))
            return
        micropython.heap_unlock()
        ticks += 1
        if hal.mismatch:
            break
    print("RESULT robot=%d ticks=%d calls=%d mismatch=%d code=%d tick=%d call=%d done=%d table=%s" % (
        k, ticks, hal.calls, hal.mismatch, hal.mismatch_code, hal.mismatch_tick, hal.mismatch_call,
        hal.done(), table_hex(ctrl)))


def main(path, override):
    print("VERSION " + sys.version)
    with open(path, "rb") as f:
        rec = Recording(f)
        cls = CONTROLLERS[rec.controller] if override is None else override
        for k in range(rec.robots):
            replay_robot(rec, k, cls)
            gc.collect()
