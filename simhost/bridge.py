"""The brain side of `lcn bridge`: robots' firmware on the laptop, their bodies across one link.

`Bridge` runs one controller per robot id behind `simhost.node.NodeRunner` (hal.node.Node around
hal.link.LinkHal: the node code of a HIL node, unchanged), all on one `FrameTransport` (a CAN
bus, or a serial line: a cable, a radio dongle, RS-485 multi-drop), in one process with one
receive loop. Each robot (hal.ports.remote.RemoteLoop, or simhost.sim_robot in the tests)
streams FLOOR, POSE, TRACK and NEIGHBORS then its SYNC(t) each tick; on its SYNC(t) with every
reading in, its controller steps once and DRIVE(t) goes back (`radio`: with the messages its
step sent, as MSG_TX before it; the body forwards what its radio heard as MSG_FROM + MSG_RX
before SYNC). Nothing is transferred at boot: the bridge configures each node itself
(`configure_node`: the configuration blob a plant would send, from the scenario, the robot index
and seed, and the Q-table blob), so rand() and the parameters are the in-process robot's and the
trajectory is the simulator's when the body is.

Many robots on one line: every frame carries its node id (id = function base + node), SYNC
included. The catalog choice: a robot's SYNC is *addressed*, at 0x080 + its node id (the
function code and layout of the plant's SYNC, tick u32; hal/lcn.dbc decodes it with its 0x780
mask), and means "robot k's readings of tick t are complete". So each robot keeps its own
clock, watchdog and deadline, as a lone robot does: the bridge steps robot k on robot k's SYNC
and never waits for another, a robot that drops out (silent, or its ticks jump) costs the others
nothing, and it is taken back at its next complete tick. One SYNC for all with per-node
readings would need a clock master among robots that cannot hear each other (a radio dongle,
RS-485) and a rule for when a tick ends without some robot's readings; the addressed SYNC costs
one 4-byte frame per robot and tick (about 80 bits on CAN, 10 bytes on serial: simhost.line_budget).
The plant's broadcast SYNC (node 0; HIL runs, unchanged) is still taken: it ends the tick of
every robot driven here (a body flashed before addressed SYNCs, or a host whose bodies share one
clock). Frames for each robot go to its node alone (an acceptance filter per robot); readings
or SYNCs of ids not driven here are counted in `other_nodes`; malformed frames of no robot here
in the line's count.

Per robot (`RobotStats`) and in all (`BridgeStats`): SYNCs answered, late (the answer went out
more than `deadline_s` after its SYNC arrived), incomplete (a reading missing: no answer),
repeated SYNCs (not stepped twice), skipped ticks (the robot's SYNC jumped ahead), restarts (it
went back), malformed frames (LinkHal's and the transport's), link errors (failed sends),
response times; with several robots also dropouts (silent `silence_s` while the line lives, or
its ticks jumped) and rejoins (answered again after one), each logged in a line. The line's
frames, CAN bits and serial bytes (simhost.line_budget.LineCount) give the per-tick load.
`on_tick(TickView)` hears every SYNC (the dry run prints it, the CLI draws its progress).
`dry_run`: the controllers step and their DRIVEs are shown, nothing is sent (the summary says
"stepped, none answered", and counts no late answers: there were none).

The run ends (`stats.end`) once every robot has `ticks` ticks answered or skipped, or has
dropped out ("ticks"); when the line stays silent `wait_s` before its first frame or `silence_s`
after one ("silent"), or the transport raises LinkError or every send fails for a second
("cut"); `stats.message` says it in a line.

Must not import tools.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

from firmware.params import Params
from hal import wire
from hal.errors import InitError, LinkError
from hal.xfer import XFER_OK, XFER_STATUS_NAMES
from simhost.line_budget import IN, OUT, LineCount, TickLoad
from simhost.node import NodeRunner, config_blob
from simhost.scenario import Scenario
from simhost.sim import build_field
from simhost.transport import FrameTransport

log = logging.getLogger("lcn.bridge")

_CUT_AFTER_S = 1.0  # every send failing this long: the line is cut
_POLL_S = 0.25  # longest single wait in recv (Ctrl-C and the silence check stay prompt)
_CHECK_S = 0.05  # how often several robots are checked for one that fell silent (not at every frame)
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


def id_list(ids: list[int]) -> str:
    """`1..8` for a run of ids, else `1, 3, 5`."""
    return f"{ids[0]}..{ids[-1]}" if len(ids) > 2 and ids == list(range(ids[0], ids[-1] + 1)) else \
        ", ".join(str(k) for k in ids)


@dataclass
class TickView:
    """One SYNC as the bridge saw it: the readings robot `robot`'s LinkHal holds and what came of it."""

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
    robot: int = 0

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
class TickCounts:
    """What SYNCs came to and what was answered: one robot's (RobotStats) or every robot's (BridgeStats)."""

    answered: int = 0
    syncs: int = 0
    late: int = 0
    incomplete: int = 0
    repeated: int = 0
    skipped: int = 0
    restarts: int = 0
    malformed: int = 0
    faults: int = 0
    first_tick: int = -1
    last_tick: int = -1
    response_ms_sum: float = 0.0
    response_ms_max: float = 0.0

    def answer(self, tick: int, ms: float, late: bool) -> None:
        """Count tick `tick` answered `ms` after its SYNC arrived."""
        self.answered += 1
        self.response_ms_sum += ms
        self.response_ms_max = max(self.response_ms_max, ms)
        self.late += late
        self.first_tick = tick if self.first_tick < 0 else min(self.first_tick, tick)
        self.last_tick = max(self.last_tick, tick)


