"""report.md's verdicts: the rule (Welch's t at 90% between rows, a one-sample 90% interval against
the paper's range) on synthetic summaries, "not judged" off the paper's set-up, and the report of
`lcn experiment paper --trials 2` judging nothing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from tools.cli import main as lcn
from tools.experiment import Row, load_experiment, paper_experiment
from tools.report import NOT_JUDGED, _claims, _fmt, _stat
from tools.stats import welch, within

NAN = float("nan")


def summary(label: str, controller: str, aabb, t1=None, ts=None) -> dict:
    """A row's summary as tools.report.aggregate makes it, from per-trial values (NaN: never got there)."""
    n = len(aabb)
    return {"label": label, "controller": controller, "trials": n,
            "final": {"aabb_largest": _stat(aabb)},
            "time_to_one_cluster": _stat([NAN] * n if t1 is None else t1),
            "time_to_stable_cluster": _stat([NAN] * n if ts is None else ts)}


def spread(centre: float, width: float, n: int = 10) -> list[float]:
    return list(np.linspace(centre - width, centre + width, n))


def verdicts(rows: list[dict], judged: bool = True) -> dict[str, str]:
    """{claim's first words + row: verdict}."""
    return {claim.split(" (")[0] if "[" not in claim else claim[:claim.index("]") + 1]: v
            for claim, _, v in _claims({r["label"]: r for r in rows}, judged)}


def lrsf_claim(rl: list[float], hc: list[float], judged: bool = True) -> str:
    rows = [summary("lrsf-rl", "lrsf-rl", rl), summary("lrsf-hardcoded", "lrsf-hardcoded", hc)]
    (v,) = [v for k, v in verdicts(rows, judged).items() if k.startswith("LRSF coverage")]
    return v


def test_two_rows_clearly_apart_are_decided_and_overlapping_ones_are_not():
    assert lrsf_claim(spread(300_000, 10_000), spread(200_000, 10_000)) == "reproduced"
    assert lrsf_claim(spread(200_000, 10_000), spread(300_000, 10_000)) == "not reproduced"
    # Means 10,000 apart, spreads of +-100,000: the intervals overlap.
    assert lrsf_claim(spread(290_000, 100_000), spread(280_000, 100_000)) == "inconclusive"
    assert lrsf_claim(spread(300_000, 10_000), spread(200_000, 10_000), judged=False) == NOT_JUDGED


def test_welch_is_scipys_test_on_the_trials():
    rng = np.random.default_rng(1)
    a, b = rng.normal(10, 2, 10), rng.normal(12, 5, 7)
    p = sps.ttest_ind(a, b, equal_var=False).pvalue
    assert (p < 0.10) == (welch(_stat(a), _stat(b)) != 0)
    for shift in np.linspace(0, 6, 25):  # around the edge of the decision
        p = sps.ttest_ind(a + shift, b, equal_var=False).pvalue
        expect = 0 if p >= 0.10 else (1 if (a + shift).mean() > b.mean() else -1)
        assert welch(_stat(a + shift), _stat(b)) == expect
    # Fewer than three values never decide, however far apart.
    assert welch(_stat([1.0, 1.1]), _stat(spread(100.0, 1.0))) == 0
    assert welch(_stat([5.0] * 10), _stat([3.0] * 10)) == 1  # no spread at all: the means decide


