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
        assert vars(p) == vars(sim.params)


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
