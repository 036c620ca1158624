"""Messages under real MicroPython: a talking swarm's recording (tests/mpy/radio_chat.py, with
loss, latency and full inboxes) replays robot by robot with every step() heap-locked, and every
send(), drive() and led() equals CPython's."""

from __future__ import annotations

from pathlib import Path

import pytest

from hal.replay import Recording, ReplayHal
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tests.mpy.radio_chat import RadioChat
from tools.mprun import REPLAY_MAIN, run_script

pytestmark = pytest.mark.mpy

HERE = Path(__file__).parent


def parse(line: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


def test_a_talking_swarm_replays_under_micropython_without_allocating(tmp_path):
    sc = Scenario(robots=8, ticks=300, seed=9, arena_width_mm=260, arena_height_mm=260, radio_loss=0.1,
                  radio_latency_ticks=1)
    sim = Simulation(sc, controller_cls=RadioChat, record_io=True)
    radio = sim.run(record_every=100).summary()["radio"]
    assert radio["delivered"] > 2000 and radio["lost"] > 0 and radio["dropped_inbox_full"] > 0
    path = sim.save_recording(tmp_path / "chat.lcnr")
    code = REPLAY_MAIN.read_text() + "\nfrom firmware.radio_chat import RadioChat\nmain('/rec.lcnr', RadioChat)\n"
    res = run_script(code, files={"/rec.lcnr": path, "/firmware/radio_chat.py": HERE / "radio_chat.py"})
    assert res.returncode == 0, res.stderr[-2000:]
    assert not res.lines("MEMERR") and not res.lines("ERROR"), (res.lines("MEMERR") + res.lines("ERROR"))[:3]
    results = [parse(ln) for ln in res.lines("RESULT")]
    assert len(results) == sc.robots
    with open(path, "rb") as f:
        rec = Recording(f)
        for r in results:
            k = int(r["robot"])
            assert r["mismatch"] == "0" and r["done"] == "1" and int(r["ticks"]) == sc.ticks, r
            hal = ReplayHal(rec.stream(k))  # the CPython replay compares as many calls
            ctrl = RadioChat(hal, None)
            while hal.begin_tick() >= 0:
                ctrl.step()
            assert int(r["calls"]) == hal.calls and hal.calls > 3 * sc.ticks
