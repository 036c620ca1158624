# Runs under MicroPython's unix port (not the npm one): the heap of an `lcn export` bundle with its
# modules loaded from the file system ("vfs") or frozen into the binary ("frozen"), as main.py
# imports them, and of one controller; gc.collect() works there (it scans a native stack), so each
# figure is the live heap. Not part of `make test`: it needs a MicroPython source tree (release
# 1.27, as the bundle's .mpy) to build the port with the bundle's modules frozen in:
#
#   printf 'freeze_mpy("BUNDLE", (\n%s))\n' "$(cd BUNDLE && find hal firmware -name '*.mpy' \
#       | sed 's/.*/    "&",/')" > /tmp/frozen.py     # the bundle's manifest.py, less the port include
#   mkdir -p /tmp/nolib && touch /tmp/nolib/README.md     # the manifest needs no micropython-lib
#   make -C micropython/mpy-cross && make -C micropython/ports/unix VARIANT=standard MICROPY_PY_FFI=0 \
#       MICROPY_PY_BTREE=0 MICROPY_PY_SSL=0 MPY_LIB_DIR=/tmp/nolib FROZEN_MANIFEST=/tmp/frozen.py
#   micropython/ports/unix/build-standard/micropython tools/mp/unix_heap.py frozen BUNDLE firmware.lrsf_rl LrsfRl
#
# args: vfs|frozen, the bundle folder, the controller's module and class. Prints
#   UNIXHEAP mode=M imports=B controller=B
# The unix port is 64-bit here (8-byte pointers, 32-byte GC blocks): a 32-bit board's figures are
# expected lower, and the same measurement on one (micropython.mem_info()) is what counts.
import gc
import sys

mode, bundle, module, cls_name = sys.argv[1:5]
sys.path[:] = [sys.argv[0].rpartition("/")[0] or "."]
from bundle_heap import StubHal  # noqa: E402  (the stub lcn export's measurement builds on)

sys.path[:] = ([bundle] if mode == "vfs" else []) + [".frozen"]
blob = b""
try:
    with open(bundle + "/qtable.qt", "rb") as f:
        blob = f.read()
except OSError:
    pass  # a controller that does not learn
hal = StubHal(blob)

# main.py's imports (tools/mp/board_main.py). Importing bundle_heap above (a .py compiled here, as a
# board compiles main.py) paid the import machinery's one-time costs: without it the first frozen
# import measured 4-7 KB more.
seeds = (module, "hal.contract", "hal.framing_rx", "hal.tracklink", "hal.palette", "firmware.params")
gc.collect()
base = gc.mem_alloc()
for m in seeds:
    __import__(m)
gc.collect()
imports = gc.mem_alloc() - base
cls = getattr(sys.modules[module], cls_name)
params = sys.modules["firmware.params"].Params()
gc.collect()
before = gc.mem_alloc()
ctrl = cls(hal, params)
gc.collect()
print("UNIXHEAP mode=%s imports=%d controller=%d" % (mode, imports, gc.mem_alloc() - before))