@dataclass
class RobotStats(TickCounts):
    """What one robot of a bridge run did; `line()` says it in one line."""

    robot: int = 0
    dropouts: int = 0  # times it went missing: silent while the line lived, or its ticks jumped
    rejoins: int = 0  # times it answered again after a dropout
    heard: bool = False
    silent: bool = False  # silent now (dropped out, not back)

    def line(self) -> str:
        if not self.heard:
            return f"robot {self.robot}: never heard (no frame with its node id)"
        mean = self.response_ms_sum / self.answered if self.answered else 0.0
        ticks = f", ticks {self.first_tick:,}..{self.last_tick:,}" if self.first_tick >= 0 else ""
        timed = f"response mean {mean:.2f} ms, max {self.response_ms_max:.2f} ms" if self.answered else "none timed"
        now = f"; silent since tick {self.last_tick:,}" if self.silent else ""
        return (f"robot {self.robot}: {self.answered:,} answered{ticks}; {timed}; {self.late:,} late, "
                f"{self.incomplete:,} incomplete, {self.repeated:,} repeated, {self.skipped:,} skipped, "
                f"{self.dropouts:,} dropout(s), {self.rejoins:,} rejoin(s), {self.restarts:,} restart(s), "
                f"{self.malformed:,} malformed, {self.faults:,} fault(s){now}")


