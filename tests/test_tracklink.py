"""hal.tracklink.TrackLink, the tracker's readings (all a UART board's main.py loads), and its split
from hal.link.LinkHal (which extends it) and of hal.wire_rx from hal.wire (which re-exports it)."""

from __future__ import annotations

from array import array

from hal import wire, wire_rx
from hal.link import EV_NMT, LinkHal
from hal.tracklink import EV_BAD, EV_NONE, EV_SYNC, TrackLink

NODE = 5


def frame(msg: int, values: list[int], node: int = NODE) -> tuple[int, bytearray, int]:
    buf = bytearray(8)
    n = wire.encode(msg, values, buf)
    assert n > 0
    node = 0 if msg in (wire.M_SYNC, wire.M_NMT) else node
    return wire.base_of(msg) + node, buf, n


def tick_frames(t: int, node: int = NODE) -> list[tuple[int, bytearray, int]]:
    s = t & 255
    return [frame(wire.M_FLOOR, [s, 100, 200, 300, 2], node), frame(wire.M_POSE, [s, 450, 500, 1234], node),
            frame(wire.M_TRACK, [s, 3, 700], node), frame(wire.M_NEIGHBORS, [s, 3, 0, 40, 55], node),
            frame(wire.M_NEIGHBORS, [s, 3, 2, 90, 0], node), frame(wire.M_SYNC, [t])]


def test_track_link_serves_a_ticks_readings_and_says_when_they_are_complete():
    link = TrackLink(NODE, neighbor_capacity=4)
    *readings, sync = tick_frames(7)
    for f in readings:
        assert link.feed(*f) == EV_NONE
    assert link.feed(*sync) == EV_SYNC
    assert (*link.seq, link.sync_tick) == (7, 7, 7, 7, 7)  # FLOOR, POSE, TRACK, NEIGHBORS
    buf = array("H", [0] * 3)
    assert link.floor(buf) == 3 and list(buf) == [100, 200, 300] and link.obstacle() == 2
    assert link.pose(buf) == 3 and list(buf) == [450, 500, 1234]
    assert (link.cluster_size(), link.cluster_coverage()) == (3, 700)
    nb = array("H", [0] * 8)
    assert link.neighbors(nb) == 3 and list(nb[:3]) == [40, 55, 90]
    assert link.bad_frames == 0


def test_track_link_ignores_what_is_not_its_readings_and_counts_a_malformed_one():
    link = TrackLink(NODE)
    for f in tick_frames(9, node=NODE + 1):  # another robot's readings
        link.feed(*f)
    assert link.seq[0] == link.seq[3] == -1 and link.cluster_size() == 1
    assert link.feed(*frame(wire.M_NMT, [wire.NMT_STOP, NODE])) == EV_NONE  # a bus node's command
    assert link.feed(*frame(wire.M_MSG_FROM, [3, 40])) == EV_NONE  # the radio: LinkHal's
    can_id, data, n = frame(wire.M_FLOOR, [1, 100, 200, 300, 0])
    assert link.feed(can_id, data, n - 1) == EV_BAD and link.bad_by_error[-wire.ERR_LENGTH] == 1
    assert link.last_error_id == can_id and link.bad_frames == 1


def test_link_hal_is_a_track_link_that_also_takes_the_bus_nodes_frames():
    hal = LinkHal(NODE)
    assert isinstance(hal, TrackLink)
    *readings, sync = tick_frames(11)
    for f in readings:
        hal.feed(*f)
    assert hal.complete() == 0  # no SYNC yet: the tick is not known
    hal.feed(*sync)
    assert hal.complete() == 1 and hal.cluster_size() == 3
    assert hal.feed(*frame(wire.M_NMT, [wire.NMT_STOP, NODE])) == EV_NMT and hal.nmt_command == wire.NMT_STOP


def test_wire_re_exports_its_receiving_half():
    for name in ("classify", "decode", "length_fits", "min_length", "neighbor_frames", "_MSG"):
        assert getattr(wire, name) is getattr(wire_rx, name)
    assert (wire.M_TRACK_DELIVER, wire.MESSAGE_COUNT, wire.ERR_UNKNOWN) == (16, 17, -4)
