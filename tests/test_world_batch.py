"""pymunk.batch's layout is asked for and proved at construction; both I/O paths agree; a world
that breaks a physical invariant stops the run with one line and no results."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pymunk
import pymunk.batch as pbatch
import pytest

import simhost.world as world_mod
from hal.errors import InitError
from simhost.invariants import InvariantChecker, InvariantError
from simhost.scenario import Scenario
from simhost.sim import Simulation
from simhost.world import World, batch_layout
from tools.cli import main as lcn

F = pbatch.BodyFields
ALL = F.POSITION | F.ANGLE | F.VELOCITY | F.ANGULAR_VELOCITY


def make(fast_path=True, n=5):
    rng = np.random.default_rng(3)
    xy = rng.uniform(100, 800, size=(n, 2))
    return World(900, 900, 10.0, xy, rng.uniform(0, 6, size=n), fast_path=fast_path)


def drive(w, ticks=120):
    for t in range(ticks):
        k = np.arange(w.n, dtype=float)
        w.step(40.0 + 5.0 * k, 0.2 * np.sin(k + 0.1 * t))
    return w.state.copy()


def test_layout_comes_from_pymunk_and_matches_its_own_bodies():
    offsets, stride = batch_layout(ALL)
    assert stride == 6 and sorted(offsets.values()) in ([0, 2, 3, 5], [0, 1, 3, 5])
    get_layout = getattr(pbatch, "get_body_layout", None)
    if get_layout is not None:  # pymunk 7.4+: whatever it says, we use
        lay = get_layout(ALL)
        assert offsets == {f: off for f, (off, _) in lay.fields.items()}
    else:  # 7.0-7.3: position, angle, velocity, angular velocity
        assert offsets == {F.POSITION: 0, F.ANGLE: 2, F.VELOCITY: 3, F.ANGULAR_VELOCITY: 5}


def test_pre_7_4_fallback_order_is_what_old_pymunk_packed(monkeypatch):
    monkeypatch.delattr(pbatch, "get_body_layout", raising=False)
    offsets, stride = batch_layout(ALL)
    assert offsets == {F.POSITION: 0, F.ANGLE: 2, F.VELOCITY: 3, F.ANGULAR_VELOCITY: 5} and stride == 6
    vel, stride = batch_layout(F.VELOCITY | F.ANGULAR_VELOCITY)
    assert vel == {F.VELOCITY: 0, F.ANGULAR_VELOCITY: 2} and stride == 3


@pytest.mark.parametrize("fast_path", [True, False])
def test_state_equals_the_bodies_own_properties_after_driving(fast_path):
    w = make(fast_path)
    assert w._direct == (fast_path and world_mod._lib is not None)
    drive(w)
    for k, b in enumerate(w.bodies):
        assert tuple(w.state[k]) == (b.position.x, b.position.y, b.angle, b.velocity.x, b.velocity.y,
                                     b.angular_velocity)


def test_fast_path_and_public_batch_api_give_the_same_trajectory_bit_for_bit():
    if world_mod._lib is None:
        pytest.skip("this pymunk has no direct batch iterators: only the public path exists")
    assert drive(make(True)).tobytes() == drive(make(False)).tobytes()


def test_advance_all_gives_each_world_the_records_its_own_advance_gives():
    """advance_all (one loop over the fast path's pymunk calls) against advance(refresh=False)
    world by world: the same robot records, bit for bit, over the first (Space.step) tick and
    after, and a world on the public path in the same list."""
    mine, theirs = [make(True), make(True), make(False)], [make(True), make(True), make(False)]
    for t in range(40):
        for group in (mine, theirs):
            for k, w in enumerate(group):
                w._vel_cx[...] = 30.0 + k + 0.5 * t
                w._vel_cw[...] = 0.1 * math.sin(t + k)
        got = [r.copy() for r in world_mod.advance_all(mine)]
        want = [w.advance(refresh=False).copy() for w in theirs]
        assert [g.tobytes() for g in got] == [w.tobytes() for w in want], t
    if world_mod._lib is not None:
        assert mine[0]._io is not None and mine[2]._io is None  # the loop took the fast path


def _swap_position_and_angle(real):
    def fake(fields):
        offsets, stride = real(fields)
        if F.POSITION in offsets and F.ANGLE in offsets:  # what assuming the other release's order does
            lo = min(offsets[F.POSITION], offsets[F.ANGLE])
            offsets[F.POSITION], offsets[F.ANGLE] = (lo + 1, lo) if offsets[F.POSITION] == lo else (lo, lo + 2)
        return offsets, stride
    return fake


@pytest.mark.parametrize("fast_path", [True, False])
def test_a_wrong_read_layout_is_one_line_init_error_naming_pymunk(monkeypatch, fast_path):
    monkeypatch.setattr(world_mod, "batch_layout", _swap_position_and_angle(world_mod.batch_layout))
    with pytest.raises(InitError) as err:
        make(fast_path)
    msg = str(err.value)
    assert "\n" not in msg
    assert f"pymunk {pymunk.version}" in msg and "batch read" in msg and "position" in msg or "angle" in msg
    assert "install the pymunk in the lock" in msg


def test_a_wrong_write_layout_is_caught_by_the_probe_write(monkeypatch):
    real = world_mod.batch_layout

    def fake(fields):
        offsets, stride = real(fields)
        if F.ANGLE not in offsets:  # the velocity write: turn rate first, then vx, vy
            offsets = {F.ANGULAR_VELOCITY: 0, F.VELOCITY: 1}
        return offsets, stride

    monkeypatch.setattr(world_mod, "batch_layout", fake)
    with pytest.raises(InitError, match=r"batch write .*\(velocity\.x of body 0: batch 0\.015625, body 1000\.0\)"):
        make()


def test_the_probe_leaves_every_body_at_rest_as_built():
    w = make()
    assert not np.any(w.state[:, 3:6])
    for b in w.bodies + w.controls:
        assert tuple(b.velocity) == (0.0, 0.0) and b.angular_velocity == 0.0


# -- invariants ------------------------------------------------------------------------------

def checker():
    return InvariantChecker(900.0, 900.0, 10.0, 90.0, 9.0)


def good_state():
    return np.array([[100.0, 200.0, 1.0, 30.0, 40.0, 2.0], [890.0, 10.0, 0.0, 0.0, 0.0, 0.0]])


def test_a_good_state_passes_and_edges_within_tolerance_pass():
    s = good_state()
    checker().check(s, 10)
    s[1, 0] = 892.4  # 2.4 mm past the radius line: within a quarter radius
    checker().check(s, 10)


@pytest.mark.parametrize("j, value, words", [
    (0, 2865.0, "outside the 900 x 900 mm arena"),
    (1, -4.0, "outside the 900 x 900 mm arena"),
    (0, math.nan, "x is nan"),
    (5, math.inf, "turn rate is inf"),
    (3, 200.0, "speed 204 mm/s exceeds 180 mm/s"),
    (5, -30.0, "turn rate 30 rad/s exceeds 18 rad/s"),
])
def test_each_violation_is_one_line_with_tick_robot_value_and_cause(j, value, words):
    s = good_state()
    s[0, j] = value
    with pytest.raises(InvariantError) as err:
        checker().check(s, 470)
    msg = str(err.value)
    assert "\n" not in msg and "tick 470, robot 0" in msg and words in msg and "likely cause" in msg


def test_a_run_whose_physics_breaks_stops_with_exit_3_and_writes_nothing(tmp_path, monkeypatch, capsys):
    real_step = World.step

    def leaky_step(self, v, w):  # robot 2 tunnels out through the east wall at tick 40
        real_step(self, v, w)
        if self.space.current_time_step and len(self.bodies) > 2 and getattr(self, "_t", 0) >= 40:
            self.state[2, 0] = 950.0
        self._t = getattr(self, "_t", 0) + 1

    monkeypatch.setattr(World, "step", leaky_step)
    out = tmp_path / "run"
    rc = lcn(["run", "--ticks", "200", "--no-png", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3
    assert len(err) == 1 and err[0].startswith("lcn run: error: physics invariant broken at tick ")
    assert "robot 2" in err[0] and "950" in err[0]
    assert not (out / "summary.json").exists() and not (out / "metrics.csv").exists()


def test_the_default_scenario_keeps_every_invariant():
    sim = Simulation(replace(Scenario(), ticks=600))
    result = sim.run(record_every=1)  # every tick checked
    assert len(result.tick) == 601
    assert json.dumps(result.summary()["final"])  # a real summary came out


def test_the_write_covers_every_body_the_batch_visits_and_walls_stay_still():
    w = make()
    ids = pbatch.Buffer()
    pbatch.get_space_bodies(w.space, F.BODY_ID, ids)
    assert w._vel.shape[0] == len(memoryview(ids.int_buf()).cast("P"))  # robots, controls and the static body
    drive(w, 30)
    assert tuple(w.space.static_body.velocity) == (0.0, 0.0) and w.space.static_body.angular_velocity == 0.0
