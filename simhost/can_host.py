"""`lcn run --host can`: every robot's firmware on a node across a python-can bus.

`CanHost` opens the plant's handle on the bus (`simhost.transport.open_can`: virtual,
socketcand, socketcan, pcan, ...) and, with local nodes, a second handle on the same channel
that the plant steps itself (deterministic, no deadline to wait for); external nodes are `lcn
node` processes or boards on the bus. Registered in simhost.links.HOSTS.

Must not import tools.
"""

from __future__ import annotations

from hal.errors import InitError
from simhost.links import LinkHost, LinkOptions
from simhost.scenario import Scenario
from simhost.transport import open_can


class CanHost(LinkHost):
    """The nodes across a CAN bus (see the module docstring)."""

    name = "can"

    def __init__(self, sc: Scenario, options: LinkOptions) -> None:
        super().__init__(sc, options)
        o = options
        if o.nodes == "external" and o.can_interface == "virtual":  # (lcn run says it in its own words first)
            raise InitError("can host: external nodes cannot join python-can's virtual bus (it lives in one process)")
        self.transport = open_can(o.can_interface, o.can_channel, o.can_bitrate, **o.can_options)
        if o.nodes == "local":
            try:
                self.local = open_can(o.can_interface, o.can_channel, o.can_bitrate, **o.can_options)
            except BaseException:
                self.transport.close()
                raise
