"""The learners' evaluation (issue 14, item 3): ablation tables (`lcn qtable zero|random`), the rows'
roles (twin, ablation_of), the training record's seeds, the scaled arenas' densities, and
report.md's "Learners against their twins" rule on synthetic summaries and on a tiny experiment."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

import tools.report as report
from firmware import CONTROLLERS
from firmware.learner import Learner
from firmware.params import Params
from firmware.qtable import _BLOB_OK as BLOB_OK
from simhost.qtfile import write_qt
from simhost.sim import build_field
from tests.scripted import ScriptedHal
from tools.cli import main as lcn
from tools.experiment import load_experiment
from tools.qtable import random_table, zero_table
from tools.report import _stat, ablation_check, censored_time, twin_checks, twins_section, winning_metric

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "scenarios" / "experiments"
NAN = float("nan")
LEARNERS = [name for name, cls in CONTROLLERS.items() if hasattr(cls, "RL_ACTIONS")]


def one_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1 and lines[0].startswith(f"lcn {command}"), err
    assert ": error: " in lines[0], err  # "lcn qtable: error: ..." or argparse's "lcn qtable random: error: ..."
    return lines[0]


# -- ablation tables ----------------------------------------------------------------------------


def test_ablation_tables_are_deterministic_and_the_committed_ones_are_what_the_commands_write(tmp_path, capsys):
    for c in ("lrsf-gather-rl", "hrsf-pace", "lrsf-rl"):
        z, r = tmp_path / f"{c}-zero.qt", tmp_path / f"{c}-random-1.qt"
        assert lcn(["qtable", "zero", "--controller", c, "--out", str(z)]) == 0
        assert lcn(["qtable", "random", "--controller", c, "--seed", "1", "--out", str(r)]) == 0
        assert f"wrote {r} ({c}: " in capsys.readouterr().out
        for made in (z, r):
            committed = ROOT / "tables" / "ablations" / made.name  # the evaluation's (scenarios/experiments)
            assert c == "lrsf-rl" or made.read_bytes() == committed.read_bytes()
    # Pinned: the formula (SHA-256 per value), not a library's generator, makes these bytes.
    assert hashlib.sha256((tmp_path / "lrsf-rl-random-1.qt").read_bytes()).hexdigest() == (
        "ec894be14e6fb390e4ffb977c8b1a998e161cf72a98cea8abf28647750ee0936")
    a, b = random_table("lrsf-rl", 1), random_table("lrsf-rl", 2)
    assert a.values != b.values and a == random_table("lrsf-rl", 1)
    assert all(-1024 <= v <= 1024 for v in a.values) and len(set(a.values)) > 20
    narrow = random_table("hrsf-rl", 5, low=-3, high=3)
    assert set(narrow.values) <= set(range(-3, 4)) and len(set(narrow.values)) > 2
    assert zero_table("hrsf-rl").values == (0,) * 12


@pytest.mark.parametrize("controller", LEARNERS)
def test_every_learner_boots_from_its_ablation_tables(controller):
    cls = CONTROLLERS[controller]
    s, a = len(cls.RL_STATES), len(cls.RL_ACTIONS)
    for t in (zero_table(controller), random_table(controller, 3)):
        assert (t.states, t.actions) == (s, a)
        hal = ScriptedHal()
        hal.store = bytearray(t.blob())
        learner = Learner(hal, Params(), controller, s, a)
        assert learner.load_error == BLOB_OK and tuple(learner.q.values) == t.values


@pytest.mark.parametrize("argv, words", [
    (["zero", "--controller", "lrsf-hardcoded"], "'lrsf-hardcoded' does not learn (it has no Q-table)"),
    (["random", "--controller", "nope", "--seed", "1"], "invalid choice: 'nope'"),
    (["random", "--controller", "hrsf-rl", "--seed", "1", "--low", "5", "--high", "2"], "must satisfy"),
    (["random", "--controller", "hrsf-rl", "--seed", "1", "--high", "40000"], "must satisfy"),
    (["random", "--controller", "hrsf-rl", "--seed", "-1"], "--seed must be >= 0"),
])
def test_ablation_table_errors_are_one_line(tmp_path, capsys, argv, words):
    out = tmp_path / "t.qt"
    assert lcn(["qtable", *argv, "--out", str(out)]) == 2
    assert words in one_line(capsys, "qtable") and not out.exists()


# -- roles and the training record ---------------------------------------------------------------

HC = '[[rows]]\ncontroller = "hrsf-hardcoded"\n'
TABLE = str(ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt")
RL = f'[[rows]]\nlabel = "rl"\ncontroller = "hrsf-rl"\nqtable = "{TABLE}"\n'


@pytest.mark.parametrize("rows, words", [
    (HC + RL + "twin = 1\n", "'rows[1].twin' must be a string, got 1 (int)"),
    (HC + RL + 'twin = "hrsf-hard"\n', "'twin' = 'hrsf-hard' names no row; the labels are: 'hrsf-hardcoded', 'rl'"),
    (HC + RL + 'twin = "rl"\n', "'twin' names the row itself"),
    (HC + RL + 'twin = "hrsf-hardcoded"\nablation_of = "hrsf-hardcoded"\n', "has both 'twin' and 'ablation_of'"),
    (HC + RL + 'twin = "hrsf-hardcoded"\n[[rows]]\nlabel = "z"\ncontroller = "lrsf-rl"\nablation_of = "rl"\n',
     "an ablation is the same controller with another table"),
    (HC + RL + '[[rows]]\nlabel = "z"\ncontroller = "hrsf-rl"\nablation_of = "rl"\n', "'rl', which has no 'twin'"),
    (HC + RL + 'twin = "hrsf-hardcoded"\n[rows.vary]\nlearning_rate = [0.1, 0.2]\n', "cannot go with 'vary'"),
])
def test_roles_are_type_checked_and_must_name_a_fitting_row(tmp_path, capsys, rows, words):
    spec = tmp_path / "e.toml"
    spec.write_text(rows)
    out = tmp_path / "out"
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 2
    assert words in one_line(capsys, "experiment") and not out.exists()


def with_sidecar(tmp_path: Path, record: str | None) -> Path:
    """An experiment (first_seed 100, 3 trials) whose learner row boots from a copy of hrsf-rl.qt with `record`."""
    t = tmp_path / "t" / "hrsf-rl.qt"
    t.parent.mkdir()
    t.write_bytes(Path(TABLE).read_bytes())
    if record is not None:
        (t.parent / "hrsf-rl.train.json").write_text(record)
    spec = tmp_path / "e.toml"
    spec.write_text(f'first_seed = 100\ntrials = 3\nticks = 30\n{HC}[[rows]]\nlabel = "rl"\ncontroller = "hrsf-rl"\n'
                    f'qtable = "{t}"\nfrozen = true\ngreedy = true\ntwin = "hrsf-hardcoded"\n')
    return spec


def test_the_training_record_is_read_as_lcn_train_writes_it(tmp_path):
    from tools.sidecar import read_seeds

    t = tmp_path / "x.qt"
    (tmp_path / "x.train.json").write_text('{"training_seeds": "1000-1002,1005", "eval_seeds": ""}')
    rec = read_seeds(t)
    assert rec.training == (1000, 1001, 1002, 1005) and rec.evaluation == ()
    assert read_seeds(tmp_path / "x-last.qt") == rec  # NAME-last.qt shares NAME.train.json
    assert read_seeds(tmp_path / "y.qt") is None


@pytest.mark.parametrize("record, words", [
    ('{"training_seeds": [1000, 1001], "eval_seeds": "99-101"}', "its table was evaluated on seeds 100-101"),
    ('{"train_seeds": "90-130", "evaluation_seeds": []}', "its table was trained on seeds 100-102"),
    ('{"training_seeds": [1000]}', "names no evaluation seeds"),
    ('{"training_seeds": [1000], "eval_seeds": "a-b"}', "must be a list of integer seeds"),
    ("[1, 2", "is not readable JSON"),
])
def test_a_table_trained_or_evaluated_on_the_experiments_seeds_is_refused(tmp_path, capsys, record, words):
    out = tmp_path / "out"
    assert lcn(["experiment", str(with_sidecar(tmp_path, record)), "--out", str(out), "--jobs", "1", "--quiet"]) == 2
    assert words in one_line(capsys, "experiment") and not out.exists()


# -- the scaled arenas --------------------------------------------------------------------------


@pytest.mark.parametrize("robots", [8, 16, 32])
def test_the_scaled_experiments_have_the_density_they_claim(robots):
    """LRSF: robots per arena area as the paper's 8 per 900 x 900 mm; HRSF: contour length per robot
    of the orbit the field's tau_floor gives, as at 8 (measured from the field, not from the formula)."""
    names = ["learners-8"] if robots == 8 else [f"learners-lrsf-{robots}", f"learners-hrsf-{robots}"]
    seen = set()
    for name in names:
        exp = load_experiment(EXPERIMENTS / f"{name}.toml")
        assert (exp.first_seed, exp.trials, exp.ticks) == (100, 30, 10_000)
        for row in exp.rows:
            sc = exp.scenario(row, exp.first_seed)
            assert sc.robots == robots and sc.coverage_radius_mm == 75
            w, h = sc.arena_width_mm, sc.arena_height_mm
            assert w == h
            if row.controller.startswith("lrsf"):
                seen.add("lrsf")
                assert robots / (w * h) == pytest.approx(8 / 900.0**2, rel=1e-3)
            else:
                seen.add("hrsf")
                field = build_field(sc)
                tau = field.wall_band_max(float(sc.coverage_radius_mm))
                rs = np.arange(0.0, w / 2, 0.5)
                radius = rs[np.argmax(field.reading(w / 2 + rs, np.full_like(rs, h / 2)) < tau)]
                assert 2 * math.pi * radius / robots == pytest.approx(2 * math.pi * 377 / 8, rel=0.01)
                assert w / sc.field.resolution == pytest.approx(900 / 64, rel=0.01)  # the cone's cell size
    assert seen == {"lrsf", "hrsf"}


