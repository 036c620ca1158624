"""The hard-coded controllers' rules, branch by branch, driven by a scripted HAL."""

from __future__ import annotations

import pytest

from firmware import CONTROLLERS
from firmware.backoff import Backoff
from firmware.geometry import GOOD_FRAC, exp_q10, lens_frac
from firmware.hrsf_hardcoded import BACKOFF_COIN, HrsfHardcoded
from firmware.lrsf_hardcoded import LrsfHardcoded
from firmware.orbit import orbit_turn
from hal.contract import OBSTACLE_LEFT, OBSTACLE_RIGHT, Hal
from hal.errors import CapabilityError
from hal.palette import LED_BLUE, LED_CYAN, LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW
from tests.scripted import ScriptedHal, scripted_params as params

W_MAX = 9000
GENTLE = 2700




def test_registry_names_and_construction():
    assert set(CONTROLLERS) >= {"lrsf-hardcoded", "hrsf-hardcoded"}
    for name, cls in CONTROLLERS.items():
        assert cls.NAME == name
        assert cls.FIELD in ("cone", "quadrants")
        ctrl = cls(ScriptedHal(), params())
        ctrl.step()
        assert 0 <= ctrl.state < len(cls.STATE_NAMES)
        assert ctrl.nbytes() > 0


def test_controllers_refuse_a_hal_without_tracker_at_boot():
    class Bare(ScriptedHal):
        has_tracker = False

    class NoPose(ScriptedHal):
        has_pose = False

    with pytest.raises(CapabilityError, match="tracker"):
        HrsfHardcoded(Bare(), params())
    with pytest.raises(CapabilityError, match="pose"):
        LrsfHardcoded(NoPose(), params())
    with pytest.raises(CapabilityError):
        Hal().cluster_size()


# -- orbit rules ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "a,b,c,tau,contact,reversing,want",
    [
        (500, 400, 600, 450, OBSTACLE_LEFT, 0, W_MAX),  # left contact: hard right, whatever else
        (500, 400, 600, 450, OBSTACLE_RIGHT, 0, -GENTLE),  # right contact is not a rule
        (500, 400, 600, 600, 0, 0, GENTLE),  # C >= A >= B, A < tau: too far out, gently right
        (500, 400, 600, 450, 0, 0, -GENTLE),  # A >= tau: gently left
        (500, 400, 600, 600, 0, 1, -GENTLE),  # reversing mirrors the contour turn
        (500, 400, 600, 450, 0, 1, GENTLE),
        (700, 400, 600, 450, 0, 0, -W_MAX),  # A highest: facing the peak, hard left
        (700, 400, 600, 450, 0, 1, -W_MAX),  # orientation turns are not mirrored
        (500, 600, 400, 450, 0, 0, W_MAX),  # B highest: facing the wrong way, hard right
    ],
)
def test_orbit_rules(a, b, c, tau, contact, reversing, want):
    assert orbit_turn(a, b, c, tau, contact, W_MAX, GENTLE, reversing) == want


# -- Eq. 1 back-off ------------------------------------------------------------------------


def test_backoff_speed_is_eq1_with_u_drawn_once():
    hal = ScriptedHal()
    hal.rand_values = [40000, 1, 1]
    b = Backoff(hal, params())
    f = lens_frac(100, 75)
    u = 40000 >> 6
    want = -(((exp_q10(f) + u) * 15) >> 10)
    assert b.speed(f) == want
    hal.tick = 3
    assert b.speed(f) == want  # same U within one back-off
    assert len(hal.rand_values) == 2
    b.stop()
    hal.tick = 50
    assert b.speed(f) == -(((exp_q10(f) + (1 >> 6)) * 15) >> 10)  # a new back-off, a new U


