"""simhost.canbits: frame lengths against a bit-by-bit reference built here, the stuffing bounds,
hand-counted frames, and BusStats arithmetic."""

from __future__ import annotations

import json
import random

import pytest

from simhost.canbits import BusStats, _frame_bits, bus_time_s, crc15, frame_bits, max_frame_bits


def _bits(value: int, width: int) -> list[int]:
    return [(value >> k) & 1 for k in range(width - 1, -1, -1)]


def reference_bits(can_id: int, data: bytes, extended: bool = False) -> int:
    """Build the frame as a list of bits, CRC it bit by bit, stuff it, count."""
    n = len(data)
    if extended:
        head = ([0] + _bits(can_id >> 18, 11) + [1, 1] + _bits(can_id & 0x3FFFF, 18) + [0, 0, 0]
                + _bits(n, 4))
    else:
        head = [0] + _bits(can_id, 11) + [0, 0, 0] + _bits(n, 4)
    body = head + [b for byte in data for b in _bits(byte, 8)]
    crc = 0
    for bit in body:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    stuffed_region = body + _bits(crc, 15)
    wire: list[int] = []
    run = 0
    for bit in stuffed_region:
        if wire and bit == wire[-1]:
            run += 1
        else:
            run = 1
        wire.append(bit)
        if run == 5:
            wire.append(1 - bit)
            run = 1
    wire += [1] + [1, 1] + [1] * 7 + [1] * 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission
    return len(wire)


def test_crc15_check_value():
    assert crc15(b"123456789") == 0x059E  # CRC-15/CAN catalogue check value
    assert crc15(b"") == 0


def test_frame_bits_matches_reference_on_random_frames():
    rng = random.Random(20240611)
    for k in range(2000):
        extended = k % 4 == 3
        can_id = rng.getrandbits(29 if extended else 11)
        mode = k % 3
        n = rng.randint(0, 8)
        if mode == 0:
            data = bytes(rng.getrandbits(8) for _ in range(n))
        elif mode == 1:  # long runs: bytes of all zeros or all ones, where stuffing matters most
            data = bytes(rng.choice((0x00, 0xFF, 0x0F, 0xF0)) for _ in range(n))
        else:
            data = bytes(rng.choice((0x00, 0x01, 0x80, 0xFF, 0x7F, 0xFE)) for _ in range(n))
        assert frame_bits(can_id, data, extended) == reference_bits(can_id, data, extended), (hex(can_id), data)


def test_standard_frame_bounds():
    rng = random.Random(7)
    seen_stuff = set()
    for _ in range(2000):
        n = rng.randint(0, 8)
        data = bytes(rng.choice((0, 255, rng.getrandbits(8))) for _ in range(n))
        bits = frame_bits(rng.getrandbits(11), data)
        assert 47 + 8 * n <= bits <= 47 + 8 * n + (34 + 8 * n - 1) // 4
        assert bits <= max_frame_bits(n)
        seen_stuff.add(bits - 47 - 8 * n)
    assert len(seen_stuff) > 5  # the stuff count really varies
    assert max_frame_bits(8) == 135 and max_frame_bits(0) == 55 and max_frame_bits(8, extended=True) == 160


def test_hand_counted_frames():
    # id 0, no data: SOF, 11 id bits, RTR, IDE, r0, DLC 0000 are 19 zeros, and their CRC is 0, so
    # 34 zeros are stuffed: a stuff bit (1) after every fifth zero -> 6 stuff bits, 47 + 6.
    assert frame_bits(0, b"") == 53
    # id 0x7FF, no data: SOF 0, eleven 1s, then 000 0000 (RTR IDE r0 DLC) -> zeros again.
    assert frame_bits(0x7FF, b"") == reference_bits(0x7FF, b"")
    # all-zero data, id 0, DLC 8: 15 zeros (3 stuff bits, the last right before DLC's 1), the 1,
    # then 3 + 64 = 67 zeros (13 stuff bits, 2 zeros left over), then the CRC 0x145B =
    # 001010001011011, whose first two zeros make a run of 4 and no run reaches 5: 111 + 16.
    assert crc15((8 << 64).to_bytes(11, "big")) == 0x145B
    assert frame_bits(0, bytes(8)) == reference_bits(0, bytes(8)) == 127


