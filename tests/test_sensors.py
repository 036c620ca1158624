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
