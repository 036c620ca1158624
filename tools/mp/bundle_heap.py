# Runs under MicroPython (tools/mp/run_micropython.mjs) over an `lcn export` bundle: the heap the
# bundle needs. `lcn export` (tools.export.heap_script) writes the script: this file, then one part
# per call below, each part after a `#--- top level` line, and parses what report() prints:
#   MODHEAP module=M live=B alloc=B        one line per module, in import order (dependencies first)
#   HEAP imports=B imports_alloc=B controller=B controller_alloc=B load=E
# live: the heap a module's import (or the controller's construction) leaves in use, after a
# collection; alloc: every byte allocated meanwhile, garbage included (an upper bound of the
# transient peak). The WebAssembly port's gc.collect() frees nothing while Python code runs (the
# runner's docstring says why): each part's first gc.collect() runs with no Python code under it
# and frees the garbage of the parts before, so live figures are measured at a part's start.
# imports: every module of the bundle; controller: one controller built on StubHal (its buffers,
# table, state); load: the learner's load_error (0 = the exported Q-table was loaded), -2 for a
# controller that does not learn.
# Also importable on CPython (StubHal only): lcn export's estimate when MicroPython is absent.
import gc
import sys


class StubHal:
    """Just enough HAL to construct a controller: every capability, the store holding `blob`."""

    has_pose = True
    has_tracker = True

    def __init__(self, blob):
        self.blob = blob

    def store_read(self, buf):
        n = len(self.blob)
        for k in range(n):
            buf[k] = self.blob[k]
        return n

    def ticks(self):
        return 0

    def rand(self):
        return 0


_S = {"rows": [], "pending": None}


def _settle():
    """The live heap now (call first in a part); closes the pending row with it."""
    gc.collect()
    now = gc.mem_alloc()
    p = _S["pending"]
    if p is not None:
        _S["rows"].append((p[0], now - p[1], p[2]))
    _S["pending"] = None
    return now


def _pend(label, start):
    gc.collect()  # frees nothing here (code is running): the growth counts every byte allocated
    _S["pending"] = (label, start, gc.mem_alloc() - start)


def load(module):
    start = _settle()
    __import__(module)
    _pend(module, start)


def prepare(module, cls_name, blob_path):
    """The stub HAL and the parameters: made apart, not counted in the controller's heap."""
    _settle()
    blob = b""
    if blob_path:
        with open(blob_path, "rb") as f:
            blob = f.read()
    _S["hal"] = StubHal(blob)
    _S["params"] = sys.modules["firmware.params"].Params()
    _S["cls"] = getattr(sys.modules[module], cls_name)


def build():
    start = _settle()
    _S["ctrl"] = _S["cls"](_S["hal"], _S["params"])
    _pend("", start)


def report():
    _settle()
    rows = _S["rows"]
    for name, live, alloc in rows[:-1]:
        print("MODHEAP module=%s live=%d alloc=%d" % (name, live, alloc))
    learner = getattr(_S["ctrl"], "learner", None)
    load_error = -2 if learner is None else learner.load_error
    ctrl = rows[-1]
    print("HEAP imports=%d imports_alloc=%d controller=%d controller_alloc=%d load=%d" % (
        sum(r[1] for r in rows[:-1]), sum(r[2] for r in rows[:-1]), ctrl[1], ctrl[2], load_error))