def test_accepts_any_bytes_like_and_rejects_bad_frames():
    assert frame_bits(0x123, bytearray(b"\x01\x02")) == frame_bits(0x123, b"\x01\x02") == frame_bits(0x123, [1, 2])
    with pytest.raises(ValueError):
        frame_bits(0x800, b"")
    with pytest.raises(ValueError):
        frame_bits(0x2000_0000, b"", extended=True)
    with pytest.raises(ValueError):
        frame_bits(1, bytes(9))
    with pytest.raises(ValueError):
        max_frame_bits(9)


def test_a_repeated_frame_is_computed_once():
    """A run's traffic repeats poses and commands: frame_bits works a frame out once and then
    answers from its cache, counted here with the cache's own statistics (how fast either
    path is belongs to `lcn bench`, not to a unit test)."""
    rng = random.Random(1)
    frames = list({(rng.getrandbits(11), bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))): None
                   for _ in range(500)})
    _frame_bits.cache_clear()
    for _ in range(40):
        for can_id, data in frames:
            frame_bits(can_id, data)
    info = _frame_bits.cache_info()
    assert info.misses == len(frames) and info.hits == 39 * len(frames)
    # The same frame given as a bytearray or a list of ints is the same cache entry.
    can_id, data = frames[0]
    assert frame_bits(can_id, bytearray(data)) == frame_bits(can_id, list(data)) == frame_bits(can_id, data)
    assert _frame_bits.cache_info().misses == len(frames)


def test_bus_stats_arithmetic():
    names = {0x080: "SYNC", 0x181: "DRIVE_1", 0x182: "DRIVE_2"}
    stats = BusStats(lambda can_id: names.get(can_id, f"0x{can_id:03X}"))
    expected_bits = 0
    for tick in range(10):
        expected_bits += stats.add(0x080, tick.to_bytes(4, "little"), tick)
        expected_bits += stats.add(0x181, b"\x01\x02\x03\x04\x05\x06\x07\x08", tick)
        expected_bits += stats.add(0x182, bytearray(b"\x00\x00"), tick)
    stats.add(0x300, 8, 10)  # DLC only: counted at the worst case
    expected_bits += 135
    assert stats.frames == 31
    assert stats.bits == expected_bits
    assert stats.estimated == 1
    assert stats.frames_per_s(2.0) == pytest.approx(15.5)
    assert stats.load(sim_seconds=2.0, bitrate=500_000) == pytest.approx(expected_bits / (500_000 * 2.0))
    assert stats.load(sim_seconds=0.5) == pytest.approx(expected_bits / 500_000)
    assert bus_time_s(1000) == pytest.approx(1e-3)
    assert bus_time_s(1000, 125_000) == pytest.approx(8e-3)
    s = stats.summary(sim_seconds=2.0)
    json.dumps(s)
    assert s["frames"] == 31 and s["bits"] == expected_bits
    assert s["mean_bits_per_frame"] == pytest.approx(expected_bits / 31)
    assert s["messages"]["SYNC"]["frames"] == 10
    assert s["messages"]["DRIVE_1"] == {"frames": 10, "bits": 10 * frame_bits(0x181, bytes(range(1, 9)))}
    assert s["messages"]["0x300"] == {"frames": 1, "bits": 135}
    assert sum(m["bits"] for m in s["messages"].values()) == expected_bits
    tick_bits = [sum(frame_bits(i, d) for i, d in ((0x080, t.to_bytes(4, "little")), (0x181, bytes(range(1, 9))),
                                                   (0x182, bytes(2)))) for t in range(10)]
    assert s["peak_tick_bits"] == max(tick_bits + [135])
    assert s["load"] == pytest.approx(expected_bits / 2e6)
    with pytest.raises(ValueError):
        stats.load(sim_seconds=0)
    empty = BusStats(str).summary()
    assert empty["frames"] == 0 and empty["mean_bits_per_frame"] == 0.0 and "load" not in empty
