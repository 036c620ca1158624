"""Q-tables in integers: the update, saturation, epsilon-greedy, the blob and its refusals."""

from __future__ import annotations

import random
import zlib
from array import array

import pytest

from firmware.learner import _LOAD_EMPTY as LOAD_EMPTY, Learner
from firmware.params import Params
from firmware.qtable import QTable, blob_size, check_blob, pack_blob
from simhost.qtfile import (
    BLOB_CRC, BLOB_ERRORS, BLOB_MAGIC, BLOB_NAME, BLOB_OK, BLOB_SCALE, BLOB_SHAPE, BLOB_TRUNCATED,
    BLOB_VERSION_MISMATCH, SCALE, QTableError, QTableFile, decode_blob, encode_blob, read_qt, write_qt,
)
from tests.scripted import ScriptedHal


class RandHal(ScriptedHal):
    """rand() from a seeded Python generator."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self._rng = random.Random(seed)

    def rand(self):
        return self._rng.randrange(65536)


def table(states=4, actions=3, alpha=64, gamma=230, eps16=0, seed=0) -> QTable:
    return QTable(RandHal(seed), states, actions, alpha, gamma, eps16)


def test_integer_update_matches_the_float_rule_within_one_scale_step():
    rng = random.Random(1)
    for _ in range(2000):
        alpha, gamma = rng.randrange(1, 257), rng.randrange(0, 256)
        q = table(4, 3, alpha, gamma)
        for k in range(12):
            q.values[k] = rng.randrange(-8000, 8000)
        s, a, s2 = rng.randrange(4), rng.randrange(3), rng.randrange(4)
        r = rng.randrange(-1024, 1025)
        old = q.values[s * 3 + a]
        best = max(q.values[s2 * 3:(s2 + 1) * 3]) if s2 != s else None
        q.update(s, a, r, s2)
        if best is None:
            best = max([q.values[s2 * 3 + k] if k != a else old for k in range(3)])
        want = old + (alpha / 256) * (r + (gamma / 256) * best - old)
        assert abs(q.values[s * 3 + a] - want) <= 1.0, (alpha, gamma, old, r, best)


def test_update_saturates_at_both_ends():
    q = table(1, 2, alpha=256, gamma=255)
    q.values[0] = 32000
    q.values[1] = 32767
    q.update(0, 0, 30000, 0)  # target ~ 30000 + 32639: far past int16
    assert q.values[0] == 32767
    q.values[0] = -32000
    q.values[1] = -32768
    q.update(0, 0, -30000, 0)
    assert q.values[0] == -32768


def test_frozen_tables_do_not_learn_and_greedy_never_explores():
    q = table(eps16=65536)
    q.learn = 0
    q.update(0, 0, 1000, 1)
    assert list(q.values) == [0] * 12
    q.values[5] = 100  # state 1: action 2 is best
    q.greedy = 1
    assert all(q.choose(1) == 2 for _ in range(200))


def test_epsilon_greedy_frequencies_and_random_ties():
    q = table(1, 4, eps16=16384)  # epsilon = 0.25
    q.values[2] = 50
    picks = [q.choose(0) for _ in range(20000)]
    best = picks.count(2) / len(picks)
    assert abs(best - (0.75 + 0.25 / 4)) < 0.015
    for k in (0, 1, 3):
        assert abs(picks.count(k) / len(picks) - 0.25 / 4) < 0.01
    ties = table(1, 4)
    counts = [0] * 4
    for _ in range(8000):
        counts[ties.greedy_action(0)] += 1
    assert all(abs(c / 8000 - 0.25) < 0.02 for c in counts)


def test_blob_round_trip_and_crc_is_zlibs():
    vals = array("h", [random.Random(3).randrange(-32768, 32768) for _ in range(32)])
    buf = bytearray(blob_size(4, 8, 7))
    n = pack_blob(buf, b"lrsf-rl", 4, 8, vals)
    assert n == len(buf) == 4 + 4 + 7 + 2 + 64 + 4
    assert int.from_bytes(buf[-4:], "little") == zlib.crc32(bytes(buf[:-4]))
    assert check_blob(buf, n, b"lrsf-rl", 4, 8) == BLOB_OK
    t = decode_blob(bytes(buf), "test", "lrsf-rl", 4, 8)
    assert t.values == tuple(vals) and (t.states, t.actions, t.controller) == (4, 8, "lrsf-rl")
    assert encode_blob("lrsf-rl", 4, 8, vals) == bytes(buf)


def good_blob() -> bytearray:
    return bytearray(encode_blob("hrsf-rl", 4, 3, range(-6, 6)))


def refusal(buf: bytearray, name=b"hrsf-rl", states=4, actions=3) -> int:
    return check_blob(buf, len(buf), name, states, actions)


def test_every_kind_of_broken_blob_is_refused():
    good = good_blob()
    assert refusal(good) == BLOB_OK
    for cut in range(len(good)):
        assert refusal(good[:cut]) in (BLOB_TRUNCATED, BLOB_MAGIC), cut
    for k in range(len(good)):
        for bit in (0, 7):
            bad = good_blob()
            bad[k] ^= 1 << bit
            assert refusal(bad) != BLOB_OK, (k, bit)
    bad = good_blob()
    bad[0] = ord("X")
    assert refusal(bad) == BLOB_MAGIC
    bad = good_blob()
    bad[4] = 2
    assert refusal(bad) == BLOB_VERSION_MISMATCH
    bad = good_blob()
    bad[20] ^= 0xFF
    assert refusal(bad) == BLOB_CRC
    assert refusal(good + b"\x00") == BLOB_TRUNCATED  # trailing bytes: not this format
    assert refusal(bytearray(encode_blob("hrsf-rl", 4, 8, [0] * 32))) == BLOB_SHAPE
    assert refusal(bytearray(encode_blob("lrsf-rl", 4, 3, [0] * 12))) == BLOB_NAME
    assert refusal(bytearray(encode_blob("hrsf-rlx", 4, 3, [0] * 12))) == BLOB_NAME
    scaled = bytearray(good)
    p = 8 + 7
    scaled[p] = 0  # scale 1024 -> 0x0400 with its low byte... make it 0x0000 and re-seal
    scaled[p + 1] = 0
    from firmware.qtable import crc32_write

    crc32_write(scaled, len(scaled) - 4, scaled, len(scaled) - 4)
    assert refusal(scaled) == BLOB_SCALE


def test_a_controller_refuses_a_bad_store_and_starts_from_the_default_table():
    p = Params()
    for store, want in ((b"", LOAD_EMPTY), (bytes(good_blob()[:-1]), BLOB_TRUNCATED),
                        (encode_blob("hrsf-rl", 4, 8, [7] * 32), BLOB_SHAPE),
                        (encode_blob("lrsf-rl", 4, 8, [7] * 32), BLOB_NAME)):
        hal = ScriptedHal()
        hal.store = bytearray(store)
        learner = Learner(hal, p, "hrsf-rl", 4, 3)
        assert learner.load_error == want
        assert list(learner.q.values) == [0] * 12
    hal = ScriptedHal()
    hal.store = good_blob()
    learner = Learner(hal, p, "hrsf-rl", 4, 3)
    assert learner.load_error == BLOB_OK and list(learner.q.values) == list(range(-6, 6))


def test_learner_saves_its_table_every_save_ticks():
    p = Params()
    p.save_ticks = 100
    hal = ScriptedHal()
    learner = Learner(hal, p, "hrsf-rl", 4, 3)

    class NoNeighbours:
        dist = array("H", [0])
        n = 0

    learner.decide(0, 1, NoNeighbours())
    assert hal.store == b""
    hal.tick = 100
    learner.decide(1, 1, NoNeighbours())
    t = decode_blob(bytes(hal.store), "store", "hrsf-rl", 4, 3)
    assert t.values == tuple(learner.q.values) and any(t.values)


def test_qt_files_round_trip_and_refuse_garbage_in_one_line(tmp_path):
    t = QTableFile("lrsf-rl", 4, 8, tuple(range(32)))
    p = write_qt(tmp_path / "t.qt", t)
    assert read_qt(p) == t and read_qt(p, "lrsf-rl", 4, 8) == t
    with pytest.raises(QTableError, match="does not exist"):
        read_qt(tmp_path / "missing.qt")
    (tmp_path / "junk.qt").write_bytes(b"hello, not a table")
    with pytest.raises(QTableError) as info:
        read_qt(tmp_path / "junk.qt")
    assert "bad magic" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(QTableError, match="another controller.*'lrsf-rl'"):
        read_qt(p, "hrsf-rl", 4, 3)
    assert t.as_array()[0, 1] == 1 / SCALE


def test_the_hosts_blob_codes_are_the_firmwares_and_each_has_its_sentence():
    """firmware.qtable's codes are `_` const()s (no names in a board's RAM); simhost.qtfile re-exports them."""
    import firmware.qtable as fq
    codes = sorted(v for k, v in vars(fq).items() if k.startswith("_BLOB_") and k != "_BLOB_VERSION"
                   and k != "_BLOB_HEADER")
    assert codes == list(range(len(BLOB_ERRORS))) == [BLOB_OK, BLOB_TRUNCATED, BLOB_MAGIC, BLOB_VERSION_MISMATCH,
                                                      BLOB_CRC, BLOB_SHAPE, BLOB_NAME, BLOB_SCALE]
    assert not [k for k in vars(fq) if k.startswith("BLOB_")], "a public BLOB_* costs a board a name in RAM"
