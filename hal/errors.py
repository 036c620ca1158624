"""The project's exception tree, shared by firmware and hosts.

One root, `LcnError`; subclasses by phase. Hosts add their own subclasses (a scenario error in
simhost, for example) so that the `lcn` command can catch `LcnError` once and print one line.

MicroPython-compatible: no imports. (MicroPython has TimeoutError via OSError only on some
ports, so `LinkTimeout` derives from LinkError alone here and hosts may mix in TimeoutError.)
"""


class LcnError(Exception):
    """Root of every error this project raises on purpose."""


class InitError(LcnError):
    """Something could not be set up: a controller, a HAL, a bus, a world."""


class CapabilityError(InitError):
    """A controller needs a HAL capability (pose, tracker) that this host lacks."""


class LinkError(LcnError):
    """A link to a robot or node failed: malformed frame, cut line, dead node."""


class LinkTimeout(LinkError):
    """A link did not answer in time."""
