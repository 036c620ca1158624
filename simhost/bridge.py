"""The brain side of `lcn bridge`: one robot's firmware on the laptop, its body across a link.

`Bridge` runs a controller behind `simhost.node.NodeRunner` (hal.node.Node around
hal.link.LinkHal: the node code of a HIL node, unchanged) on a `FrameTransport` (CAN or serial).
The robot (hal.ports.remote.RemoteLoop, or simhost.sim_robot in the tests) streams FLOOR, POSE,
TRACK and NEIGHBORS then SYNC(t) each tick; on SYNC(t) with every reading in, the controller
steps once and DRIVE(t) goes back (`radio`: with the messages its step sent, as MSG_TX before it;
the body forwards what its radio heard as MSG_FROM + MSG_RX before SYNC). Nothing is transferred at boot: the bridge configures the
node itself (`configure_node`: the configuration blob a plant would send, from the scenario, the
robot index and seed, and the Q-table blob), so rand() and the parameters are the in-process
robot's and the trajectory is the simulator's when the body is.

Per tick it counts (`BridgeStats`): SYNCs answered, late (the answer went out more than
`deadline_s` after its SYNC arrived), incomplete (a reading missing: no answer), repeated SYNCs
(not stepped twice), skipped ticks (the robot's SYNC jumped ahead), restarts (it went back),
malformed frames (LinkHal's and the transport's), link errors (failed sends), response times.
`on_tick(TickView)` hears every SYNC (the dry run prints it, the CLI draws its progress).
`dry_run`: the controller steps and its DRIVE is shown, nothing is sent (the summary says
"stepped, none answered", and counts no late answers: there were none).

The run ends (`stats.end`) after `ticks` answers ("ticks"), when the robot stays silent
`wait_s` before its first frame or `silence_s` after one ("silent"), or when the transport
raises LinkError or every send fails for a second ("cut"); `stats.message` says it in a line.

Must not import tools.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from firmware.params import Params
from hal import wire
from hal.errors import InitError, LinkError
from hal.xfer import XFER_OK, XFER_STATUS_NAMES
from simhost.node import NodeRunner, config_blob
from simhost.scenario import Scenario
from simhost.sim import build_field
from simhost.transport import FrameTransport

_CUT_AFTER_S = 1.0  # every send failing this long: the line is cut
_POLL_S = 0.25  # longest single wait in recv (Ctrl-C and the silence check stay prompt)
_READINGS = (wire.FLOOR, wire.POSE, wire.TRACK, wire.NEIGHBORS)  # what a robot streams, by function code


def brain_params(sc: Scenario) -> Params:
    """The controllers' boot parameters for `sc`, as the simulator and the plant compute them."""
    tau_floor = build_field(sc).wall_band_max(float(sc.coverage_radius_mm))
    return sc.firmware_params(tau_floor)


def configure_node(runner: NodeRunner, sc: Scenario, store: bytes = b"") -> None:
    """Configure and boot `runner`'s controller here, as robot runner.node_id - 1 of `sc`;
    InitError in one line if the node refuses or the controller cannot boot."""
    blob = config_blob(sc, brain_params(sc), runner.node_id - 1, len(store))
    status = runner.node.configure(blob, len(blob), store, len(store))
    if status != XFER_OK:
        what = "Q-table" if status == 7 else "configuration"
        raise InitError(f"robot {runner.node_id}: the {what} was refused: {XFER_STATUS_NAMES[status]}")
    if runner.controller is None:
        raise InitError(runner.faults[-1] if runner.faults else f"robot {runner.node_id}: the controller did not boot")


@dataclass
class TickView:
    """One SYNC as the bridge saw it: the readings LinkHal holds and what came of it."""

    tick: int
    outcome: str  # "stepped", "incomplete" (missing names the readings), "repeated"
    floor: tuple[int, int, int]
    obstacle: int
    pose: tuple[int, int, int]
    cluster_size: int
    coverage: int
    neighbors: tuple[int, ...]
    v: int = 0
    w: int = 0
    led: int = 0
    state: int = 0
    missing: str = ""
    response_ms: float = 0.0

    def line(self) -> str:
        """`t=12 A=512 B=498 C=530 obst=0 x=431 y=220 hdg=1571 n=3 cov=412 nb=160,171 -> v=40 w=-120 led=2 state=1`"""
        a, b, c = self.floor
        x, y, h = self.pose
        nb = ",".join(str(d) for d in self.neighbors) or "-"
        head = (f"t={self.tick} A={a} B={b} C={c} obst={self.obstacle} x={x} y={y} hdg={h} "
                f"n={self.cluster_size} cov={self.coverage} nb={nb}")
        if self.outcome == "stepped":
            return f"{head} -> v={self.v} w={self.w} led={self.led} state={self.state}"
        if self.outcome == "incomplete":
            return f"t={self.tick} incomplete ({self.missing} missing): not stepped"
        return f"{head} (repeated SYNC: not stepped again)"