@dataclass
class BridgeStats(TickCounts):
    """What one bridge run saw, every robot together; `line()` says it in one line, `robots` per robot."""

    link_errors: int = 0
    frames_in: int = 0
    frames_out: int = 0
    not_sent: int = 0  # DRIVEs a dry run did not send
    dry_run: bool = False  # `answered` then counts the ticks stepped: nothing was sent
    deadline_ms: float = 100.0  # an answer later than this after its SYNC counted as late (the Bridge's)
    wall_s: float = 0.0
    other_nodes: set[int] = field(default_factory=set)  # ids whose readings came instead (a wrong --robot-id?)
    end: str = ""  # "ticks", "silent", "cut", "interrupted"
    message: str = ""
    per_error: dict[str, int] = field(default_factory=dict)
    robots: list[RobotStats] = field(default_factory=list)
    host: str = ""  # the line: "can" or "serial" (which load `line()` gives)
    load: TickLoad | None = None  # the mean tick's traffic (set at the end)

    @property
    def ok(self) -> bool:
        return self.end in ("ticks", "interrupted")

    def load_text(self) -> str:
        """`line per tick: 5.0 frames in, 1.0 out, 602 bits (CAN, stuffed)`; '' before a tick."""
        ld = self.load
        if ld is None:
            return ""
        if self.host == "serial":
            size = f"{ld.serial_in:,.0f} B in, {ld.serial_out:,.0f} B out (serial framing)"
        else:
            size = f"{ld.can_bits:,.0f} bits (CAN, stuffed)"
        return f"; line per tick: {ld.frames_in:,.1f} frames in, {ld.frames_out:,.1f} out, {size}"

    def line(self) -> str:
        n = max(1, len(self.robots))
        mean = self.response_ms_sum / self.answered if self.answered else 0.0
        rate = f" ({self.answered / n / self.wall_s:,.0f} ticks/s)" if self.wall_s > 0 and self.answered else ""
        ticks = f", ticks {self.first_tick:,}..{self.last_tick:,}" if self.first_tick >= 0 else ""
        sent = f"{self.frames_out:,} out" if not self.dry_run else f"0 out (dry run: {self.not_sent:,} DRIVE(s) not sent)"
        what = "tick(s)" if n == 1 else f"robot-tick(s) of {n} robots"
        # No tick, no time: a mean of nothing is not "0.00 ms".
        timed = f"mean {mean:.2f} ms, max {self.response_ms_max:.2f} ms" if self.answered else "none timed"
        if self.dry_run:  # nothing went back: "answered" would be a claim the robot cannot confirm
            head = (f"{self.answered:,} {what} stepped, none answered (dry run) in {self.wall_s:.1f} s{rate}{ticks}; "
                    f"step {timed}; ")
        else:
            head = (f"{self.answered:,} {what} answered in {self.wall_s:.1f} s{rate}{ticks}; response {timed}; "
                    f"{self.late:,} late (> {self.deadline_ms:,g} ms), ")
        away = [r for r in self.robots if r.dropouts or not r.heard]
        dropped = ("; dropped out: " + ", ".join(
            f"robot {r.robot} ({r.dropouts}x, back {r.rejoins}x)" if r.heard else f"robot {r.robot} (never heard)"
            for r in away)) if n > 1 and away else ""
        return (f"{head}{self.incomplete:,} "
                f"incomplete, {self.repeated:,} repeated SYNC(s), {self.skipped:,} skipped, {self.restarts:,} restart(s), "
                f"{self.malformed:,} malformed frame(s), {self.link_errors:,} link error(s), {self.faults:,} fault(s); "
                f"frames {self.frames_in:,} in, {sent}{self.load_text()}{dropped}" + (
                    # Only when none of ours were answered: on a shared bus other robots stream too.
                    f"; readings for other node id(s) {', '.join(str(k) for k in sorted(self.other_nodes))} came "
                    "(is --robot-id the robot's node id?)" if self.other_nodes and not self.answered else ""))


class _Robot:
    """One robot driven by a Bridge: its node, its stats, its clock."""

    def __init__(self, bridge: "Bridge", robot_id: int) -> None:
        self.id = robot_id
        self.stats = RobotStats(robot=robot_id)
        self.id_drive = wire.can_id(wire.DRIVE, robot_id)
        self.runner = NodeRunner(robot_id, bridge.scenario.controller,
                                 lambda can_id, data: bridge._transmit(can_id, data))
        self.last_sync = -1
        self.last_heard = 0.0
        self.away = False  # dropped out; the next answer is a rejoin

    def since(self) -> str:
        """When, for a message about the link: after the last SYNC's tick, or before any SYNC came."""
        return f"after tick {self.last_sync:,}" if self.last_sync >= 0 else "before its first SYNC"


