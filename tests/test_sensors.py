"""Sensors A-F and the tracker, read through SimHal for robots placed at known points."""

from __future__ import annotations

import math
from array import array

import numpy as np
import pytest

from hal.contract import OBSTACLE_LEFT, OBSTACLE_RIGHT
from simhost.field import Field
from simhost.metrics import lens_area
from simhost.sensors import SensorModel
from simhost.simhal import SimClock, SimHal
from simhost.world import BoxObstacle, CircleObstacle

R_C = 75.0


def ramp_x() -> Field:
    """value = x / 900 exactly (bilinear between cell centres of a 900-column ramp)."""
    return Field(((np.arange(900) + 0.5) / 900.0)[None, :], 900, 900, "bilinear")


def frame_for(xy, heading, field=None, obstacles=(), total=None):
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    heading = np.asarray(heading, dtype=np.float64)
    model = SensorModel(field or ramp_x(), 900, 900, 10.0, R_C, total or len(xy), tuple(obstacles))
    return model.frame(xy, heading)


def hals_for(frame, n):
    clock = SimClock()
    hals = []
    for k in range(n):
        h = SimHal(k, clock, [0] * n, [0] * n, [0] * n, 90, 9000, seed=0)
        h.frame = frame
        hals.append(h)
    return hals


def adc(x: float) -> int:
    return int(round(x / 900.0 * 1023))


def test_floor_sensors_read_the_field_20mm_ahead_at_0_and_plus_minus_45_degrees():
    s = 20.0 / math.sqrt(2.0)
    f = frame_for([[450.0, 450.0], [450.0, 450.0]], [0.0, math.pi / 2])
    hal0, hal1 = hals_for(f, 2)
    buf = array("H", [0, 0, 0])
    assert hal0.floor(buf) == 3
    assert list(buf) == [adc(470.0), adc(450 + s), adc(450 + s)]  # facing +x: B, C both ahead
    hal1.floor(buf)
    # Facing +y (down the screen): the robot's left (B) is +x, its right (C) is -x.
    assert list(buf) == [adc(450.0), adc(450 + s), adc(450 - s)]


def test_a_wall_trips_the_contact_bit_on_its_side():
    f = frame_for([[450.0, 12.0], [200.0, 12.0], [450.0, 450.0]], [0.0, math.pi, 0.0])
    hals = hals_for(f, 3)
    assert hals[0].obstacle() == OBSTACLE_LEFT  # facing +x, the top wall is on its left
    assert hals[1].obstacle() == OBSTACLE_RIGHT  # facing -x, it is on its right
    assert hals[2].obstacle() == 0
    f = frame_for([[11.0, 450.0]], [math.pi])  # nose into the left wall: both sensors
    assert hals_for(f, 1)[0].obstacle() == OBSTACLE_LEFT | OBSTACLE_RIGHT


@pytest.mark.parametrize("gap,want", [(4.0, OBSTACLE_LEFT), (6.0, 0)])
def test_a_robot_within_5mm_of_a_contact_point_trips_it(gap, want):
    a = -math.pi / 4
    other = (300 + (20 + gap) * math.cos(a), 300 + (20 + gap) * math.sin(a))
    f = frame_for([[300.0, 300.0], other], [0.0, 0.0])
    assert hals_for(f, 2)[0].obstacle() == want


def test_circle_and_box_obstacles_trip_contacts():
    circle = CircleObstacle(300.0, 300.0, 30.0)
    box = BoxObstacle(600.0, 600.0, 100.0, 40.0, 0.0)
    # Robot facing the circle's centre from 42 mm away: rim points 10 mm out, ~5 mm short.
    f = frame_for([[259.0, 300.0], [600.0, 572.0], [450.0, 450.0]], [0.0, math.pi / 2, 0.0],
                  obstacles=(circle, box))
    hals = hals_for(f, 3)
    assert hals[0].obstacle() == OBSTACLE_LEFT | OBSTACLE_RIGHT
    assert hals[1].obstacle() == OBSTACLE_LEFT | OBSTACLE_RIGHT  # facing the box's top face
    assert hals[2].obstacle() == 0


def test_rotated_box_distance_is_measured_in_its_own_frame():
    box = BoxObstacle(450.0, 450.0, 200.0, 20.0, 90.0)  # now 20 wide, 200 tall
    f = frame_for([[450.0 - 10 - 10 - 1, 450.0], [450.0 - 10 - 10 - 1, 300.0]], [0.0, 0.0], obstacles=(box,))
    hals = hals_for(f, 2)
    assert hals[0].obstacle() == OBSTACLE_LEFT | OBSTACLE_RIGHT
    assert hals[1].obstacle() == 0


def test_neighbors_are_whole_mm_nearest_first_within_2_r_c_and_fit_the_buffer():
    xy = [[300.0, 300.0], [300.0, 440.7], [400.9, 300.0], [300.0, 150.0], [460.0, 300.0]]
    f = frame_for(xy, [0.0] * 5)
    hals = hals_for(f, 5)
    buf = array("H", [0] * 4)
    n = hals[0].neighbors(buf)
    # 100.9 -> 100, 140.7 -> 140; 150.0 and 160 are not < 2 r_c.
    assert n == 2 and list(buf[:2]) == [100, 140]
    small = array("H", [0])
    assert hals[0].neighbors(small) == 1 and small[0] == 100
    assert hals[3].neighbors(buf) == 0


