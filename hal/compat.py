"""Shims that let the same firmware source run on CPython and MicroPython.

`zeros(typecode, n)`: an `array` of n zeros, allocated at its exact size. (Building it from a
list, `array("h", [0] * n)`, makes MicroPython grow the array element by element and keep the
slack: a 32-entry Q-table took 272 heap bytes that way, 176 this way.)

`const(x)`: MicroPython's compile-time constant (`from micropython import const`); on CPython it
is the identity. Firmware writes `from hal.compat import const` and `_NAME = const(3)`.

MicroPython-compatible: imports only `array` and `micropython` (guarded).
"""

from array import array


def zeros(typecode, n):
    """array(typecode) of n zeros (n >= 0), sized exactly; typecodes b B h H i I l L."""
    # Item sizes spelled out rather than a dict of typecodes: on a board every key is a string on the heap.
    if typecode == "b" or typecode == "B":
        return array(typecode, bytes(n))
    if typecode == "h" or typecode == "H":
        return array(typecode, bytes(2 * n))
    if typecode == "i" or typecode == "I" or typecode == "l" or typecode == "L":
        return array(typecode, bytes(4 * n))
    raise KeyError(typecode)


try:
    from micropython import const  # noqa: F401  (MicroPython)
except ImportError:  # CPython

    def const(x):
        return x
