"""Full-length trials of the hard-coded controllers (issue: what it must show). Slow: ~10 s each.

- hrsf-hardcoded ends with one cluster and every overlap <= 2% in at least 4 of seeds 0-4;
- lrsf-hardcoded reaches one cluster (at some tick within 10,000) in at least 3 of seeds 0-4.
"""

from __future__ import annotations

import pytest

from simhost.metrics import GOOD_OVERLAP
from simhost.scenario import Scenario
from simhost.sim import Simulation

SEEDS = range(5)


def trial(controller: str, seed: int) -> dict:
    return Simulation(Scenario(controller=controller, seed=seed)).run(record_every=10).summary()


@pytest.mark.slow
def test_hrsf_hardcoded_ends_whole_and_good_in_4_of_5_seeds():
    results = {s: trial("hrsf-hardcoded", s) for s in SEEDS}
    good = [s for s, r in results.items()
            if r["final"]["clusters"] == 1 and r["final"]["max_overlap"] <= GOOD_OVERLAP]
    detail = {s: (r["final"]["clusters"], round(r["final"]["max_overlap"], 4)) for s, r in results.items()}
    assert len(good) >= 4, f"one cluster with overlaps <= 2% only for seeds {good}: {detail}"


@pytest.mark.slow
def test_lrsf_hardcoded_reaches_one_cluster_in_3_of_5_seeds():
    results = {s: trial("lrsf-hardcoded", s) for s in SEEDS}
    reached = [s for s, r in results.items() if r["time_to_one_cluster"] is not None]
    detail = {s: r["final"]["clusters"] for s, r in results.items()}
    assert len(reached) >= 3, f"one cluster reached only for seeds {reached}: final clusters {detail}"