# -- the rule on synthetic summaries --------------------------------------------------------------

TICKS = 10_000


def spread(centre: float, width: float, n: int = 30) -> list[float]:
    return list(np.linspace(centre - width, centre + width, n))


def row(label: str, one: int = 30, union: float = 0.99, overlap: float = 0.01, aabb=None, ts=None, n: int = 30) -> dict:
    """A row's summary as tools.report.aggregate makes it (the keys the rule reads)."""
    best = 141_372.0
    return {"label": label, "trials": n, "ended_one_cluster": one, "best_union_mm2": best,
            "final": {"union_largest": _stat(spread(union * best, 500, n)),
                      "max_overlap": _stat(spread(overlap, 0.001, n)),
                      "aabb_largest": _stat(spread(200_000, 5_000, n) if aabb is None else aabb),
                      "clusters": _stat([1.0] * n), "lcn_ratio": _stat([union] * n)},
            "time_to_one_cluster": _stat(spread(2_500, 200, n)),
            "time_to_stable_cluster": _stat(spread(3_000, 200, n) if ts is None else ts)}


def passes(learner: dict, twin: dict) -> list[bool]:
    return [ok for _, ok, _ in twin_checks(learner, twin, TICKS)]


def test_each_criterion_passes_and_fails_on_its_own():
    twin = row("hc")
    good = row("rl", ts=spread(2_000, 200))  # a third faster, the rest as good
    assert passes(good, twin) == [True, True, True, True]
    assert passes(row("rl", one=29, ts=spread(2_000, 200)), twin) == [False, True, True, True]
    assert passes(row("rl", union=0.965, ts=spread(2_000, 200)), twin) == [True, False, True, True]
    assert passes(row("rl", overlap=0.025, ts=spread(2_000, 200)), twin) == [True, True, False, True]
    assert passes(row("rl"), twin) == [True, True, True, False]  # as fast, as large


