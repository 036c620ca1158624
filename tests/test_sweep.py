"""`lcn sweep`: the file format (lists, ranges, product and axes grids), its one-line refusals, the
size check, and a tiny grid end to end (files, table values from the trials, resume, the hash of
`lcn run`)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from hal.errors import LcnError
from tools.cli import main as lcn
from tools.options import SWEEP_ASK_TRIALS
from tools.sweep import expand, load_sweep
from tools.sweep_report import MAX_LINES, lines_for


def sweep(tmp_path: Path, text: str):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_sweep(p)


def test_ranges_include_stop_when_a_step_lands_on_it():
    assert expand("discount", {"start": 0.5, "stop": 0.9, "step": 0.2}, "f") == [0.5, 0.7, 0.9]
    assert expand("discount", {"start": 0.5, "stop": 0.95, "step": 0.2}, "f") == [0.5, 0.7, 0.9]
    assert expand("learning_rate", {"start": 0.1, "stop": 0.3, "step": 0.1}, "f") == [0.1, 0.2, 0.3]  # not 0.30000000000000004
    assert expand("epsilon", {"start": 0, "stop": 0.2, "count": 3}, "f") == [0.0, 0.1, 0.2]
    assert expand("robots", {"start": 4, "stop": 10, "count": 4}, "f") == [4, 6, 8, 10]
    assert expand("robots", {"start": 4, "stop": 10, "step": 4}, "f") == [4, 8]
    assert expand("controller", ["hrsf-rl", "lrsf-rl"], "f") == ["hrsf-rl", "lrsf-rl"]


def test_product_and_axes_grids(tmp_path):
    sw = sweep(tmp_path, 'controller = "hrsf-rl"\nseeds = 2\n[sweep]\nlearning_rate = [0.05, 0.2]\nrobots = [6, 8, 10]\n')
    assert sw.trials == 12 and [p.label for p in sw.points][:2] == ["learning_rate=0.05 robots=6", "learning_rate=0.05 robots=8"]
    sc = sw.exp.scenario(sw.points[-1], 1)
    assert (sc.learning_rate, sc.robots, sc.controller, sc.seed) == (0.2, 10, "hrsf-rl", 1)
    # Axes: one key at a time, the others at the base (learning_rate 0.1, robots 8); the base point
    # (robots = 8 on the robots axis) is one point.
    sw = sweep(tmp_path, 'controller = "hrsf-rl"\ngrid = "axes"\n[sweep]\nlearning_rate = [0.05, 0.1]\nrobots = [6, 8]\n')
    assert [p.label for p in sw.points] == ["learning_rate=0.05 robots=8", "learning_rate=0.1 robots=8",
                                            "learning_rate=0.1 robots=6"]
    assert sw.base == {"learning_rate": 0.1, "robots": 8}
    lines, _ = lines_for(sw, "robots")
    assert [sorted(g) for _, g in lines] == [[6, 8]]  # only the robots axis (learning_rate at the base)


def test_a_point_keeps_its_folder_when_values_are_added(tmp_path):
    a = sweep(tmp_path, "[sweep]\nrobots = [6, 8]\n")
    b = sweep(tmp_path, "[sweep]\nrobots = [4, 6, 8]\n")
    assert {p.slug for p in a.points} < {p.slug for p in b.points}
    long = sweep(tmp_path, 'controller = "hrsf-rl"\n[sweep]\nlearning_rate = [0.05]\ndiscount = [0.5]\nepsilon = [0.05]\n'
                 'decision_ticks = [30]\ncoverage_radius_mm = [70]\nrobots = [6]\n')
    assert len(long.points[0].slug) <= 60


def test_figure_lines_pool_many_combinations(tmp_path):
    sw = sweep(tmp_path, "[sweep]\nrobots = [6, 8]\nwait_ticks = {start = 100, stop = 800, step = 100}\n")
    lines, how = lines_for(sw, "robots")  # 8 combinations of wait_ticks: more than the palette
    assert MAX_LINES < 8 and len(lines) == 1 and "pooled" in how and len(lines[0][1][6]) == 8
    lines, how = lines_for(sw, "wait_ticks")
    assert len(lines) == 2 and how == "one line per combination of robots"


@pytest.mark.parametrize("text, words", [
    ("[sweep]\nlearnin_rate = [0.1]\n", "unknown key 'sweep.learnin_rate'; allowed here"),
    ("colour = 1\n[sweep]\nrobots = [4]\n", "unknown key 'colour'"),
    ("[sweep]\n", "no [sweep] table"),
    ("[sweep]\nrobots = []\n", "'sweep.robots' is an empty list"),
    ("[sweep]\nrobots = {start = 8, stop = 4, step = 1}\n", "'sweep.robots' is an empty range"),
    ("[sweep]\nrobots = {start = 4, stop = 8}\n", "exactly one of step and count"),
    ("[sweep]\nrobots = {start = 4, stop = 8, cnt = 2}\n", "unknown range key 'cnt'"),
    ("[sweep]\nrobots = {start = 4, stop = 10, count = 3, step = 1}\n", "exactly one of step and count"),
    ("[sweep]\nrobots = {start = 4, stop = 9, count = 3}\n", "not whole"),
    ("[sweep]\nrobots = {start = 4, stop = 8, step = 0}\n", "step must be above 0"),
    ("[sweep]\nrobots = [4, 4]\n", "holds 4 twice"),
    ("[sweep]\nrobots = [4, \"8\"]\n", "'sweep.robots' must hold integers"),
    ("[sweep]\nrobots = [4, 100000]\n", "'sweep.robots' value 100000: 'robots': 100000 robots"),
    ("controller = \"hrsf-rl\"\n[sweep]\nlearning_rate = [0.5, 1.5]\n", "'sweep.learning_rate' value 1.5: 'learning.learning_rate'"),
    ("[sweep]\ntracker = [0, 2]\n", "'sweep.tracker' value 2: 'params.tracker' must be 0..1"),
    ("[sweep]\ncontroller = [\"hrsf\"]\n", "'sweep.controller' holds 'hrsf'"),
    ("[sweep]\ncontroller = {start = 1, stop = 2, step = 1}\n", "list of controller names"),
    ("[sweep]\nlearning_rate = [0.1, 0.2]\ncontroller = [\"hrsf-rl\", \"hrsf-hardcoded\"]\n",
     "hrsf-hardcoded does not learn"),
    ("frozen = true\n[sweep]\ncontroller = [\"hrsf-rl\", \"hrsf-hardcoded\"]\n", "'sweep.controller' value 'hrsf-hardcoded'"),
    ("[params]\ntracker = 0\n[sweep]\ntracker = [0, 1]\n", "'tracker' is both fixed and in [sweep]"),
    ("[params]\ntracker = 3\n[sweep]\nrobots = [4]\n", "the base point (hrsf-hardcoded): 'params.tracker'"),
    ("qtable = \"t.qt\"\n[sweep]\ncontroller = [\"hrsf-rl\"]\n", "cannot go with 'sweep.controller'"),
    ("grid = \"all\"\n[sweep]\nrobots = [4]\n", "'grid' must be \"product\""),
    ("seeds = 0\n[sweep]\nrobots = [4]\n", "'seeds' must be an integer 1..10,000"),
    ("seeds = 1000\n[sweep]\nrobots = {start = 2, stop = 200, step = 1}\nwait_ticks = {start = 1, stop = 10, step = 1}\n",
     "more than 1,000,000 one sweep can plan"),
])
def test_bad_files_are_one_line_naming_the_key(tmp_path, capsys, text, words):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(LcnError) as exc:
        load_sweep(p)
    assert words in str(exc.value)
    assert lcn(["sweep", str(p), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"lcn sweep: error: {p}") and "Traceback" not in err


def test_size_is_printed_and_a_large_sweep_needs_yes(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(f"seeds = {SWEEP_ASK_TRIALS // 2 + 1}\n[sweep]\nrobots = [6, 8]\n")
    out = tmp_path / "out"
    assert lcn(["sweep", str(p), "--out", str(out)]) == 2
    got = capsys.readouterr()
    assert f"= {2 * (SWEEP_ASK_TRIALS // 2 + 1):,} trials" in got.out and "rerun with --yes" in got.err
    assert not out.exists()  # nothing run, nothing written
    assert lcn(["sweep", str(p), "--out", str(out), "--dry-run", "--seeds", "2"]) == 0
    got = capsys.readouterr().out
    assert "2 points (product of robots 2) x 2 seeds = 4 trials" in got and "robots_6/" in got and not out.exists()


SMALL = """
name = "small"
controller = "hrsf-hardcoded"
seeds = 3
ticks = 200
[sweep]
robots = [6, 8]
coverage_radius_mm = { start = 60, stop = 75, step = 15 }
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    spec = d / "small.toml"
    spec.write_text(SMALL)
    out = d / "out"
    assert lcn(["sweep", str(spec), "--out", str(out), "--jobs", "2", "--quiet"]) == 0
    return spec, out


