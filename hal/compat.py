"""Shims that let the same firmware source run on CPython and MicroPython.

`zeros(code, n)`: an `array` of typecode `code` holding n zeros, allocated at its exact size.
(Building it from a list, `array("h", [0] * n)`, makes MicroPython grow the array element by
element and keep the slack: a 32-entry Q-table took 272 heap bytes that way, 176 this way.)

`const(n)`: MicroPython's compile-time constant (`from micropython import const`); on CPython it
is the identity. Firmware writes `from hal.compat import const` and `_NAME = const(3)`.

MicroPython-compatible: imports only `array` and `micropython` (guarded).
"""

from array import array


def zeros(code, n):
    """array(code) of n zeros (n >= 0), sized exactly, for any typecode `array` takes."""
    # The item size from an 8-byte probe rather than a table of typecodes: on a board every string
    # and name in a module is RAM. The probe is garbage at once (zeros is a boot-time call).
    return array(code, bytes(n * (8 // len(array(code, bytes(8))))))


try:
    from micropython import const  # noqa: F401  (MicroPython)
except ImportError:  # CPython

    def const(n):
        return n