@dataclass
class BridgeStats:
    """What one bridge run saw; `line()` says it in one line."""

    answered: int = 0
    syncs: int = 0
    late: int = 0
    incomplete: int = 0
    repeated: int = 0
    skipped: int = 0
    restarts: int = 0
    malformed: int = 0
    link_errors: int = 0
    faults: int = 0
    frames_in: int = 0
    frames_out: int = 0
    not_sent: int = 0  # DRIVEs a dry run did not send
    dry_run: bool = False  # `answered` then counts the ticks stepped: nothing was sent
    deadline_ms: float = 100.0  # an answer later than this after its SYNC counted as late (the Bridge's)
    first_tick: int = -1
    last_tick: int = -1
    response_ms_sum: float = 0.0
    response_ms_max: float = 0.0
    wall_s: float = 0.0
    other_nodes: set[int] = field(default_factory=set)  # ids whose readings came instead (a wrong --robot-id?)
    end: str = ""  # "ticks", "silent", "cut", "interrupted"
    message: str = ""
    per_error: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.end in ("ticks", "interrupted")

    def line(self) -> str:
        mean = self.response_ms_sum / self.answered if self.answered else 0.0
        rate = f" ({self.answered / self.wall_s:,.0f} ticks/s)" if self.wall_s > 0 and self.answered else ""
        ticks = f", ticks {self.first_tick:,}..{self.last_tick:,}" if self.first_tick >= 0 else ""
        sent = f"{self.frames_out:,} out" if not self.dry_run else f"0 out (dry run: {self.not_sent:,} DRIVE(s) not sent)"
        # No tick, no time: a mean of nothing is not "0.00 ms".
        timed = f"mean {mean:.2f} ms, max {self.response_ms_max:.2f} ms" if self.answered else "none timed"
        if self.dry_run:  # nothing went back: "answered" would be a claim the robot cannot confirm
            head = (f"{self.answered:,} tick(s) stepped, none answered (dry run) in {self.wall_s:.1f} s{rate}{ticks}; "
                    f"step {timed}; ")
        else:
            head = (f"{self.answered:,} tick(s) answered in {self.wall_s:.1f} s{rate}{ticks}; response {timed}; "
                    f"{self.late:,} late (> {self.deadline_ms:,g} ms), ")
        return (f"{head}{self.incomplete:,} "
                f"incomplete, {self.repeated:,} repeated SYNC(s), {self.skipped:,} skipped, {self.restarts:,} restart(s), "
                f"{self.malformed:,} malformed frame(s), {self.link_errors:,} link error(s), {self.faults:,} fault(s); "
                f"frames {self.frames_in:,} in, {sent}" + (
                    # Only when none of ours were answered: on a shared bus other robots stream too.
                    f"; readings for other node id(s) {', '.join(str(k) for k in sorted(self.other_nodes))} came "
                    "(is --robot-id the robot's node id?)" if self.other_nodes and not self.answered else ""))


