"""The tracker-free controllers (params tracker = 0: firmware.cluster_estimate, and for the learners
firmware.coverage_estimate) under real MicroPython: a recording with lossy messages replays robot
by robot with every step() heap-locked, and every send(), drive() and led() equals CPython's."""

from __future__ import annotations

import pytest

from simhost.scenario import Scenario
from simhost.sim import Simulation
from tools.coverage_table import table_blob
from tools.mprun import REPLAY_MAIN, run_script

pytestmark = pytest.mark.mpy


def parse(line: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


@pytest.mark.parametrize("name", ["hrsf-hardcoded", "lrsf-hardcoded", "hrsf-rl", "lrsf-rl", "lrsf-gather-rl", "hrsf-pace"])
def test_the_tracker_free_variant_replays_under_micropython_without_allocating(name, tmp_path):
    sc = Scenario(controller=name, ticks=400, seed=3, radio_loss=0.1, params=(("tracker", 0),))
    # the learners boot from the committed table and learn online (decisions, updates, relays)
    stores = table_blob(name) if name.endswith("-rl") else None
    sim = Simulation(sc, stores=stores, record_io=True)
    radio = sim.run(record_every=100).summary()["radio"]
    assert radio["delivered"] > 1000 and radio["lost"] > 0
    assert sum(c.est.turnovers for c in sim.controllers) > sc.robots * (sc.ticks // sim.controllers[0].est.w - 1)
    path = sim.save_recording(tmp_path / "est.lcnr")
    code = REPLAY_MAIN.read_text() + "\nmain('/rec.lcnr', None)\n"
    res = run_script(code, files={"/rec.lcnr": path})
    assert res.returncode == 0, res.stderr[-2000:]
    assert not res.lines("MEMERR") and not res.lines("ERROR"), (res.lines("MEMERR") + res.lines("ERROR"))[:3]
    results = [parse(ln) for ln in res.lines("RESULT")]
    assert len(results) == sc.robots
    for r in results:
        assert r["mismatch"] == "0" and r["done"] == "1" and int(r["ticks"]) == sc.ticks, r
        assert int(r["calls"]) >= 3 * sc.ticks  # drive(), led() and send() every tick
    # the coverage payload travelled: 6-byte messages, shares relayed (lrsf-gather-rl's reward needs no coverage:
    # it sends the cluster estimate alone, as the hard-coded controllers do)
    if name.endswith("-rl") and name != "lrsf-gather-rl":
        assert all(c.est.msg_len == 6 for c in sim.controllers)
        assert sum(sum(a < 255 for a in c.est.payload.age) for c in sim.controllers) > 2 * sc.robots
