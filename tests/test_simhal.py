"""SimHal's actuators, random generator and storage."""

from __future__ import annotations

import numpy as np
import pytest

from hal.palette import LED_FAULT, LED_YELLOW
from simhost import simhal
from simhost.simhal import STORE_CAPACITY, RandStream, SimClock, SimHal, robot_rng


def hal(index=0, seed=0, n=2):
    cmd_v, cmd_w, cmd_led = [0] * n, [0] * n, [0] * n
    return SimHal(index, SimClock(), cmd_v, cmd_w, cmd_led, v_limit=90, w_limit=9000, seed=seed), cmd_v, cmd_w, cmd_led


def test_drive_saturates_at_the_motor_limits():
    h, v, w, _ = hal(index=1)
    h.drive(50, -100)
    assert (v[1], w[1]) == (50, -100)
    h.drive(500, 20000)
    assert (v[1], w[1]) == (90, 9000)
    h.drive(-500, -20000)
    assert (v[1], w[1]) == (-90, -9000)


def test_drive_and_led_refuse_what_a_board_could_not_do():
    h, _, _, led = hal()
    with pytest.raises(TypeError, match="ints"):
        h.drive(1.5, 0)
    with pytest.raises(ValueError):
        h.led(LED_FAULT)  # reserved for the host
    with pytest.raises(ValueError):
        h.led(8)
    h.led(LED_YELLOW)
    assert led[0] == LED_YELLOW


def test_rand_is_16_bit_and_seeded_by_trial_and_robot():
    a = [hal(index=3, seed=7)[0].rand() for _ in range(1)]
    seq = lambda i, s: [h.rand() for h in [hal(index=i, seed=s)[0]] for _ in range(2000)]  # noqa: E731
    s1, s2 = seq(3, 7), seq(3, 7)
    assert s1 == s2 and s1[0] == a[0]
    assert all(0 <= x <= 65535 for x in s1)
    assert max(s1) > 60000 and min(s1) < 5000
    assert seq(4, 7) != s1 and seq(3, 8) != s1


@pytest.mark.parametrize("raw", [True, False])
def test_rand_draws_generator_integers_across_growing_blocks(monkeypatch, raw):
    # The numbers are robot_rng's integers(0, 65536, dtype=uint32), whichever way they are drawn
    # (raw 64-bit outputs where numpy packs them as probed, else the Generator), and whatever
    # the blocks: 5,000 values cross blocks of 32, 64, ..., 1,024 and several of 1,024.
    assert simhal.RAW_RAND  # the probe holds for the numpy in the lock
    monkeypatch.setattr(simhal, "RAW_RAND", raw)
    for seed, index in ((0, 0), (7, 3), (2**40 + 1, 4095)):
        stream = RandStream(seed, index)
        got = [stream() for _ in range(5000)]
        assert got == robot_rng(seed, index).integers(0, 65536, size=5000, dtype=np.uint32).tolist()


def test_raw_block_is_the_generators_numbers():
    bits = robot_rng(3, 5).bit_generator
    got = simhal._raw_block(bits, 32).tolist() + simhal._raw_block(bits, 1024).tolist()
    assert got == robot_rng(3, 5).integers(0, 65536, size=1056, dtype=np.uint32).tolist()


def test_store_round_trip_and_capacity():
    h, *_ = hal()
    assert h.store_read(bytearray(10)) == 0
    assert h.store_write(b"\x01\x02\x03") == 3
    buf = bytearray(8)
    assert h.store_read(buf) == 3 and bytes(buf[:3]) == b"\x01\x02\x03"
    with pytest.raises(ValueError, match="exceed"):
        h.store_write(bytes(STORE_CAPACITY + 1))


def test_ticks_follow_the_shared_clock():
    clock = SimClock()
    a = SimHal(0, clock, [0], [0], [0], 90, 9000, 0)
    b = SimHal(0, clock, [0], [0], [0], 90, 9000, 0)
    clock.tick = 42
    assert a.ticks() == b.ticks() == 42