def test_backoff_flips_direction_when_overlap_grew_over_the_window():
    hal = ScriptedHal()
    b = Backoff(hal, params(backoff_window_ticks=10))
    f0 = lens_frac(120, 75)
    assert b.speed(f0) < 0
    hal.tick = 9
    assert b.speed(lens_frac(110, 75)) < 0  # inside the window: no judgement yet
    hal.tick = 10
    assert b.speed(lens_frac(110, 75)) > 0  # grew over the window: flip
    hal.tick = 20
    assert b.speed(lens_frac(115, 75)) > 0  # shrank: keep going
    hal.tick = 30
    assert b.speed(lens_frac(115, 75)) > 0  # unchanged, free: keep going
    hal.obstacle_bits = OBSTACLE_LEFT
    hal.tick = 40
    assert b.speed(lens_frac(115, 75)) < 0  # unchanged and touching something: pinned, flip


def test_backoff_stays_under_v_max():
    hal = ScriptedHal()
    hal.rand_default = 65535
    p = params()
    b = Backoff(hal, p)
    assert -p.v_max_mm_s < b.speed(16384) < 0


# -- HRSF hard-coded -----------------------------------------------------------------------


def hrsf(**kw) -> tuple[HrsfHardcoded, ScriptedHal]:
    hal = ScriptedHal()
    return HrsfHardcoded(hal, params(**kw)), hal


def test_hrsf_orbits_at_eq3_speed_in_red():
    ctrl, hal = hrsf()
    hal.floor_values = [450, 400, 500]  # C >= A >= B
    for n, v in ((1, 52), (4, 30), (7, 7)):
        hal.cluster = n
        ctrl.step()
        assert hal.last_drive[0] == v == 60 * (8 - n) // 8
        assert hal.last_led == LED_RED
        assert ctrl.state == 0


def test_hrsf_tau_follows_the_lowest_reading_down_to_its_floor():
    ctrl, hal = hrsf(tau_floor=400)
    for a in (800, 700, 650, 700):
        hal.floor_values = [a, a - 50, a + 50]
        ctrl.step()
    assert ctrl.contour.tau == 650
    # Descending: A >= tau, so the contour rule turns gently left (outwards).
    assert hal.last_drive[1] == -GENTLE
    hal.floor_values = [350, 300, 400]
    ctrl.step()
    assert ctrl.contour.tau == 400  # floored: the orbit keeps r_c from the walls
    assert hal.last_drive[1] == GENTLE  # A < tau: gently right (inwards)


def test_hrsf_backs_off_along_the_orbit_in_green():
    ctrl, hal = hrsf()
    hal.floor_values = [350, 300, 400]  # C >= A >= B, A < tau_floor 400
    hal.neighbor_dists = [100, 140]
    hal.cluster = 3
    ctrl.step()
    v, w = hal.last_drive
    f = lens_frac(100, 75)
    assert f > GOOD_FRAC
    assert v == -(((exp_q10(f) + (32768 >> 6)) * 15) >> 10)
    assert w == -GENTLE  # forward it would be +GENTLE: mirrored while reversing
    assert hal.last_led == LED_GREEN
    assert ctrl.state == 1


def test_hrsf_stops_in_yellow_when_whole_and_good():
    ctrl, hal = hrsf()
    hal.neighbor_dists = [145, 148]  # both <= 2%
    hal.cluster = 8
    ctrl.step()
    assert hal.last_drive == (0, 0)
    assert hal.last_led == LED_YELLOW
    assert ctrl.state == 2
    hal.neighbor_dists = [120]  # an overlap appears: back off, even though whole
    ctrl.step()
    assert hal.last_drive[0] < 0 and ctrl.state == 1


# -- LRSF hard-coded -----------------------------------------------------------------------

Q_READING = {1: 128, 2: 384, 3: 639, 4: 895}  # the quadrant field's ADC readings


