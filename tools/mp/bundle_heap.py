# Runs under MicroPython (tools/mp/run_micropython.mjs) over an `lcn export` bundle: the heap the
# bundle needs, measured the way the firmware tests measure a controller (gc.mem_alloc() growth,
# after gc.collect()). `lcn export` parses the one line it prints:
#   HEAP imports=B controller=B load=E
# imports: importing every module of the bundle (their bytecode and objects live on the heap);
# controller: constructing one controller (its buffers, table, state); load: the learner's
# load_error (0 = the exported Q-table was loaded), -2 for a controller that does not learn.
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


def measure(modules, module, cls_name, blob_path):
    blob = b""
    if blob_path:
        with open(blob_path, "rb") as f:
            blob = f.read()
    hal = StubHal(blob)
    gc.collect()
    base = gc.mem_alloc()
    for m in modules:
        __import__(m)
    gc.collect()
    imported = gc.mem_alloc()
    cls = getattr(sys.modules[module], cls_name)
    params = sys.modules["firmware.params"].Params()
    gc.collect()
    before = gc.mem_alloc()
    ctrl = cls(hal, params)
    gc.collect()
    grown = gc.mem_alloc() - before
    learner = getattr(ctrl, "learner", None)
    load = -2 if learner is None else learner.load_error
    print("HEAP imports=%d controller=%d load=%d" % (imported - base, grown, load))
