"""`Hal`: the base class of every host's HAL, its docstrings the contract of each call.

hal.contract holds the constants (units, ranges, sizes) and the boot-time checks (`require_*`) and
re-exports this class for hosts (`from hal.contract import Hal`), loading it only when asked: a
board's main.py (BoardHal, over hal.tracklink.TrackLink) does not subclass it, so that its methods,
their names and their error sentences (about 3 KB of a MicroPython heap) stay off the board.
Subclasses override what their hardware has; what they lack raises NotImplementedError, or
CapabilityError for the optional capabilities (`has_pose`, `has_tracker`, `has_radio`).

MicroPython-compatible: imports nothing but hal.errors.
"""

from hal.errors import CapabilityError


class Hal:
    """Base class of every host's HAL. The docstrings are the contract; subclasses implement it.

    Capability flags are class or instance attributes, read at boot:

    - ``has_pose``: `pose()` works (position sensor F, from an arena tracker).
    - ``has_tracker``: `cluster_size()` and `cluster_coverage()` work (arena tracker).
    - ``has_radio``: the message calls work (`send`, `recv`, `recv_from`, `recv_distance`,
      `recv_overflow`, `radio_id`).
    """

    has_pose = False
    has_tracker = False
    has_radio = False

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

    # -- radio (``has_radio``) ---------------------------------------------------------------

    def send(self, buf, n):
        """Broadcast buf[0:n] to the robots within 2 r_c (centre distance, as sensor E sees them).

        It arrives at the next tick (after any latency the host adds), or never (lost, or the
        receiver's inbox was full); nothing says which, as on a real radio.

        :param buf: caller-owned bytes-like (a `bytearray(MSG_MAX)` made at boot), at least n bytes.
        :param n: bytes to send, 1..MSG_MAX.
        :return: 1 when sent; 0 when this step already sent OUTBOX_SIZE messages (not sent).
            An n outside 1..MSG_MAX is a firmware bug: the simulator raises ValueError.
        """
        raise CapabilityError("no radio: send() needs a radio (has_radio)")

    def recv(self, buf):
        """Take the oldest message out of my inbox into the caller's buffer.

        :param buf: caller-owned `bytearray(MSG_MAX)` (made once, at boot); at most len(buf)
            bytes are written (the simulator refuses a buffer shorter than MSG_MAX).
        :return: the message's length, 1..MSG_MAX; 0 when the inbox is empty.
        """
        raise CapabilityError("no radio: recv() needs a radio (has_radio)")

    def recv_from(self):
        """Sender of the message the last `recv()` returned: its `radio_id()`, 0..N-1.

        Two scalar calls (this one and `recv_distance`) rather than a second buffer: each returns
        one small int, which allocates nothing on any port, a firmware that needs neither pays
        nothing, and each host serves them from the message it already holds (a recording keeps
        them with the message, so a replay has no extra event per call).

        :return: 0..N-1; -1 before the first message or after a `recv()` that returned 0.
        """
        raise CapabilityError("no radio: recv_from() needs a radio (has_radio)")

    def recv_distance(self):
        """Centre distance to the sender of the last `recv()`'s message when it was sent, mm.

        The same floored whole mm as `neighbors()` reports (uint16, below 2 r_c).

        :return: 0..2 r_c - 1; -1 before the first message or after a `recv()` that returned 0.
        """
        raise CapabilityError("no radio: recv_distance() needs a radio (has_radio)")

    def recv_overflow(self):
        """Messages dropped since boot because they arrived at a full inbox (INBOX_SIZE).

        Lost messages (radio loss) are not counted: a receiver cannot know of them.

        :return: 0..2**30 - 1 (saturates there: a small int on a 32-bit port).
        """
        raise CapabilityError("no radio: recv_overflow() needs a radio (has_radio)")

    def radio_id(self):
        """My own id on the radio, as other robots' `recv_from()` reports it: 0..N-1.

        :return: 0..N-1 (the host's robot index; on a CAN bus, node id - 1).
        """
        raise CapabilityError("no radio: radio_id() needs a radio (has_radio)")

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