def test_one_sample_interval_against_the_papers_range():
    s = _stat(spread(3_100, 200))
    assert within(s, 2_000, 4_000) == 1
    assert within(_stat(spread(6_000, 200)), 2_000, 4_000) == -1
    assert within(_stat(spread(3_800, 1_500)), 2_000, 4_000) == 0  # interval over the edge
    # The interval is the one-sample Student t at 90%.
    v = np.array(spread(3_100, 200))
    h = sps.t.ppf(0.95, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
    assert s["ci90"] == pytest.approx(h)


def test_hrsf_claims_on_synthetic_rows():
    hc = summary("hrsf-hardcoded", "hrsf-hardcoded", spread(200_000, 10_000))
    lh = summary("lrsf-hardcoded", "lrsf-hardcoded", spread(150_000, 10_000))
    good = summary("hrsf-rl", "hrsf-rl", spread(300_000, 10_000), t1=spread(3_000, 300))
    v = verdicts([hc, lh, good])
    assert v["RL-HRSF gives the largest coverage [hrsf-rl]"] == "reproduced"
    assert v["RL-HRSF forms one cluster around t = 3,000 [hrsf-rl]"] == "reproduced"
    late = summary("hrsf-rl", "hrsf-rl", spread(210_000, 150_000), t1=spread(7_000, 300))
    v = verdicts([hc, lh, late])
    assert v["RL-HRSF gives the largest coverage [hrsf-rl]"] == "inconclusive"
    assert v["RL-HRSF forms one cluster around t = 3,000 [hrsf-rl]"].startswith("not reproduced")
    rare = summary("hrsf-rl", "hrsf-rl", spread(100_000, 1_000), t1=[3_000.0] * 4 + [NAN] * 6)
    v = verdicts([hc, lh, rare])
    assert v["RL-HRSF gives the largest coverage [hrsf-rl]"] == "not reproduced (decided better: hrsf-hardcoded, lrsf-hardcoded)"
    assert v["RL-HRSF forms one cluster around t = 3,000 [hrsf-rl]"] == "not reproduced (one cluster in 4/10 trials)"


def test_fastest_to_a_stable_cluster_on_synthetic_rows():
    fast = summary("lrsf-rl", "lrsf-rl", spread(1, 0), ts=spread(2_000, 100))
    slow = summary("hrsf-hardcoded", "hrsf-hardcoded", spread(1, 0), ts=spread(5_000, 100))
    never = summary("lrsf-hardcoded", "lrsf-hardcoded", spread(1, 0))  # not a candidate at all
    key = "RL-LRSF is the fastest to a stable cluster [lrsf-rl]"
    assert verdicts([fast, slow, never])[key] == "reproduced"
    near = summary("hrsf-hardcoded", "hrsf-hardcoded", spread(1, 0), ts=spread(2_050, 2_000))
    assert verdicts([fast, near, never])[key] == "inconclusive"
    unstable = summary("lrsf-rl", "lrsf-rl", spread(1, 0), ts=[2_000.0] * 3 + [NAN] * 7)
    assert verdicts([unstable, slow])[key] == "not reproduced (stable in 3/10 trials)"


def test_fewer_than_three_values_show_the_mean_only():
    assert _fmt(_stat([100.0, 300.0])) == "200 (n<3)"
    assert _fmt(_stat([100.0, 300.0, NAN])) == "200 (n<3)"
    assert "±" in _fmt(_stat([100.0, 300.0, 200.0]))
    assert _fmt(_stat([NAN, NAN])) == "-"
    assert math.isnan(_stat([1.0, 2.0])["ci90"])  # not in summary.json either


def test_only_the_papers_set_up_is_judged(tmp_path):
    assert paper_experiment().differences_from_paper() == []
    assert paper_experiment(trials=20).differences_from_paper() == []
    assert paper_experiment(trials=9).differences_from_paper() == ["9 trial(s) per row (the paper: 10)"]
    assert paper_experiment(ticks=5_000).differences_from_paper() == ["5,000 ticks per trial (the paper: 10,000)"]
    exp = paper_experiment()
    exp.rows = [Row("hrsf-rl r16", "hrsf-rl", overrides=(("robots", 16),))]
    assert exp.differences_from_paper() == ["16 robots (the paper: 8)"]
    p = tmp_path / "paper.toml"  # a file that copies the paper's numbers is still a custom grid
    p.write_text('name = "paper"\n[[rows]]\ncontroller = "hrsf-rl"\n')
    assert load_experiment(p).differences_from_paper()[0].startswith("a custom grid")


@pytest.mark.slow
def test_paper_with_two_trials_judges_no_claim(tmp_path, capsys):
    out = tmp_path / "paper"
    assert lcn(["experiment", "paper", "--trials", "2", "--ticks", "30", "--jobs", "1", "--quiet", "--out", str(out),
                "--snapshots", "1,30"]) == 0
    report = (out / "report.md").read_text()
    claims = report.split("## The paper's claims", 1)[1].split("## Figures")[0]
    lines = [ln for ln in claims.splitlines() if ln.startswith("| ") and not ln.startswith("| claim")]
    assert len(lines) == 8  # 2 LRSF coverage, 2 fastest stable, 2 largest coverage, 2 one cluster
    assert all(ln.endswith(f"| **{NOT_JUDGED}** |") for ln in lines)
    assert "2 trial(s) per row (the paper: 10); 30 ticks per trial (the paper: 10,000)" in claims
    env = report.split("## Environment", 1)[1]
    for lib in ("lcn ", "python ", "numpy ", "pymunk ", "chipmunk ", "scipy ", "python-can ", "micropython "):
        assert f"\n- {lib}" in env
    assert Path(out / "hrsf-rl_trained" / "trial-1" / "trial.json").is_file()