def test_hrsf_no_detour_before_the_orbit_or_out_by_a_wall():
    ctrl, hal = hrsf()
    hal.floor_values = [450, 400, 500]  # still descending: lowest 450 > tau_floor 400
    hal.obstacle_bits = OBSTACLE_RIGHT
    ctrl.step()
    assert ctrl.state == 0 and ctrl.detours == 0
    hal.floor_values = [380, 300, 400]  # on the orbit's floor, but 20 below it: a wall's reading
    ctrl.step()
    assert ctrl.state == 0 and ctrl.detours == 0
    hal.floor_values = [390, 300, 400]
    hal.neighbor_dists = [100]  # a contact while overlapping: a robot, the back-off runs
    ctrl.step()
    assert ctrl.state == 1 and ctrl.detours == 0


def detouring(bits=OBSTACLE_LEFT) -> tuple[HrsfHardcoded, ScriptedHal]:
    """An HRSF robot on its orbit (tau = tau_floor = 400) whose contact has just started a detour."""
    ctrl, hal = hrsf()
    hal.floor_values = [400, 300, 450]  # on my orbit, C >= A >= B
    hal.cluster = 2
    ctrl.step()
    assert ctrl.state == 0
    hal.obstacle_bits = bits  # no overlap: an obstacle
    ctrl.step()
    return ctrl, hal


@pytest.mark.parametrize("bits,away", [(OBSTACLE_LEFT, W_MAX), (OBSTACLE_RIGHT, -W_MAX),
                                       (OBSTACLE_LEFT | OBSTACLE_RIGHT, W_MAX)])
def test_hrsf_detours_round_an_obstacle_then_resumes_the_orbit(bits, away):
    ctrl, hal = detouring(bits)
    assert ctrl.state == 3 and ctrl.detours == 1 and hal.last_drive == (45, away) and hal.last_led == LED_RED
    hal.obstacle_bits = 0
    hal.floor_values = [500, 300, 550]  # going round it on the light's side: A above tau
    for _ in range(29):  # clear: the orbit rules steer back towards my contour (and the obstacle)
        ctrl.step()
        assert ctrl.state == 3 and hal.last_drive == (45, -GENTLE)
    hal.obstacle_bits = OBSTACLE_RIGHT if bits == OBSTACLE_LEFT else OBSTACLE_LEFT
    ctrl.step()  # another contact: hard away from it, same detour, quiet ticks start again
    assert ctrl.detours == 1 and hal.last_drive[1] == (-W_MAX if bits == OBSTACLE_LEFT else W_MAX)
    hal.obstacle_bits = 0
    for _ in range(29):
        ctrl.step()
        assert ctrl.state == 3
    ctrl.step()  # the 30th quiet tick on or inside the band: the detour is over
    assert ctrl.side == 0 and hal.last_drive == (45, -GENTLE)
    ctrl.step()
    assert ctrl.state == 0 and ctrl.detours == 1


def test_hrsf_detour_goes_on_while_outside_the_band_where_a_contact_starts_one():
    ctrl, hal = detouring(OBSTACLE_RIGHT)
    hal.obstacle_bits = 0
    hal.floor_values = [380, 300, 400]  # round it on the outside: 20 below tau, out of the band
    for _ in range(100):
        ctrl.step()
        assert ctrl.state == 3 and hal.last_drive == (45, GENTLE)  # the orbit rules: back in
    hal.floor_values = [390, 300, 400]  # back within DETOUR_ENTER of tau, long quiet: over
    ctrl.step()
    assert ctrl.side == 0


def test_hrsf_detour_squeezed_by_a_wall_goes_round_inside():
    ctrl, hal = detouring(OBSTACLE_RIGHT)
    assert hal.last_drive[1] == -W_MAX  # outside, away from the obstacle on my right
    hal.floor_values = [350, 300, 400]  # more than DETOUR_WALL (48) below tau: near the wall
    ctrl.step()
    assert ctrl.side == 2  # from now on every contact turns right, towards the light
    hal.floor_values = [390, 300, 400]
    ctrl.step()
    assert hal.last_drive[1] == W_MAX  # the same right contact, now turned away from the wall


