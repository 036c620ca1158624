"""Steps one controller against tests/scripted.py's ScriptedHal with scripted readings.

The same file runs under CPython (the reference) and under MicroPython over an `lcn export`
bundle's .mpy files (tests/mpy/test_export_mpy.py), so both see the very same readings: a 16-bit
linear congruential generator, integers only. The controller boots from `blob` (a .qt Q-table,
or b"" for an empty store) with the default Params.

MicroPython-compatible: no typing, no f-strings of floats; imports scripted and firmware.params.
"""

try:
    from tests.scripted import ScriptedHal  # CPython, from the repository
except ImportError:
    from scripted import ScriptedHal  # MicroPython: the test copies it to /scripted.py

from firmware.params import Params


class Readings:
    """A 16-bit LCG (Numerical Recipes' multiplier, modulo 2**16): the same numbers everywhere."""

    def __init__(self, seed):
        self.x = seed & 0xFFFF

    def next(self, n):
        """A number 0..n-1."""
        self.x = (self.x * 25173 + 13849) & 0xFFFF
        return (self.x * n) >> 16


def run(cls, blob, ticks, seed):
    """(load_error, [(v, w, led) per tick]); load_error -2 for a controller that does not learn."""
    hal = ScriptedHal()
    hal.store = bytearray(blob)
    ctrl = cls(hal, Params())
    learner = getattr(ctrl, "learner", None)
    load = -2 if learner is None else learner.load_error
    r = Readings(seed)
    acts = []
    for t in range(ticks):
        hal.tick = t
        hal.floor_values = [200 + r.next(800), 200 + r.next(800), 200 + r.next(800)]
        hal.obstacle_bits = r.next(4) if r.next(8) == 0 else 0
        dists = [20 + r.next(130) for _ in range(r.next(5))]
        dists.sort()
        hal.neighbor_dists = dists
        hal.cluster = 1 + r.next(8)
        hal.coverage = r.next(1025)
        hal.pose_values = [20 + r.next(860), 20 + r.next(860), r.next(6283)]
        hal.rand_values = [r.next(65536) for _ in range(4)]
        ctrl.step()
        v, w = hal.last_drive
        acts.append((v, w, hal.last_led))
    return load, acts


def main(cls, blob_path, ticks, seed):
    """Under MicroPython: run and print `LOAD e` and one `ACT v w led` line per tick."""
    blob = b""
    if blob_path:
        with open(blob_path, "rb") as f:
            blob = f.read()
    load, acts = run(cls, blob, ticks, seed)
    print("LOAD %d" % load)
    for v, w, led in acts:
        print("ACT %d %d %d" % (v, w, led))
