"""`frozen_gc()`: keep Python's cyclic garbage collector off the objects of a built world for a run.

A trial builds its world (bodies, HALs, controllers, their buffers: 300,000 tracked objects at
4,096 robots, 44,000 at 8) and then only reads and rewrites them; every full collection walks
them all again (12 ms at 8 robots, once in 5,000 ticks). `gc.freeze()` after the build moves
them into the permanent generation, which no collection visits; the run's own short-lived
objects are collected as before (the thresholds stay, the collector stays on).

A library must not leave the process's collector changed: on leaving, whatever the way out,
the objects go back to the oldest generation (`gc.unfreeze()`) and the caller's thresholds and
enabled state are restored. A caller that froze objects itself is left alone (`gc.unfreeze()`
cannot tell its objects from ours), and so is a caller that turned the collector off.

Must not import tools or firmware (it imports nothing of the project).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def frozen_gc() -> Iterator[bool]:
    """Freeze every object tracked now for the body of the `with`; yields whether it froze."""
    enabled = gc.isenabled()
    threshold = gc.get_threshold()
    freeze = enabled and gc.get_freeze_count() == 0
    if freeze:
        gc.freeze()
    try:
        yield freeze
    finally:
        if freeze:
            gc.unfreeze()
        gc.set_threshold(*threshold)
        if enabled:
            gc.enable()
        else:
            gc.disable()