def test_hrsf_detour_gives_up_after_its_longest():
    ctrl, hal = detouring()
    hal.obstacle_bits = 0
    hal.floor_values = [300, 250, 350]  # never back in the band
    for _ in range(2998):  # DETOUR_MAX = 3000 ticks, the first one when it started
        ctrl.step()
    assert ctrl.side != 0
    ctrl.step()
    assert ctrl.side == 0 and ctrl.detours == 1


def test_hrsf_facing_the_light_turns_left_the_short_way_once_it_met_an_obstacle():
    ctrl, hal = hrsf()
    hal.floor_values = [480, 500, 470]  # B highest, A >= C: the light ahead, a little to my left
    ctrl.step()
    assert hal.last_drive[1] == W_MAX  # the paper's orbit rules, bit for bit, before any obstacle
    ctrl, hal = detouring()
    hal.obstacle_bits = 0
    hal.floor_values = [480, 500, 470]
    ctrl.step()
    assert hal.last_drive[1] == -W_MAX  # rule 6a: left, towards the orbit's heading
    hal.floor_values = [470, 500, 480]  # C above A: the light behind my left, the orbit rules' right turn
    ctrl.step()
    assert hal.last_drive[1] == W_MAX


def test_hrsf_backoff_off_the_contour_holds_still_once_it_met_an_obstacle():
    ctrl, hal = hrsf()
    hal.floor_values = [340, 300, 400]  # 60 below tau_floor 400
    hal.neighbor_dists = [100]
    ctrl.step()
    assert ctrl.state == 1 and hal.last_drive[0] < 0  # the paper's back-off before any obstacle
    ctrl, hal = detouring()
    hal.rand_default = 0  # rule 6c's coin: every spell moves
    hal.obstacle_bits = 0
    hal.neighbor_dists = [100]
    hal.floor_values = [340, 300, 400]
    ctrl.step()
    assert ctrl.state == 1 and hal.last_drive[0] == 0 and hal.last_led == LED_GREEN  # rule 6b
    hal.floor_values = [420, 300, 450]  # on my contour: the back-off reverses as before
    ctrl.step()
    assert hal.last_drive[0] < 0
    hal.floor_values = [340, 300, 400]
    hal.tick = 199  # still within the first BACKOFF_HOLD (200) ticks of this back-off
    ctrl.step()
    assert hal.last_drive[0] == 0
    hal.tick = 200  # then it reverses: two robots both off their contour must not wait for good
    ctrl.step()
    assert hal.last_drive[0] != 0 and ctrl.state == 1


def test_hrsf_backoff_holds_still_in_a_random_half_of_its_spells_once_it_met_an_obstacle():
    ctrl, hal = hrsf()
    hal.floor_values = [420, 300, 450]  # on my contour: rule 6b does not hold
    hal.neighbor_dists = [100]
    hal.tick = 1000
    hal.rand_values = [0, 65535]
    ctrl.step()
    assert ctrl.state == 1 and hal.last_drive[0] < 0 and hal.rand_values == [65535]  # no coin before
    ctrl, hal = detouring()
    hal.obstacle_bits = 0
    hal.neighbor_dists = [100]
    hal.floor_values = [420, 300, 450]
    hal.tick = 1000
    hal.rand_values = [0, 65535]  # U, then the coin: this spell holds still
    ctrl.step()
    assert ctrl.state == 1 and hal.last_drive[0] == 0 and hal.last_led == LED_GREEN and not hal.rand_values
    hal.tick = 1000 + BACKOFF_COIN - 1  # the same spell: no new coin
    hal.rand_values = [0]
    ctrl.step()
    assert hal.last_drive[0] == 0 and hal.rand_values == [0]
    hal.tick = 1000 + BACKOFF_COIN  # the next spell's coin says move: the paper's back-off
    ctrl.step()
    assert hal.last_drive[0] < 0 and not hal.rand_values


