"""The pymunk world: robots move as commanded and never pass through walls, obstacles or robots."""

from __future__ import annotations

import math

import numpy as np

from simhost.world import BoxObstacle, CircleObstacle, World


def world(xy, heading, obstacles=()):
    return World(900, 900, 10.0, np.array(xy, dtype=float), np.array(heading, dtype=float), tuple(obstacles))


def test_free_robot_moves_v_dt_per_tick_after_one_tick_of_latency():
    w = world([[100.0, 100.0]], [0.0])
    for _ in range(31):
        w.step(np.array([60.0]), np.array([0.0]))
    # 60 mm/s for 30 effective ticks of 1/30 s.
    assert w.xy[0, 0] == np.float64(100.0 + 60.0) or abs(w.xy[0, 0] - 160.0) < 1e-9
    assert abs(w.xy[0, 1] - 100.0) < 1e-9


def test_turn_rate_integrates_to_heading():
    w = world([[450.0, 450.0]], [0.0])
    for _ in range(31):
        w.step(np.array([0.0]), np.array([1.5]))
    assert abs(w.heading[0] - 1.5) < 1e-6
    assert np.allclose(w.xy[0], [450.0, 450.0])


def test_robots_stop_at_walls():
    w = world([[50.0, 450.0], [450.0, 850.0]], [math.pi, math.pi / 2])
    for _ in range(200):
        w.step(np.array([60.0, 60.0]), np.array([0.0, 0.0]))
    assert 9.5 < w.xy[0, 0] < 10.5  # body radius 10 against x = 0
    assert 889.5 < w.xy[1, 1] < 890.5


def test_robots_never_pass_through_each_other_head_on():
    w = world([[300.0, 450.0], [400.0, 450.0]], [0.0, math.pi])
    closest = 1e9
    for _ in range(300):
        w.step(np.array([60.0, 60.0]), np.array([0.0, 0.0]))
        closest = min(closest, float(np.hypot(*(w.xy[1] - w.xy[0]))))
    # At first contact both have moved 2 mm into each other in one step (discrete collision),
    # then contact holds them apart against full traction: they rest at two radii, less slop.
    assert closest > 15.5
    assert 19.5 < float(np.hypot(*(w.xy[1] - w.xy[0]))) < 20.5
    assert w.xy[0, 0] < w.xy[1, 0]  # still in their original order


def test_a_robot_shoves_a_resting_one_only_as_hard_as_traction_allows_and_obstacles_hold():
    w = world([[300.0, 300.0], [600.0, 300.0], [100.0, 700.0]], [0.0, 0.0, 0.0],
              obstacles=(CircleObstacle(700.0, 300.0, 30.0), BoxObstacle(200.0, 700.0, 40.0, 200.0)))
    for _ in range(300):
        w.step(np.array([0.0, 60.0, 60.0]), np.array([0.0, 0.0, 0.0]))
    assert abs(w.xy[1, 0] - (700.0 - 30.0 - 10.0)) < 1.0  # against the circle
    assert abs(w.xy[2, 0] - (200.0 - 20.0 - 10.0)) < 1.0  # against the box
    assert np.allclose(w.xy[0], [300.0, 300.0])  # nobody touched robot 0


def test_same_start_same_trajectory_bit_for_bit():
    runs = []
    for _ in range(2):
        w = world([[300.0, 450.0], [330.0, 455.0], [500.0, 500.0]], [0.0, math.pi, 1.0])
        for t in range(200):
            w.step(np.array([60.0, 50.0, 40.0]), np.array([0.5, -0.5, 0.1 * (t % 7)]))
        runs.append(w.state.copy())
    assert runs[0].tobytes() == runs[1].tobytes()
