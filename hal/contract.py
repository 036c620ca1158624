"""The HAL contract: every call a controller may make, with its units and range.

This is the whole interface between firmware and the robot (or the simulator, or a CAN link).
All values are integers so that a reading crosses a CAN frame, a serial frame or a MicroPython
heap without loss. Multi-value reads fill a buffer the caller allocated once (`array('H')`,
`array('h')`) and return a count, like MicroPython's `readinto`; no call allocates.

Hosts subclass `Hal` and override what their hardware has. Optional capabilities (the arena
tracker: `cluster_size`, `cluster_coverage`, `pose`) raise NotImplementedError with a sentence
when missing, and are announced by the flags `has_pose` and `has_tracker` so that a controller
can check them once, at boot (`require_pose`, `require_tracker`), never inside `step()`.

Frame of reference: the arena's origin is its top-left corner, x to the right, y DOWN (screen
coordinates, as in the paper's figures). Headings are measured from +x towards +y, so a positive
turn rate turns the robot clockwise on screen, i.e. to its right.

MicroPython-compatible: imports nothing but `hal` itself (no typing, abc, dataclasses, enum).
"""

from hal.errors import CapabilityError

#: Control ticks per second: `step()` is called this often, `ticks()` counts them.
TICK_HZ = 30

#: Full scale of a floor reading (10-bit ADC); 1023 = field value 1.0.
FLOOR_MAX = 1023

#: Full scale of `cluster_coverage()`; 1024 = the best possible union, TR * pi * r_c**2.
COVERAGE_ONE = 1024

#: One full turn in milliradians, rounded: headings are 0..HEADING_MRAD-1.
HEADING_MRAD = 6283

#: `obstacle()` bits.
OBSTACLE_LEFT = 1   # contact sensor at -45 degrees (left of the nose)
OBSTACLE_RIGHT = 2  # contact sensor at +45 degrees (right of the nose)


class Hal:
    """Base class of every host's HAL. The docstrings are the contract; subclasses implement it.

    Capability flags are class or instance attributes, read at boot:

    - ``has_pose``: `pose()` works (position sensor F, from an arena tracker).
    - ``has_tracker``: `cluster_size()` and `cluster_coverage()` work (arena tracker).
    """

    has_pose = False
    has_tracker = False

    # -- sensors -----------------------------------------------------------------------------

    def floor(self, buf3):
        """Light on the floor under sensors A (centre), B (left, -45 deg), C (right, +45 deg).

        :param buf3: caller-owned buffer of at least 3 ints (`array('H', (0, 0, 0))`);
            filled with A, B, C, each 0..1023 (10-bit ADC; 1023 = field value 1.0).
        :return: 3, the number of values written.
        """
        raise NotImplementedError("this HAL has no floor sensors")

    def obstacle(self):
        """Contact/obstacle sensor D.

        :return: 0..3; bit 0 (OBSTACLE_LEFT): a wall, obstacle or robot within 5 mm of the rim
            at -45 degrees; bit 1 (OBSTACLE_RIGHT): the same at +45 degrees.
        """
        raise NotImplementedError("this HAL has no obstacle sensor")

    def neighbors(self, buf):
        """Communication-range sensor E: robots whose coverage discs overlap ours.

        :param buf: caller-owned `array('H')`; filled with centre distances in mm (uint16) of
            the robots at distance < 2 r_c, nearest first, at most len(buf) of them.
        :return: how many distances were written, 0..len(buf).
        """
        raise NotImplementedError("this HAL has no range sensor")

    def cluster_size(self):
        """Robots in my connected cluster (edge iff centre distance < 2 r_c), me included.

        Needs the arena tracker (``has_tracker``).

        :return: 1..N.
        """
        raise CapabilityError("no tracker: cluster_size() needs an arena tracker")

    def cluster_coverage(self):
        """Union area of my cluster's coverage discs over the best possible, TR * pi * r_c**2.

        Needs the arena tracker (``has_tracker``); the tracker computes the union exactly.

        :return: 0..1024 (1024 = 1.0).
        """
        raise CapabilityError("no tracker: cluster_coverage() needs an arena tracker")

    def pose(self, buf3):
        """Position sensor F: where the tracker sees me.

        Needs ``has_pose``.

        :param buf3: caller-owned buffer of at least 3 ints (`array('h')` or `array('H')`);
            filled with x in mm, y in mm (origin top-left, y down), heading in mrad 0..6282.
        :return: 3.
        """
        raise CapabilityError("no pose: pose() needs a position sensor or an arena tracker")

    def ticks(self):
        """Control ticks since boot (uint32, TICK_HZ per second). The only clock firmware uses."""
        raise NotImplementedError("this HAL has no tick counter")

    def rand(self):
        """16 random bits from this robot's own generator: 0..65535."""
        raise NotImplementedError("this HAL has no random generator")

    # -- actuators ---------------------------------------------------------------------------

    def drive(self, v, w):
        """Set the wheels for the next tick.

        :param v: forward speed in mm/s (int16); negative drives backwards.
        :param w: turn rate in mrad/s (int16); positive turns right (clockwise on screen).
        Values beyond the robot's limits saturate at them; nothing is raised.
        """
        raise NotImplementedError("this HAL has no motors")

    def led(self, color):
        """Set the indicator LED to palette index `color`, 0..7 (see hal.palette)."""
        raise NotImplementedError("this HAL has no LED")

    # -- non-volatile storage ----------------------------------------------------------------

    def store_read(self, buf):
        """Read non-volatile storage into the caller's bytearray.

        :return: bytes read (0 when the store is empty).
        """
        raise NotImplementedError("this HAL has no storage")

    def store_write(self, buf):
        """Write the caller's bytes to non-volatile storage, replacing what was there.

        :return: bytes written; raises ValueError past the board's capacity.
        """
        raise NotImplementedError("this HAL has no storage")


def require_pose(hal, who):
    """Raise CapabilityError at boot when `hal` has no position sensor; `who` names the caller."""
    if not hal.has_pose:
        raise CapabilityError(who + " needs pose() (position sensor F / arena tracker)")


def require_tracker(hal, who):
    """Raise CapabilityError at boot when `hal` has no arena tracker; `who` names the caller."""
    if not hal.has_tracker:
        raise CapabilityError(who + " needs cluster_size() (arena tracker)")
