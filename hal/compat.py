"""Shims that let the same firmware source run on CPython and MicroPython.

`const(x)`: MicroPython's compile-time constant (`from micropython import const`); on CPython it
is the identity. Firmware writes `from hal.compat import const` and `_NAME = const(3)`.

MicroPython-compatible: imports only `micropython`, guarded.
"""

try:
    from micropython import const  # noqa: F401  (MicroPython)
except ImportError:  # CPython

    def const(x):
        return x
