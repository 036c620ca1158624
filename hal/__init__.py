"""hal: what firmware may call. The contract (hal.contract; its `Hal` base in hal.base), the LED palette,
the error tree.

A robot's code is exactly `hal/` + `firmware/` (+ a board port): everything here must import
on MicroPython, so nothing here imports numpy, pymunk, typing, abc, dataclasses or enum.
"""

from hal.contract import (  # noqa: F401
    COVERAGE_ONE,
    FLOOR_MAX,
    HEADING_MRAD,
    OBSTACLE_LEFT,
    OBSTACLE_RIGHT,
    TICK_HZ,
    require_pose,
    require_tracker,
)
from hal.errors import CapabilityError, InitError, LcnError, LinkError, LinkTimeout  # noqa: F401