def test_d_needs_the_margin_and_intervals_apart_on_one_of_its_two_metrics():
    twin = row("hc")
    assert passes(row("rl", ts=spread(2_300, 100)), twin)[3] is False  # 23% shorter: not 25%
    # 33% shorter, but over 5 trials each the intervals overlap (2,000 +- 1,130 against 3,000 +- 750).
    assert passes(row("rl", ts=spread(2_000, 1_500, 5), n=5), row("hc", ts=spread(3_000, 1_000, 5), n=5))[3] is False
    assert passes(row("rl", aabb=spread(225_000, 5_000)), twin)[3] is True  # 12.5% larger, apart
    assert passes(row("rl", aabb=spread(215_000, 5_000)), twin)[3] is False  # 7.5%: not 10%
    assert passes(row("rl", aabb=spread(225_000, 30_000, 5), n=5), row("hc", n=5, aabb=spread(200_000, 5_000, 5)))[
        3] is False  # 12.5% larger, but over 5 trials the intervals overlap
    assert passes(row("rl", aabb=spread(225_000, 5_000, 2), n=2), row("hc", n=2))[3] is False  # n<3: no interval


def test_a_row_is_never_faster_for_failing_more_often():
    # Stable in 10 of 30 trials, fast when it is; the twin stable in all 30 at 3,000.
    rare = row("rl", ts=[1_000.0] * 10 + [NAN] * 20)
    assert censored_time(rare, TICKS)["mean"] == pytest.approx((10 * 1_000 + 20 * TICKS) / 30)
    assert passes(rare, row("hc"))[3] is False
    name, _, nums = twin_checks(rare, row("hc"), TICKS)[3]
    assert "never = 10,000" in nums and "longer" in nums