class Bridge:
    """Robot `robot_id`'s firmware (scenario `sc`'s controller) driving its body over `transport`.

    :param store: the robot's store at boot (a Q-table blob), b"" for none.
    :param deadline_s: an answer later than this after its SYNC counts as late.
    :param dry_run: step and show, send nothing.
    :param on_tick: called with a `TickView` for every SYNC.
    :param radio: the body has a radio and carries the messages (hal.ports.remote: MSG_TX before
        DRIVE to it, MSG_FROM + MSG_RX before SYNC from it); without, `has_radio` is false and a
        talking controller refuses at boot rather than talk to nobody.
    """

    def __init__(self, transport: FrameTransport, sc: Scenario, robot_id: int, store: bytes = b"", *,
                 deadline_s: float = 0.1, dry_run: bool = False,
                 on_tick: Callable[[TickView], None] | None = None, radio: bool = False) -> None:
        if not 1 <= robot_id <= min(sc.robots, wire.NODE_MAX):
            raise InitError(f"robot id {robot_id}: the scenario has {sc.robots} robot(s), ids 1..{sc.robots}")
        self.transport = transport
        self.scenario = sc
        self.robot_id = robot_id
        self.deadline_s = float(deadline_s)
        self.dry_run = dry_run
        self.on_tick = on_tick
        self.stats = BridgeStats(dry_run=dry_run, deadline_ms=self.deadline_s * 1000.0)
        self._fail_since: float | None = None
        self._id_drive = wire.can_id(wire.DRIVE, robot_id)
        self.runner = NodeRunner(robot_id, sc.controller, self._transmit)
        self.runner.hal.has_radio = bool(radio)
        configure_node(self.runner, sc, store)
        self._last_sync = -1

    def _since(self) -> str:
        """When, for a message about the link: after the last SYNC's tick, or before any SYNC came."""
        return f"after tick {self._last_sync:,}" if self._last_sync >= 0 else "before its first SYNC"

    def _transmit(self, can_id: int, data: bytes) -> None:
        st = self.stats
        if self.dry_run:
            st.not_sent += can_id == self._id_drive
            return
        try:
            self.transport.send(can_id, data)
        except LinkError:
            st.link_errors += 1
            if self._fail_since is None:
                self._fail_since = time.monotonic()
            return
        self._fail_since = None
        st.frames_out += 1

    def _view(self, outcome: str, response_ms: float = 0.0) -> TickView:
        hal = self.runner.hal
        n = min(hal.nb_count, len(hal.nb))
        view = TickView(hal.sync_tick, outcome, tuple(hal.floor_v), hal.obstacle_v, tuple(hal.pose_v),
                        hal.cluster_size_v, hal.coverage_v, tuple(hal.nb[:n]), response_ms=response_ms)
        if outcome == "stepped":
            view.v, view.w, view.led = hal.cmd_v, hal.cmd_w, hal.cmd_led
            view.state = 255 if self.runner.node.faulted else getattr(self.runner.controller, "state", 0)
        elif outcome == "incomplete":
            s = hal.sync_tick & 255
            have = zip(("FLOOR", "POSE", "TRACK", "NEIGHBORS"), hal.seq)  # hal.tracklink's order
            view.missing = ", ".join(name for name, seq in have if seq != s)
        return view

    def _sync_seen(self, arrived: float, steps: int, incomplete: int) -> None:
        st = self.stats
        node = self.runner.node
        t = self.runner.hal.sync_tick
        st.syncs += 1
        if self._last_sync >= 0 and t > self._last_sync + 1:
            st.skipped += t - self._last_sync - 1
        elif 0 <= t < self._last_sync:
            st.restarts += 1
        self._last_sync = t
        if node.steps > steps:
            ms = (time.monotonic() - arrived) * 1000.0
            st.answered += 1
            st.response_ms_sum += ms
            st.response_ms_max = max(st.response_ms_max, ms)
            st.late += ms > self.deadline_s * 1000.0
            if st.first_tick < 0:
                st.first_tick = t
            st.last_tick = t
            view = self._view("stepped", ms)
        elif node.incomplete > incomplete:
            st.incomplete += 1
            view = self._view("incomplete")
        else:
            st.repeated += 1
            view = self._view("repeated")
        if self.on_tick is not None:
            self.on_tick(view)

    def _count_malformed(self) -> None:
        st = self.stats
        hal = self.runner.hal
        st.per_error = {wire.ERROR_NAMES[k]: c for k, c in enumerate(hal.bad_by_error) if c}
        decoder = getattr(self.transport, "decoder", None)  # a serial line's framing (hal.framing)
        extra = decoder.refused() if decoder is not None else 0
        if extra:
            st.per_error["refused by the serial framing"] = extra
        st.malformed = hal.bad_frames + extra
        st.faults = len(self.runner.faults)

    def run(self, ticks: int | None = None, wait_s: float = 10.0, silence_s: float = 2.0) -> BridgeStats:
        """Answer the robot until `ticks` answers, silence or a cut line; return the stats."""
        st = self.stats
        runner = self.runner
        node = runner.node
        recv = self.transport.recv
        flush = None if self.dry_run else getattr(self.transport, "flush", None)  # a serial line buffers writes
        sync_id = wire.SYNC
        t0 = time.monotonic()
        last = t0
        heard = False
        try:
            while ticks is None or st.answered < ticks:
                now = time.monotonic()
                limit = silence_s if heard else wait_s
                if now - last >= limit:
                    st.end = "silent"
                    where = self.transport.name
                    st.message = (f"robot {self.robot_id} silent: no frame for {silence_s:g} s {self._since()} on "
                                  f"{where}; stopped (its watchdog stops its motors)" if heard else
                                  f"robot {self.robot_id} silent: nothing received in {wait_s:g} s on {where}: is it "
                                  "powered, streaming, with the same id, baud rate or bus?")
                    break
                if self._fail_since is not None and now - self._fail_since >= _CUT_AFTER_S:
                    st.end = "cut"
                    st.message = (f"robot {self.robot_id}: every send failed for {_CUT_AFTER_S:g} s on "
                                  f"{self.transport.name}: the line is cut")
                    break
                try:
                    frame = recv(min(_POLL_S, limit - (now - last)))
                except LinkError as exc:
                    st.end = "cut"
                    st.message = f"robot {self.robot_id}: link lost {self._since()}: {exc}"
                    break
                if frame is None:
                    continue
                arrived = time.monotonic()
                last = arrived
                heard = True
                st.frames_in += 1
                can_id, data = frame
                if can_id == sync_id:
                    steps, incomplete, repeated = node.steps, node.incomplete, node.repeated_syncs
                    runner.handle(can_id, data)
                    if node.steps > steps and flush is not None:
                        try:
                            flush()  # the answer goes out now, not when the transport next waits
                        except LinkError as exc:
                            st.end = "cut"
                            st.message = f"robot {self.robot_id}: link lost at tick {runner.hal.sync_tick}: {exc}"
                            break
                    if node.steps > steps or node.incomplete > incomplete or node.repeated_syncs > repeated:
                        self._sync_seen(arrived, steps, incomplete)
                else:
                    runner.handle(can_id, data)
                    if can_id <= 0x7FF and (can_id & 0x780) in _READINGS and (can_id & 0x7F) != self.robot_id:
                        st.other_nodes.add(can_id & 0x7F)
            else:
                st.end = "ticks"
        finally:
            st.wall_s = time.monotonic() - t0
            self._count_malformed()
        return st
