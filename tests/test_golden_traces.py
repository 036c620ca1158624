"""Pinned trajectories: each controller's trace_sha256 at seeds 0 and 1 (2,000 ticks), and two
scaled swarms (130 robots: the neighbour list past 96; 512: the numpy frame path), must stay
these exact values.

Speed work (issue 8) rewrites the sensors, the frame, the metrics and the firmware's inner loops
on the promise "same bits". The other tests compare two paths of today's code with each other;
these compare today's code with the trajectories the simulator has always produced (the same as
the 10,000-tick hashes in the HIL issue's note). A change that means to alter behaviour updates
them, and says so in its commit. The hashes hold on x86-64 Linux with the pinned numpy/pymunk
majors; another platform's libm could differ in the last bit.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.provenance import provenance
from simhost.scenario import load_scenario
from simhost.sim import Simulation
from tools.bench import scaled_scenario

ROOT = Path(__file__).resolve().parents[1]

PAPER = {
    ("hrsf-hardcoded", 0): "70ef68a829ee6de9e1ba9d60875229e73e407e0bcef496123f93c3ae73478047",
    ("hrsf-hardcoded", 1): "73d6800d1d81253fe3e3e4ff958b1cad2b60837b9816c7825f498d88314324a8",
    ("lrsf-hardcoded", 0): "4526da023df8389d1c79f090a849156d37641a41a86dc73c233a25415c7d6b4c",
    ("lrsf-hardcoded", 1): "01ca59a89a1325e5752a83af9f8a8a9824be75bad960e17ba9fd4b155422dc67",
    ("hrsf-rl", 0): "4d76d40641a0da8ac47c2cdcefb88a41726c6ec97c5fcc0aa39b4893e52e64bb",
    ("hrsf-rl", 1): "8dcbaa16ebf686e420aee1a525bcc048c10d2e3c6ab6615806de6a44ba7e931e",
    ("lrsf-rl", 0): "f75ee7eb63f3b0f01529e519b5f7228e0be05439f852a29328bd08aa729ec8c2",
    ("lrsf-rl", 1): "a4988c4209d12c1ba6ec6d066f9783f18542861dd412e4999696b4262181ce5f",
    ("lrsf-gather-rl", 0): "8f86d816a44665a1de6cac59af6cf078eb449723059f0b581be17cdfec071b67",
    ("hrsf-pace", 0): "a65a05edff6f9d2c58ab35002973fc9c8985921cd7b2fd269bf533b9f774980c",
}

SCALED = {
    (130, 200): "cdc0435de29f22f6cbeff964b8b74c35c3ca4454a27b04d6831e61d81f29502e",
    (512, 40): "5b725e8f468346a9e8c530d0bda009bce3586640c69d302a8c5846561402b6e1",
}


#: What the hashes above were pinned (and re-checked) under. pymunk 7.3.1 and 7.4.0 give the same
#: bits; the lock (requirements/) installs one of them.
PINNED_UNDER = {"python": "3.11", "numpy": "2.4.6", "pymunk": "7.3.1, 7.4.0", "scipy": "1.17.1"}


def assert_pinned(got: str, want: str) -> None:
    """Equal hashes, or a failure that says which library versions differ from the pinning ones
    (a drifted dependency is a diagnosis, not a mystery)."""
    if got == want:
        return
    now = provenance()
    diff = ", ".join(f"{k} {now[k].split(' ')[0]} (pinned under {v})" for k, v in PINNED_UNDER.items()
                     if not any(now[k].startswith(x.strip()) for x in v.split(",")))
    pytest.fail(f"trajectory {got[:16]}... differs from the pinned {want[:16]}...; installed versions that differ "
                f"from the pinning ones: {diff or 'none (the change is in lcn itself)'}. If a new release moved "
                "the trajectories, see the README (Environment: when a new release changes trajectories).",
                pytrace=False)


@pytest.mark.parametrize("controller, seed", sorted(PAPER))
def test_paper_scenario_trajectory_is_pinned(controller, seed):
    sc = load_scenario(None).with_overrides(controller=controller, seed=seed, ticks=2000)
    table = ROOT / "tables" / controller / f"{controller}.qt"
    stores = table.read_bytes() if table.is_file() else None  # the learners' committed tables
    assert_pinned(Simulation(sc, stores=stores).run(record_every=10).trace_sha256, PAPER[controller, seed])


@pytest.mark.parametrize("robots, ticks", sorted(SCALED))
def test_scaled_swarm_trajectory_is_pinned(robots, ticks):
    assert_pinned(Simulation(scaled_scenario(robots, ticks)).run(record_every=10).trace_sha256, SCALED[robots, ticks])


def test_a_moved_trajectory_names_the_versions_that_differ(monkeypatch):
    fake = {**provenance(), "pymunk": "9.9.9", "numpy": "2.4.6"}
    monkeypatch.setitem(globals(), "provenance", lambda: fake)
    with pytest.raises(pytest.fail.Exception) as err:
        assert_pinned("a" * 64, "b" * 64)
    msg = str(err.value)
    assert "pymunk 9.9.9 (pinned under 7.3.1, 7.4.0)" in msg and "numpy 2.4.6 (pinned" not in msg
