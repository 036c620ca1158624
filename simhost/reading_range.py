"""A reading the plant must send that does not fit its frame: `unfit_reading()` and its error.

hal.wire gives every field of every frame a range; a value outside it (or not an int) means the
world produced a reading no robot could receive, so the run stops with one line naming the
robot, the message, the field, the value, its range and the likely cause.

Must not import tools.
"""

from __future__ import annotations

from hal import catalog, wire
from hal.errors import InitError, LcnError


class ReadingRangeError(LcnError):
    """A value the plant must send does not fit its frame's field (hal.wire's ranges): the world
    produced a reading no robot could receive, so the run stops. `exit_code` 3, as a broken
    physics invariant (simhost.invariants): the input was fine, the numbers are not. The results
    recorded before it stay sound (Simulation.run hands them over as the error's `partial`)."""

    exit_code = 3


#: What most likely produced an unfit value, by message (and field).
_UNFIT_CAUSE = {
    (wire.M_POSE, "heading"): "the heading was not wrapped to 0..2 pi (a bug in simhost.sensors)",
    wire.M_POSE: "the robot left the arena or the physics is wrong",
    wire.M_NEIGHBORS: "a robot left the arena or the physics is wrong",
    wire.M_FLOOR: "the floor model read outside the 10-bit ADC's range (a bug in simhost.sensors or the field)",
    wire.M_TRACK: "the arena tracker's cluster figures are wrong (a bug in simhost.metrics)",
}


def unfit_reading(msg: int, values: list, node: int, tick: int) -> LcnError:
    """The one-line error for `values` that wire.encode refused for message `msg` to `node`:
    the robot, the message, the first field that does not fit, its value and its range."""
    name = catalog.MESSAGE_NAMES[msg] if 0 <= msg < len(catalog.MESSAGE_NAMES) else str(msg)
    signals = catalog.LAYOUT[msg][5] if 0 <= msg < len(catalog.LAYOUT) else ()
    to = "every node" if node == 0 else f"robot {node - 1} (node {node})"
    for i, sig in enumerate(signals):
        v = values[i]
        lo, hi, field_name, unit = sig[3], sig[4], sig[5], sig[6]
        if type(v) is int and lo <= v <= hi:
            continue
        shown = f"{v!r}" if type(v) is int else f"{v!r} ({type(v).__name__}, not an int)"
        cause = _UNFIT_CAUSE.get((msg, field_name)) or _UNFIT_CAUSE.get(msg) or "a bug in lcn's plant"
        return ReadingRangeError(f"tick {tick}: the {name} frame for {to}: field {field_name} = {shown} does not fit "
                                 f"its range ({lo}..{hi}{' ' + unit if unit else ''}); {cause}")
    return InitError(f"internal: encoding {name} for node {node} failed: values {list(values[:len(signals)])}")