def lrsf(**kw) -> tuple[LrsfHardcoded, ScriptedHal]:
    hal = ScriptedHal()
    return LrsfHardcoded(hal, params(**kw)), hal


@pytest.mark.parametrize("q,dest,led,xs,ys", [
    (4, 3, LED_PURPLE, (450, 900), (450, 900)),
    (3, 2, LED_GREEN, (450, 900), (0, 450)),
    (2, 1, LED_RED, (0, 450), (0, 450)),
    (1, 1, LED_RED, (0, 450), (0, 450)),
])
def test_lrsf_heads_for_a_random_spot_in_the_next_lower_quadrant(q, dest, led, xs, ys):
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[q]] * 3
    hal.rand_values = [0, 65535]
    ctrl.step()
    assert ctrl.nav.dest == dest
    assert hal.last_led == led
    assert xs[0] + 37 <= ctrl.nav.tx <= xs[1] - 37 and ys[0] + 37 <= ctrl.nav.ty <= ys[1] - 37
    assert ctrl.state == 0


def test_lrsf_q1_led_is_blue_for_q4():
    assert LrsfHardcoded.QUADRANT_LEDS[3] == LED_BLUE


def test_lrsf_steers_towards_the_target():
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[3]] * 3
    hal.pose_values = [600, 600, 0]
    ctrl.step()
    ctrl.nav.tx, ctrl.nav.ty = 800, 600  # straight ahead
    ctrl.step()
    assert hal.last_drive == (60, 0)
    ctrl.nav.tx, ctrl.nav.ty = 600, 800  # a quarter turn to the right (y down)
    ctrl.step()
    v, w = hal.last_drive
    assert v == 0 and w == 1571 * 3  # on the spot, correcting the error in 1/3 s
    ctrl.nav.tx, ctrl.nav.ty = 400, 601  # (nearly) straight behind: clamped at the maximum turn
    ctrl.step()
    assert hal.last_drive[0] == 0 and abs(hal.last_drive[1]) == W_MAX
    ctrl.nav.tx, ctrl.nav.ty = 700, 500  # 45 degrees to the left: turn left, slow down
    ctrl.step()
    v, w = hal.last_drive
    assert v == 60 * (1571 - 785) // 1571 and w == -785 * 3


def test_lrsf_draws_a_new_target_when_reached_or_bumped():
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[1]] * 3
    hal.rand_values = [32768, 32768]
    ctrl.step()
    first = (ctrl.nav.tx, ctrl.nav.ty)
    hal.pose_values = [first[0] + 5, first[1] - 5, 0]  # within target_tol_mm
    hal.rand_values = [0, 0]
    ctrl.step()
    assert (ctrl.nav.tx, ctrl.nav.ty) == (37, 37)
    hal.pose_values = [20, 300, 0]  # bumped within r_c / 2 of the left wall: a wall, a new target
    hal.obstacle_bits = OBSTACLE_RIGHT
    hal.rand_values = [65535, 65535]
    ctrl.step()
    assert (ctrl.nav.tx, ctrl.nav.ty) == (37 + (65535 * 376 >> 16), 37 + (65535 * 376 >> 16))
    assert ctrl.detour == 0 and ctrl.sidesteps == 0


@pytest.mark.parametrize("bits,rand,side", [(OBSTACLE_LEFT, None, 80), (OBSTACLE_RIGHT, None, -80),
                                            (OBSTACLE_LEFT | OBSTACLE_RIGHT, 1, 80),
                                            (OBSTACLE_LEFT | OBSTACLE_RIGHT, 0, -80)])