def test_an_ablation_is_clearly_worse_by_fisher_or_on_the_winning_metric_only():
    twin = row("hc")
    trained = row("rl", ts=spread(2_000, 200))
    assert winning_metric(trained, twin, TICKS) == "time"
    assert winning_metric(row("rl", aabb=spread(230_000, 5_000)), twin, TICKS) == "aabb"
    ok, nums = ablation_check(row("zero", one=20, ts=spread(2_000, 200)), trained, twin, TICKS)
    assert ok and "one cluster 20/30 vs 30/30" in nums  # Fisher decides: 20 of 30 against 30 of 30
    assert ablation_check(row("zero", one=28, ts=spread(2_000, 200)), trained, twin, TICKS)[0] is False  # p ~ 0.25
    assert ablation_check(row("zero", ts=spread(3_000, 200)), trained, twin, TICKS)[0] is True  # slower, apart
    assert ablation_check(row("zero", ts=spread(2_030, 200)), trained, twin, TICKS)[0] is False  # overlapping
    # Worse on a metric that is not the trained row's winning one does not count.
    assert ablation_check(row("zero", ts=spread(2_000, 200), aabb=spread(100_000, 5_000)), trained, twin,
                          TICKS)[0] is False


class FakeExp:
    """What twins_section reads of an experiment."""

    def __init__(self, rows, first_seed: int = 100, trials: int = 30, ticks: int = TICKS) -> None:
        self.rows, self.first_seed, self.trials, self.ticks = rows, first_seed, trials, ticks

    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.trials)


def test_the_section_judges_only_the_test_seeds_at_ten_thousand_ticks():
    from tools.experiment import Row

    rows = [Row("hc", "hrsf-hardcoded"), Row("rl", "hrsf-rl", qtable=TABLE, twin="hc"),
            Row("zero", "hrsf-rl", qtable="hrsf-rl-zero.qt", ablation_of="rl")]
    sums = {"hc": row("hc"), "rl": row("rl", ts=spread(2_000, 200)), "zero": row("zero", one=10)}
    text = "\n".join(twins_section(FakeExp(rows), sums))
    assert "the test seeds." in text and "no verdict counts" not in text and "(at these numbers" not in text
    assert "| rl | hc | all of (a)-(d) | 4 of 4 pass | **pass** |" in text
    assert "| zero | rl | clearly worse than the trained row |" in text and text.count("**pass**") == 6
    assert "`hrsf-rl.qt` (rows `rl`) has no training record (hrsf-rl.train.json)" in text
    other = "\n".join(twins_section(FakeExp(rows, first_seed=0, trials=10), sums))
    assert "not the test seeds (100-129)" in other and "**pass**" not in other
    assert ("| rl | hc | all of (a)-(d) | 4 of 4 pass | not judged: not the evaluation's set-up "
            "(at these numbers: pass) |") in other


@pytest.mark.slow
def test_a_tiny_experiment_with_roles_writes_the_section(tmp_path, capsys, monkeypatch):
    spec = with_sidecar(tmp_path, '{"training_seeds": "1000-1019", "eval_seeds": [200, 201]}')
    zero = write_qt(tmp_path / "hrsf-rl-zero.qt", zero_table("hrsf-rl"))
    spec.write_text(spec.read_text() + '[[rows]]\nlabel = "zero"\ncontroller = "hrsf-rl"\nqtable = "'
                    + str(zero) + '"\nfrozen = true\nablation_of = "rl"\n')
    monkeypatch.setattr(report, "TEST_SEEDS", range(100, 103))  # judged: this tiny run plays the evaluation
    monkeypatch.setattr(report, "EVAL_TICKS", 30)
    out = tmp_path / "out"
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet", "--snapshots", "1,30"]) == 0
    text = (out / "report.md").read_text()
    section = text.split("## Learners against their twins", 1)[1].split("## Figures")[0]
    assert "THE RULE. " in section and "the test seeds." in section
    assert "was trained on seeds 1000-1019 and evaluated on 200-201 (its `hrsf-rl.train.json`)" in section
    verdicts = [ln for ln in section.splitlines() if ln.startswith("| rl | hrsf-hardcoded |")]
    assert len(verdicts) == 5 and all(ln.endswith(("| **pass** |", "| **fail** |")) for ln in verdicts)
    # The numbers are the trials' own: (a) from the summaries.
    ones = [sum(json.loads((out / slug / f"trial-{s}" / "summary.json").read_text())["final"]["clusters"] == 1
                for s in (100, 101, 102)) for slug in ("rl", "hrsf-hardcoded")]
    assert f"| (a) ended as one cluster >= twin | {ones[0]}/3 vs {ones[1]}/3 |" in section
    assert "| zero | rl | clearly worse than the trained row |" in section
    table = section.split("These rows", 1)[1]
    assert [ln.split(" | ")[0] for ln in table.splitlines() if ln.startswith("| ") and "---" not in ln][1:] == [
        "| hrsf-hardcoded", "| rl", "| zero"]