class Bridge:
    """Robots `robot_ids`' firmware (scenario `sc`'s controller) driving their bodies over `transport`.

    :param robot_ids: one node id (1..127), or several (`lcn bridge --robot-ids`), all of the scenario's swarm.
    :param store: every robot's store at boot (a Q-table blob), b"" for none.
    :param deadline_s: an answer later than this after its SYNC counts as late.
    :param dry_run: step and show, send nothing.
    :param on_tick: called with a `TickView` for every SYNC of every robot.
    :param radio: the bodies have a radio and carry the messages (hal.ports.remote: MSG_TX before
        DRIVE to it, MSG_FROM + MSG_RX before SYNC from it); without, `has_radio` is false and a
        talking controller refuses at boot rather than talk to nobody.
    """

    def __init__(self, transport: FrameTransport, sc: Scenario, robot_ids: int | list[int], store: bytes = b"", *,
                 deadline_s: float = 0.1, dry_run: bool = False,
                 on_tick: Callable[[TickView], None] | None = None, radio: bool = False) -> None:
        ids = sorted({robot_ids} if isinstance(robot_ids, int) else set(robot_ids))
        if not ids:
            raise InitError("no robot id to drive")
        for k in ids:
            if not 1 <= k <= min(sc.robots, wire.NODE_MAX):
                raise InitError(f"robot id {k}: the scenario has {sc.robots} robot(s), ids 1..{sc.robots}")
        self.transport = transport
        self.scenario = sc
        self.robot_ids = ids
        self.robot_id = ids[0]
        self.deadline_s = float(deadline_s)
        self.dry_run = dry_run
        self.on_tick = on_tick
        self.stats = BridgeStats(dry_run=dry_run, deadline_ms=self.deadline_s * 1000.0,
                                 host=getattr(transport, "host", "can"))
        self.line = LineCount(can_bits=self.stats.host != "serial")
        self._fail_since: float | None = None
        self._drives = {wire.can_id(wire.DRIVE, k) for k in ids}
        self.robots = [_Robot(self, k) for k in ids]
        self.stats.robots = [r.stats for r in self.robots]
        self._by_node = {r.id: r for r in self.robots}
        self._stray_bad = [0] * len(wire.ERROR_NAMES)  # malformed frames of no robot here, by -code
        self._v = [0] * 8
        for r in self.robots:
            r.runner.hal.has_radio = bool(radio)
            configure_node(r.runner, sc, store)

    @property
    def runner(self) -> NodeRunner:
        """The first robot's node (the only one of a one-robot bridge)."""
        return self.robots[0].runner

    @property
    def faults(self) -> list[str]:
        return [f for r in self.robots for f in r.runner.faults]

    def _who(self) -> str:
        return f"robot {self.robot_id}" if len(self.robots) == 1 else f"robots {id_list(self.robot_ids)}"

    def _since(self) -> str:
        return self.robots[0].since() if len(self.robots) == 1 else \
            f"after tick {self.stats.last_tick:,}" if self.stats.last_tick >= 0 else "before their first SYNC"

    def _transmit(self, can_id: int, data: bytes) -> None:
        st = self.stats
        if self.dry_run:
            st.not_sent += can_id in self._drives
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
        self.line.add(OUT, can_id, data)

    def _view(self, robot: _Robot, outcome: str, response_ms: float = 0.0) -> TickView:
        hal = robot.runner.hal
        n = min(hal.nb_count, len(hal.nb))
        view = TickView(hal.sync_tick, outcome, tuple(hal.floor_v), hal.obstacle_v, tuple(hal.pose_v),
                        hal.cluster_size_v, hal.coverage_v, tuple(hal.nb[:n]), response_ms=response_ms, robot=robot.id)
        if outcome == "stepped":
            view.v, view.w, view.led = hal.cmd_v, hal.cmd_w, hal.cmd_led
            view.state = 255 if robot.runner.node.faulted else getattr(robot.runner.controller, "state", 0)
        elif outcome == "incomplete":
            s = hal.sync_tick & 255
            have = zip(("FLOOR", "POSE", "TRACK", "NEIGHBORS"), hal.seq)  # hal.tracklink's order
            view.missing = ", ".join(name for name, seq in have if seq != s)
        return view

    def _sync(self, robot: _Robot, can_id: int, data: bytes, arrived: float) -> bool:
        """Hand robot `robot` a SYNC; count what came of it; True when it stepped."""
        runner = robot.runner
        node = runner.node
        steps, incomplete, repeated = node.steps, node.incomplete, node.repeated_syncs
        runner.handle(can_id, data)
        if not (node.steps > steps or node.incomplete > incomplete or node.repeated_syncs > repeated):
            return False  # a malformed SYNC (LinkHal counted it)
        st, rs = self.stats, robot.stats
        several = len(self.robots) > 1
        t = runner.hal.sync_tick
        st.syncs += 1
        rs.syncs += 1
        if robot.last_sync >= 0 and t > robot.last_sync + 1:
            gap = t - robot.last_sync - 1
            st.skipped += gap
            rs.skipped += gap
            if not robot.away:  # not already counted as silent: its ticks jumped (it was off the line)
                rs.dropouts += 1
                robot.away = True
                if several:
                    log.warning("robot %d missed tick(s) %s..%s (its watchdog stopped it)", robot.id,
                                f"{robot.last_sync + 1:,}", f"{t - 1:,}")
        elif 0 <= t < robot.last_sync:
            st.restarts += 1
            rs.restarts += 1
        robot.last_sync = t
        if node.steps > steps:
            ms = (time.monotonic() - arrived) * 1000.0
            late = ms > self.deadline_s * 1000.0
            st.answer(t, ms, late)
            rs.answer(t, ms, late)
            if robot.away:
                robot.away = False
                rs.rejoins += 1
                if several:
                    log.warning("robot %d back at tick %s", robot.id, f"{t:,}")
            view = self._view(robot, "stepped", ms)
        elif node.incomplete > incomplete:
            st.incomplete += 1
            rs.incomplete += 1
            view = self._view(robot, "incomplete")
        else:
            st.repeated += 1
            rs.repeated += 1
            view = self._view(robot, "repeated")
        if self.on_tick is not None:
            self.on_tick(view)
        return node.steps > steps

    def _heard(self, robot: _Robot, now: float) -> None:
        rs = robot.stats
        robot.last_heard = now
        rs.heard = True
        if rs.silent:  # it speaks again: its next answer is the rejoin
            rs.silent = False

    def _check_silent(self, now: float, t0: float, wait_s: float, silence_s: float) -> None:
        """Mark robots silent `silence_s` (or never heard `wait_s` into the run): they dropped out."""
        for r in self.robots:
            rs = r.stats
            if rs.silent:
                continue
            if rs.heard and now - r.last_heard >= silence_s:
                rs.silent = True
                if not r.away:
                    rs.dropouts += 1
                    r.away = True
                log.warning("robot %d silent for %gs %s (its watchdog stops it); answering the others", r.id,
                            silence_s, r.since())
            elif not rs.heard and now - t0 >= wait_s:
                rs.silent = True
                log.warning("robot %d: nothing with its node id in %gs; answering the others", r.id, wait_s)

    def _done(self, ticks: int | None) -> bool:
        """Every robot has `ticks` ticks answered or skipped, or dropped out (at least one finished)."""
        if ticks is None:
            return False
        finished = [r.stats.answered + r.stats.skipped >= ticks for r in self.robots]
        return any(finished) and all(f or r.stats.silent for f, r in zip(finished, self.robots))

    def _stray(self, can_id: int, data: bytes) -> None:
        """A frame of no robot driven here: readings name another node; a malformed one is counted."""
        m = wire.classify(can_id, data, len(data)) if can_id <= 0x7FF else wire.ERR_UNKNOWN
        if m == wire.M_SYNC and can_id & 0x7F == 0:  # the broadcast, checked once rather than by every robot
            m = min(0, wire.decode(m, data, len(data), self._v))
        if m < 0:
            self._stray_bad[-m] += 1
        elif can_id & 0x780 in _READINGS or can_id & 0x780 == wire.SYNC:
            self.stats.other_nodes.add(can_id & 0x7F)

    def _count_malformed(self) -> None:
        st = self.stats
        per = [0] * len(wire.ERROR_NAMES)
        total = 0
        for r in self.robots:
            hal = r.runner.hal
            r.stats.malformed = hal.bad_frames
            r.stats.faults = len(r.runner.faults)
            total += hal.bad_frames
            for k, c in enumerate(hal.bad_by_error):
                per[k] += c
        for k, c in enumerate(self._stray_bad):
            per[k] += c
            total += c
        st.per_error = {wire.ERROR_NAMES[k]: c for k, c in enumerate(per) if c}
        decoder = getattr(self.transport, "decoder", None)  # a serial line's framing (hal.framing)
        extra = decoder.refused() if decoder is not None else 0
        if extra:
            st.per_error["refused by the serial framing"] = extra
        st.malformed = total + extra
        st.faults = sum(r.stats.faults for r in self.robots)
        if st.first_tick >= 0:
            st.load = self.line.per_tick(st.last_tick - st.first_tick + 1)

    def run(self, ticks: int | None = None, wait_s: float = 10.0, silence_s: float = 2.0) -> BridgeStats:
        """Answer the robots until each has `ticks` ticks (or dropped out), silence or a cut line; return the stats."""
        st = self.stats
        recv = self.transport.recv
        flush = None if self.dry_run else getattr(self.transport, "flush", None)  # a serial line buffers writes
        by_node = self._by_node
        robots = self.robots
        several = len(robots) > 1
        count = self.line.add
        t0 = time.monotonic()
        last = t0
        next_check = t0
        heard = False
        try:
            while True:
                now = time.monotonic()
                limit = silence_s if heard else wait_s
                if now - last >= limit:
                    st.end = "silent"
                    where = self.transport.name
                    st.message = (f"{self._who()} silent: no frame for {silence_s:g} s {self._since()} on "
                                  f"{where}; stopped (its watchdog stops its motors)" if heard else
                                  f"{self._who()} silent: nothing received in {wait_s:g} s on {where}: is it "
                                  "powered, streaming, with the same id, baud rate or bus?")
                    break
                if self._fail_since is not None and now - self._fail_since >= _CUT_AFTER_S:
                    st.end = "cut"
                    st.message = (f"{self._who()}: every send failed for {_CUT_AFTER_S:g} s on "
                                  f"{self.transport.name}: the line is cut")
                    break
                if several and now >= next_check:  # a robot fell silent (and so may leave --ticks met)
                    next_check = now + _CHECK_S
                    self._check_silent(now, t0, wait_s, silence_s)
                    if self._done(ticks):
                        st.end = "ticks"
                        break
                try:
                    frame = recv(min(_POLL_S, limit - (now - last)))
                except LinkError as exc:
                    st.end = "cut"
                    st.message = f"{self._who()}: link lost {self._since()}: {exc}"
                    break
                if frame is None:
                    continue
                arrived = time.monotonic()
                last = arrived
                heard = True
                st.frames_in += 1
                can_id, data = frame
                count(IN, can_id, data)
                node = can_id & 0x7F if can_id <= 0x7FF else -1
                robot = by_node.get(node)
                if robot is not None:
                    self._heard(robot, arrived)
                if can_id & 0x780 == wire.SYNC and can_id <= 0x7FF and (robot is not None or node == 0):
                    if node == 0 and several and wire.decode(wire.M_SYNC, data, len(data), self._v) < 0:
                        self._stray(can_id, data)  # a malformed broadcast: one frame, counted once
                        continue
                    stepped = False
                    for r in (robots if node == 0 else (robot,)):
                        stepped = self._sync(r, can_id, data, arrived) or stepped
                    if stepped and flush is not None:
                        try:
                            flush()  # the answers go out now, not when the transport next waits
                        except LinkError as exc:
                            st.end = "cut"
                            st.message = f"{self._who()}: link lost at tick {st.last_tick}: {exc}"
                            break
                    if self._done(ticks):
                        st.end = "ticks"
                        break
                elif robot is not None:
                    robot.runner.handle(can_id, data)
                elif node == 0 and can_id & 0x780 == wire.NMT:
                    for r in robots:
                        r.runner.handle(can_id, data)
                else:
                    self._stray(can_id, data)
        finally:
            st.wall_s = time.monotonic() - t0
            self._count_malformed()
        return st
