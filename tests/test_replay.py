"""Recording HAL traffic and replaying it: the replay reproduces the run and catches divergence."""

from __future__ import annotations

from array import array

from firmware import CONTROLLERS
from firmware.params import Params
from hal.replay import EV_DRIVE, EV_LED, EV_TICK, Recording, ReplayHal
from simhost.scenario import Scenario
from simhost.recording import iter_events
from simhost.sim import Simulation
from tools.cli import main as lcn


def record(tmp_path, name="lrsf-rl", ticks=150):
    sim = Simulation(Scenario(controller=name, ticks=ticks, seed=2, save_ticks=50), record_io=True)
    sim.run(record_every=50)
    return sim, sim.save_recording(tmp_path / f"{name}.lcnr")


def replay(path, robot, words=None):
    with open(path, "rb") as f:
        rec = Recording(f)
        hal = ReplayHal(words if words is not None else rec.stream(robot))
        ctrl = CONTROLLERS[rec.controller](hal, rec.apply_params(Params(), Params.FIELDS))
        while hal.begin_tick() >= 0:
            ctrl.step()
        return rec, hal, ctrl


def test_header_holds_the_controller_robots_ticks_and_params(tmp_path):
    sim, path = record(tmp_path)
    with open(path, "rb") as f:
        rec = Recording(f)
        assert (rec.controller, rec.robots, rec.ticks) == ("lrsf-rl", 8, 150)
        p = rec.apply_params(Params(), Params.FIELDS)
        # Every field (not vars(): a compiled Params has no __dict__).
        assert {f: getattr(p, f) for f in Params.FIELDS} == {f: getattr(sim.params, f) for f in Params.FIELDS}


def test_replay_in_cpython_reproduces_every_call_and_the_q_tables(tmp_path):
    sim, path = record(tmp_path)
    for k in range(8):
        rec, hal, ctrl = replay(path, k)
        assert hal.done() and not hal.mismatch
        assert hal.calls >= 2 * 150
        assert list(ctrl.learner.q.values) == list(sim.controllers[k].learner.q.values)


def test_a_changed_call_is_caught_with_its_tick_and_index(tmp_path):
    _, path = record(tmp_path, "hrsf-hardcoded", 100)
    with open(path, "rb") as f:
        words = Recording(f).stream(3)
    # Change the drive() of tick 40.
    tick = -1
    for p, code, values in iter_events(words):
        if code == EV_TICK:
            tick = values[0]
        elif code == EV_DRIVE and tick == 40:
            words[p + 1] += 1
            break
    _, hal, _ = replay(path, 3, words)
    assert hal.mismatch == 1 and hal.mismatch_code == EV_DRIVE and hal.mismatch_tick == 40
    assert hal.mismatch_call == 2 * 40  # a drive() and a led() per tick before it


def test_different_firmware_diverges(tmp_path):
    _, path = record(tmp_path, "hrsf-hardcoded", 50)
    with open(path, "rb") as f:
        rec = Recording(f)
        hal = ReplayHal(rec.stream(0))
        ctrl = CONTROLLERS["lrsf-hardcoded"](hal, rec.apply_params(Params(), Params.FIELDS))
        hal.begin_tick()
        ctrl.step()
    assert hal.mismatch == 1


def test_lcn_run_record_io_writes_a_replayable_file(tmp_path, capsys):
    rec_path = tmp_path / "io.lcnr"
    assert lcn(["run", "--ticks", "30", "--record-io", str(rec_path), "--no-png", "--quiet",
                "--out", str(tmp_path / "o")]) == 0
    assert "recorded the HAL traffic of 8 robots x 30 ticks" in capsys.readouterr().out
    data = array("i")
    data.frombytes(rec_path.read_bytes())
    assert data[0] == 0x524E434C
    rec, hal, _ = replay(rec_path, 5)
    assert rec.controller == "hrsf-hardcoded" and hal.done()
    assert EV_LED in data


def test_lcn_replay_in_cpython_reports_all_equal(tmp_path, capsys):
    _, path = record(tmp_path, "hrsf-rl", 60)
    assert lcn(["replay", str(path), "--cpython"]) == 0
    assert "8 robots x 60 ticks replayed under CPython" in capsys.readouterr().out.splitlines()[-1]
    bad = tmp_path / "bad.lcnr"
    bad.write_bytes(b"nope" * 10)
    assert lcn(["replay", str(bad)]) == 2
    assert "bad magic" in capsys.readouterr().err


def _damaged_copy(path, tmp_path, name: str, change) -> str:
    """A copy of the recording at `path` with `change(words, rec)` applied to its int32 words."""
    data = array("i")
    data.frombytes(path.read_bytes())
    with open(path, "rb") as f:
        change(data, Recording(f))
    out = tmp_path / name
    out.write_bytes(data.tobytes())
    return str(out)


def _one_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err and len(err.splitlines()) == 1, err
    return err.strip()


def test_a_damaged_stream_is_a_damaged_file_in_one_line_and_exit_2_never_a_divergence(tmp_path, capsys):
    _, path = record(tmp_path, "hrsf-hardcoded", 40)

    def no_code(words, rec):  # robot 2's first event code overwritten
        words[rec.offsets[2]] = 99

    def wrong_tick(words, rec):  # robot 1's first TICK says 7
        words[rec.offsets[1] + 1] = 7

    def cut_inside(words, rec):  # robot 7's stream declared one word short: its last event is cut
        words[5 + words[4] + 1 + words[5 + words[4]] + rec.robots + 7] -= 1

    for name, change, words in (("code.lcnr", no_code, "robot 2's stream: word 0 (99) is no event code"),
                                ("tick.lcnr", wrong_tick, "robot 1's stream: tick 7 where tick 0 was due"),
                                ("cut.lcnr", cut_inside, "robot 7's stream ends inside its last event")):
        bad = _damaged_copy(path, tmp_path, name, change)
        for extra in (["--cpython"], []):  # the check comes before either replay
            assert lcn(["replay", bad, *extra]) == 2
            line = _one_line(capsys)
            assert line.startswith(f"lcn replay: error: {bad}: damaged recording: ") and words in line, line
            assert "diverged" not in line


def test_a_truncated_file_is_a_damaged_file_in_one_line_and_exit_2(tmp_path, capsys):
    _, path = record(tmp_path, "hrsf-hardcoded", 40)
    data = path.read_bytes()
    for cut in (len(data) - 4, len(data) // 2, 100):
        bad = tmp_path / f"cut-{cut}.lcnr"
        bad.write_bytes(data[:cut])
        assert lcn(["replay", str(bad), "--cpython"]) == 2
        line = _one_line(capsys)
        assert "damaged recording" in line and "(truncated?)" in line and "diverged" not in line, line