def test_lrsf_sidesteps_an_obstacle_then_resumes_its_target(bits, rand, side):
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[3]] * 3
    hal.pose_values = [300, 300, 0]
    ctrl.step()
    ctrl.nav.tx, ctrl.nav.ty = 600, 300  # straight ahead (+x)
    hal.obstacle_bits = bits  # away from the walls: an obstacle
    if rand is not None:
        hal.rand_values = [rand]
    ctrl.step()
    # Left contact: the waypoint is to my right, +y on screen (y down); right contact: -y.
    assert (ctrl.nav.tx, ctrl.nav.ty) == (300, 300 + side)
    assert ctrl.sidesteps == 1 and ctrl.detour == 90 and (ctrl.gx, ctrl.gy) == (600, 300)
    hal.obstacle_bits = 0
    for _ in range(89):
        ctrl.step()
    assert ctrl.detour == 1 and (ctrl.nav.tx, ctrl.nav.ty) == (300, 300 + side)
    ctrl.step()  # 90 ticks without reaching the waypoint: back to the target
    assert ctrl.detour == 0 and (ctrl.nav.tx, ctrl.nav.ty) == (600, 300)


def test_lrsf_reaching_the_sidestep_waypoint_resumes_the_target():
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[3]] * 3
    hal.pose_values = [300, 300, 0]
    ctrl.step()
    ctrl.nav.tx, ctrl.nav.ty = 300, 600  # straight down: a left contact steps to -x
    hal.obstacle_bits = OBSTACLE_LEFT
    ctrl.step()
    assert (ctrl.nav.tx, ctrl.nav.ty) == (220, 300)
    hal.obstacle_bits = 0
    hal.pose_values = [222, 301, 0]  # within target_tol_mm of the waypoint
    ctrl.step()
    assert ctrl.detour == 0 and (ctrl.nav.tx, ctrl.nav.ty) == (300, 600) and ctrl.sidesteps == 1


def test_lrsf_waits_in_q1_then_moves_on():
    ctrl, hal = lrsf(wait_ticks=100, leave_ticks=50)
    hal.floor_values = [Q_READING[1]] * 3
    hal.neighbor_dists = [145]  # connected, good
    hal.cluster = 2
    ctrl.step()
    assert hal.last_drive == (0, 0) and hal.last_led == LED_YELLOW and ctrl.state == 2
    hal.tick = 99
    ctrl.step()
    assert ctrl.state == 2
    hal.tick = 100  # waited the window out, the swarm did not come: move on
    ctrl.step()
    assert ctrl.state == 0 and hal.last_drive != (0, 0)
    for t in range(101, 140):  # the Q1 stop rule is ignored while leaving
        hal.tick = t
        ctrl.step()
        assert ctrl.state == 0
    for t in range(140, 160):
        hal.tick = t
        ctrl.step()
    assert ctrl.state == 2  # leave_ticks over: stops again


def test_lrsf_does_not_stop_outside_q1_unless_the_swarm_is_whole():
    ctrl, hal = lrsf(wait_ticks=100)
    hal.floor_values = [Q_READING[3]] * 3
    hal.neighbor_dists = [145]
    hal.cluster = 5
    ctrl.step()
    assert ctrl.state == 0
    hal.cluster = 8
    ctrl.step()
    assert ctrl.state == 2 and hal.last_drive == (0, 0)
    hal.tick = 10_000  # whole: no wait window applies
    ctrl.step()
    assert ctrl.state == 2


def test_lrsf_backs_off_in_cyan_with_a_slight_turn_then_retargets():
    ctrl, hal = lrsf()
    hal.floor_values = [Q_READING[2]] * 3
    ctrl.step()
    hal.neighbor_dists = [90]
    hal.rand_values = [0, 65535]  # the turn draw, then U
    ctrl.step()
    v, w = hal.last_drive
    assert v < 0 and hal.last_led == LED_CYAN and ctrl.state == 1
    assert w == -(W_MAX >> 4)
    assert v == -(((exp_q10(lens_frac(90, 75)) + (65535 >> 6)) * 15) >> 10)
    hal.neighbor_dists = [146]
    hal.rand_values = [0, 0]
    ctrl.step()
    assert ctrl.state == 0 and (ctrl.nav.tx, ctrl.nav.ty) == (37, 37)  # drawn afresh in Q1
