"""The HAL contract: every call a controller may make, with its units and range.

This is the whole interface between firmware and the robot (or the simulator, or a CAN link).
All values are integers so that a reading crosses a CAN frame, a serial frame or a MicroPython
heap without loss. Multi-value reads fill a buffer the caller allocated once (`array('H')`,
`array('h')`) and return a count, like MicroPython's `readinto`; no call allocates.

Hosts subclass `Hal` (hal.base, re-exported here for them; a board's main.py does without it) and
override what their hardware has. Optional capabilities (the arena
tracker: `cluster_size`, `cluster_coverage`, `pose`) raise NotImplementedError with a sentence
when missing, and are announced by the flags `has_pose` and `has_tracker` so that a controller
can check them once, at boot (`require_pose`, `require_tracker`), never inside `step()`. The
radio (`send`, `recv`, `recv_from`, `recv_distance`, `recv_overflow`, `radio_id`) is announced
by `has_radio` and checked with `require_radio`, the same way.

Messages (the radio): a robot broadcasts up to MSG_MAX bytes (one classic CAN payload) to the
robots whose centre is closer than 2 r_c to its own, the range of sensor E, judged when it
sends. A message sent during the step of tick t is in the receivers' inboxes before their step
of tick t + 1 (a host may add latency or lose messages: the simulator's `[radio]` scenario
table). Each tick's arrivals enter an inbox in the order of their senders' ids, then of sending
(as a CAN bus's arbitration would order them). An inbox holds INBOX_SIZE messages; a message
that arrives at a full inbox is dropped and counted (`recv_overflow()`): the oldest are kept,
as a CAN controller's receive FIFO keeps what it holds on overrun, so what a robot reads is
never reordered. A step may send at most OUTBOX_SIZE messages.

Frame of reference: the arena's origin is its top-left corner, x to the right, y DOWN (screen
coordinates, as in the paper's figures). Headings are measured from +x towards +y, so a positive
turn rate turns the robot clockwise on screen, i.e. to its right.

MicroPython-compatible: imports nothing but `hal` itself (hal.base only when `Hal` is asked for) (no typing, abc, dataclasses, enum).
"""

from hal.errors import CapabilityError

#: False when running; a type checker takes it as True and sees `Hal` imported (see __getattr__).
TYPE_CHECKING = False
if TYPE_CHECKING:
    from hal.base import Hal  # noqa: F401

#: Control ticks per second: `step()` is called this often, `ticks()` counts them.
TICK_HZ = 30

#: Full scale of a floor reading (10-bit ADC); 1023 = field value 1.0.
FLOOR_MAX = 1023

#: Full scale of `cluster_coverage()`; 1024 = the best possible union, TR * pi * r_c**2.
COVERAGE_ONE = 1024

#: One full turn in milliradians, rounded: headings are 0..HEADING_MRAD-1.
HEADING_MRAD = 6283

#: Most bytes in one message (`send`, `recv`): one classic CAN payload.
MSG_MAX = 8

#: Messages one robot's inbox holds; later arrivals are dropped and counted (`recv_overflow`).
#: Eight: a robot at the paper's density has at most about six neighbours within 2 r_c, each
#: sending a message a tick, with room to spare for one tick unread.
INBOX_SIZE = 8

#: Messages one step may send; `send` returns 0 beyond (the message is not sent). Two a tick
#: at 8 robots is 480 frames a second, the bus-load budget of a CAN host.
OUTBOX_SIZE = 2

#: `obstacle()` bits.
OBSTACLE_LEFT = 1   # contact sensor at -45 degrees (left of the nose)
OBSTACLE_RIGHT = 2  # contact sensor at +45 degrees (right of the nose)


def require_pose(hal, name):
    """Raise CapabilityError at boot when `hal` has no position sensor; `name` names the caller.

    (`name`, a MicroPython built-in name: an argument's name of its own would be a string in RAM.)
    """
    if not hal.has_pose:
        raise CapabilityError(name + " needs pose() (position sensor F / arena tracker)")


def require_radio(hal, name):
    """Raise CapabilityError at boot when `hal` has no radio; `name` names the caller."""
    if not hal.has_radio:
        raise CapabilityError(name + " needs send()/recv() (a radio)")


def require_tracker(hal, name):
    """Raise CapabilityError at boot when `hal` has no arena tracker; `name` names the caller."""
    if not hal.has_tracker:
        raise CapabilityError(name + " needs cluster_size() (arena tracker)")


def __getattr__(name):
    """`from hal.contract import Hal` (hosts): the base class, from hal.base, imported when first asked for.

    Lazily, so that a board, whose code never asks for it, does not load it (hal.base says why).
    """
    if name == "Hal":
        from hal.base import Hal

        return Hal
    raise AttributeError(name)