@pytest.mark.slow
def test_small_sweep_writes_table_figures_and_values_of_the_trials(small):
    spec, out = small
    assert (out / "sweep.md").is_file()
    for key in ("robots", "coverage_radius_mm"):
        assert (out / "figures" / f"sweep-{key}.png").stat().st_size > 10_000
    with (out / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["robots"], r["coverage_radius_mm"]) for r in rows] == [("6", "60"), ("6", "75"), ("8", "60"), ("8", "75")]
    for r in rows:
        s = [json.loads((out / r["folder"] / f"trial-{seed}" / "summary.json").read_text()) for seed in range(3)]
        assert all(x["robots"] == int(r["robots"]) for x in s) and r["n"] == "3"
        assert int(r["ended_one_cluster"]) == sum(x["final"]["clusters"] == 1 for x in s)
        union = [x["final"]["union_largest"] / x["best_union_mm2"] for x in s]
        assert float(r["union_over_bound_mean"]) == pytest.approx(sum(union) / 3, rel=1e-5)
        overlap = [x["final"]["max_overlap"] for x in s]
        assert float(r["max_overlap_mean"]) == pytest.approx(sum(overlap) / 3, rel=1e-5)
        stable = [x["time_to_stable_cluster"] for x in s if x["time_to_stable_cluster"] is not None]
        assert int(r["time_to_stable_n"]) == len(stable)
    md = (out / "sweep.md").read_text()
    assert "| 8 | 75 | 3 |" in md and "![sweep-robots](figures/sweep-robots.png)" in md