def test_tracker_cluster_size_and_coverage():
    xy = [[200.0, 200.0], [300.0, 200.0], [440.0, 200.0], [800.0, 800.0]]
    f = frame_for(xy, [0.0] * 4, total=4)
    hals = hals_for(f, 4)
    assert [h.cluster_size() for h in hals] == [3, 3, 3, 1]
    disc = math.pi * R_C**2
    union3 = 3 * disc - lens_area(100.0, R_C) - lens_area(140.0, R_C)
    want = math.floor(union3 * 1024 / (4 * disc))
    assert hals[0].cluster_coverage() == want == hals[2].cluster_coverage()
    assert hals[3].cluster_coverage() == 1024 // 4


def test_pose_is_whole_mm_and_mrad_in_range():
    f = frame_for([[123.4, 456.6], [10.0, 10.0]], [-0.5, 2 * math.pi + 0.25])
    hals = hals_for(f, 2)
    buf = array("h", [0, 0, 0])
    hals[0].pose(buf)
    assert list(buf) == [123, 457, round((2 * math.pi - 0.5) * 1000)]
    hals[1].pose(buf)
    assert buf[2] == 250


def _frame_values(f, n):
    return (f.floor, f.obstacle, f.nb_dist, f.nb_start, f.nb_count, f.cluster_size, f.pose,
            f.labels.tolist(), [a.tolist() for a in f.pairs], [f.coverage(k) for k in range(n)], f.metrics(R_C))


@pytest.mark.parametrize("r_c", [75.0, 9.0])  # 9 mm: contact reach beyond 2 r_c, a second search
def test_plain_python_and_numpy_frames_are_the_same_bit_for_bit(r_c):
    """The frame of a small swarm is built in plain Python, a large one's with numpy; both
    give every reading, pair, label, coverage and metric the same, to the last bit."""
    rng = np.random.default_rng(int(r_c))
    fields = (ramp_x(), Field.cone(900, 900), Field.quadrants(900, 900))
    obstacles = (CircleObstacle(450.0, 450.0, 60.0), BoxObstacle(200.0, 650.0, 120.0, 40.0, 25.0))
    for t in range(120):
        n = int(rng.integers(1, 40))
        xy = rng.uniform(0.0, 900.0, size=(n, 2))
        if n > 3 and t % 3 == 0:
            xy[: n // 2] = 450.0 + rng.normal(0.0, 30.0, size=(n // 2, 2))  # a clump: contacts, big clusters
        if t % 5 == 0:
            xy[0] = (rng.uniform(9.0, 16.0), rng.uniform(0.0, 900.0))  # against the left wall
        if n > 1 and t % 7 == 0:
            xy[1] = xy[0]  # coincident
        if t % 6 == 1:
            xy = np.round(xy / 40.0) * 40.0  # a lattice: equal distances, range E's ties
        state = np.zeros((n, 6))  # strided views, as the world hands them over
        state[:, 0:2] = xy
        state[:, 2] = rng.uniform(-10.0, 10.0, n)
        args = (fields[t % 3], 900, 900, 10.0, r_c, n, obstacles if t % 4 == 0 else ())
        small = SensorModel(*args, python_max=10**9).frame(state[:, 0:2], state[:, 2])
        large = SensorModel(*args, python_max=0).frame(state[:, 0:2], state[:, 2])
        assert repr(_frame_values(small, n)) == repr(_frame_values(large, n))


def test_a_swarm_standing_still_gets_the_same_frame_and_one_that_moves_a_fresh_one():
    """The plain-Python frame is reused only for the very same bits of x, y and heading, and
    a reused frame reads as one built afresh (its coverage and metrics too)."""
    rng = np.random.default_rng(5)
    state = np.zeros((8, 6))
    state[:, 0:2] = 450.0 + rng.normal(0.0, 60.0, size=(8, 2))
    state[:, 2] = rng.uniform(-3.0, 3.0, 8)
    model = SensorModel(Field.cone(900, 900), 900, 900, 10.0, R_C, 8)
    first = model.frame(state[:, 0:2], state[:, 2])
    want = repr(_frame_values(first, 8))
    again = model.frame(state[:, 0:2], state[:, 2])
    assert again is first and repr(_frame_values(again, 8)) == want
    fresh = SensorModel(Field.cone(900, 900), 900, 900, 10.0, R_C, 8).frame(state[:, 0:2], state[:, 2])
    assert repr(_frame_values(fresh, 8)) == want
    for col in (0, 1, 2):  # one ulp of one robot's x, y or heading: a new frame
        moved = state.copy()
        moved[3, col] = np.nextafter(moved[3, col], np.inf)
        other = model.frame(moved[:, 0:2], moved[:, 2])
        assert other is not first
        assert repr(_frame_values(other, 8)) == repr(_frame_values(
            SensorModel(Field.cone(900, 900), 900, 900, 10.0, R_C, 8).frame(moved[:, 0:2], moved[:, 2]), 8))
