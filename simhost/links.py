"""Where a run's firmware runs: hosts chosen by name, each one what `lcn run --host NAME` opens.

`HOSTS` maps a name to ("module", "Class"), imported only when chosen (python-can's interface
registry is the model: a host whose driver, python-can or pyserial, is missing breaks only that
host), and `lcn run --host` takes its choices from it:

- ``sim``: `InProcessHost` (here): the firmware in this process, called by the simulation (no link);
- ``can``: `simhost.can_host.CanHost`: every robot's firmware on a node across a python-can bus;
- ``serial``: `simhost.serial_host.SerialHost`: the same across a serial line (COBS frames).

A host is made with the scenario and the run's `LinkOptions` (plain values; the CLI fills them)
and opens what it needs at once. `simulation(stores)` builds what runs the trial (a `Simulation`,
or a `BusPlant` whose nodes are booted and configured); `run()` runs it; `finish()` collects the
learning tables the nodes hold and stops them; `close()` frees the link (also after an error).
The plant writes the link section of summary.json itself (`BusPlant.link_summary`), for the line
it used. Warnings a host has for the user after the run are in `warnings`.

Must not import tools.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, replace
from typing import Callable

from firmware import CONTROLLERS
from hal.errors import InitError
from simhost.plant import BusPlant
from simhost.scenario import Scenario
from simhost.sim import RunResult, Simulation
from simhost.transport import FaultSpec, FrameTransport

#: Host name -> ("module", "Class"), imported when chosen.
HOSTS: dict[str, tuple[str, str]] = {
    "sim": ("simhost.links", "InProcessHost"),
    "can": ("simhost.can_host", "CanHost"),
    "serial": ("simhost.serial_host", "SerialHost"),
}


@dataclass(frozen=True)
class LinkOptions:
    """What the command line says about the link (`lcn run` fills every field from its options).

    :param nodes: "local": the nodes run in this process; "external": other processes or robots.
    :param deadline_s: how long a tick waits for every DRIVE (wall clock).
    :param watchdog_ticks: a robot keeps its last command at most this many ticks without a DRIVE.
    :param boot_timeout_s: how long the plant waits for every node to boot and be configured.
    :param can_log: write every frame there (.log, .asc, .blf), stamped in simulated time.
    :param faults: frames dropped, delayed and duplicated at the plant's end (seeded).
    :param can_interface: python-can interface; `can_channel` its channel (already resolved),
        `can_bitrate` its bit rate (and the bus-load figures'), `can_options` any other argument.
    :param serial_port: the plant's end of a serial line (a pyserial URL; external nodes).
    :param baud: the serial line's bit rate (8N1), also its load figures'.
    :param fault_flip: probability that a byte on the serial line is corrupted, each direction.
    """

    nodes: str = "local"
    deadline_s: float = 1.0
    watchdog_ticks: int = 0
    boot_timeout_s: float = 10.0
    can_log: str | None = None
    faults: FaultSpec = field(default_factory=FaultSpec)
    can_interface: str = "virtual"
    can_channel: str | None = None
    can_bitrate: int = 1_000_000
    can_options: dict = field(default_factory=dict)
    serial_port: str | None = None
    baud: int = 1_000_000
    fault_flip: float = 0.0


class Host:
    """One way to reach the robots' firmware for a run (see the module docstring)."""

    name = "host"

    def __init__(self, sc: Scenario, options: LinkOptions) -> None:
        self.scenario = sc
        self.options = options
        self.warnings: list[str] = []

    def simulation(self, stores: bytes | None, record_io: bool = False) -> Simulation:
        """What runs the trial, ready to run."""
        raise NotImplementedError

    def run(self, sim: Simulation, record_every: int, progress: Callable[[int, int], None] | None = None) -> RunResult:
        return sim.run(record_every=record_every, progress=progress)

    def finish(self, sim: Simulation) -> list[bytes | None]:
        """After a run: the tables the nodes hold (learning controllers; [] otherwise), nodes stopped."""
        return []

    def close(self) -> None:
        """Free what the host opened (idempotent; also after an error)."""

    def __enter__(self) -> Host:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessHost(Host):
    """The firmware in this process (`lcn run`, `--host sim`): the simulation calls it; no link."""

    name = "sim"

    def simulation(self, stores: bytes | None, record_io: bool = False) -> Simulation:
        return Simulation(self.scenario, stores=stores, record_io=record_io)


class LinkHost(Host):
    """A host whose firmware runs on nodes across a `FrameTransport`: the plant's end `transport`,
    and with local nodes either their end `local`, stepped by the plant (CAN), or a thread that
    serves its own end (serial: simhost.node_thread). Subclasses open them in `__init__`."""

    def __init__(self, sc: Scenario, options: LinkOptions) -> None:
        super().__init__(sc, options)
        self.transport: FrameTransport | None = None
        self.local: FrameTransport | None = None
        self.plant: BusPlant | None = None

    def plant_options(self) -> dict:
        """More BusPlant arguments (a serial line's local nodes: who they are, when a tick settled)."""
        return {}

    def simulation(self, stores: bytes | None, record_io: bool = False) -> BusPlant:
        if record_io:
            raise InitError(f"{self.name} host: record_io records the in-process HAL, which a plant has not")
        o = self.options
        faults = replace(o.faults, seed=self.scenario.seed)
        faults.validate()
        assert self.transport is not None
        self.plant = BusPlant(self.scenario, self.transport, local_transport=self.local, stores=stores,
                              deadline_s=o.deadline_s, watchdog_ticks=o.watchdog_ticks,
                              boot_timeout_s=o.boot_timeout_s, bitrate=o.can_bitrate, can_log=o.can_log,
                              faults=faults, **self.plant_options())
        return self.plant

    def finish(self, sim: Simulation) -> list[bytes | None]:
        assert isinstance(sim, BusPlant)
        blobs = sim.upload_stores() if hasattr(CONTROLLERS[self.scenario.controller], "RL_ACTIONS") else []
        sim.finish()
        return blobs

    def close(self) -> None:
        if self.plant is not None:
            self.plant.close()  # its log and both transports
            self.plant = None
            return
        for t in (self.transport, self.local):  # the plant was never built (its boot failed)
            if t is not None:
                t.close()


def host_class(name: str) -> type[Host]:
    """The host registered as `name`, imported now."""
    try:
        module, cls = HOSTS[name]
    except KeyError:
        raise InitError(f"no host {name!r}: choose one of {', '.join(sorted(HOSTS))}") from None
    return getattr(importlib.import_module(module), cls)


def open_host(name: str, sc: Scenario, options: LinkOptions | None = None) -> Host:
    """Make (and open) the host registered as `name` for scenario `sc`."""
    return host_class(name)(sc, options or LinkOptions())