@pytest.mark.slow
def test_resume_skips_complete_trials_and_redoes_a_missing_one(small, capsys):
    spec, out = small
    capsys.readouterr()
    assert lcn(["sweep", str(spec), "--out", str(out), "--quiet"]) == 0
    assert "ran 0, skipped 12 complete" in capsys.readouterr().out
    (out / "robots_8_coverage_radius_mm_60" / "trial-2" / "summary.json").unlink()
    assert lcn(["sweep", str(spec), "--out", str(out), "--quiet"]) == 0
    assert "ran 1, skipped 11 complete" in capsys.readouterr().out


@pytest.mark.slow
def test_a_sweep_trial_is_the_same_run_as_lcn_run(small, tmp_path):
    spec, out = small
    assert lcn(["run", "--controller", "hrsf-hardcoded", "--robots", "6", "--coverage-radius", "75", "--seed", "1",
                "--ticks", "200", "--no-png", "--quiet", "--out", str(tmp_path / "run")]) == 0
    alone = json.loads((tmp_path / "run" / "summary.json").read_text())["trace_sha256"]
    swept = json.loads((out / "robots_6_coverage_radius_mm_75" / "trial-1" / "summary.json").read_text())["trace_sha256"]
    assert swept == alone


def test_a_bad_scheduler_is_refused_before_the_sweep_runs(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(SMALL)
    assert lcn(["sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "local:0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "local:0" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_sweep_on_a_local_dask_cluster_redoes_a_trial_as_the_pool_made_it(small, tmp_path, capsys):
    spec, out = small
    trial = out / "robots_6_coverage_radius_mm_75" / "trial-1"
    want = json.loads((trial / "summary.json").read_text())["trace_sha256"]
    copy = tmp_path / "out"
    import shutil

    shutil.copytree(out, copy)
    (copy / trial.relative_to(out) / "summary.json").unlink()
    capsys.readouterr()
    assert lcn(["sweep", str(spec), "--out", str(copy), "--quiet", "--scheduler", "local:1"]) == 0
    got = capsys.readouterr().out
    assert "ran 1, skipped 11 complete" in got and "Dask local:1" in got
    assert json.loads((copy / trial.relative_to(out) / "summary.json").read_text())["trace_sha256"] == want
