"""`lcn experiment`: the CI computation, resuming, and a small experiment end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tools.cli import main as lcn
from tools.experiment import Row, load_experiment, paper_experiment
from tools.stats import mean_ci

EXPERIMENT = """
name = "tiny"
trials = 2
ticks = 300
[[rows]]
controller = "lrsf-hardcoded"
[[rows]]
label = "lrsf-rl"
controller = "lrsf-rl"
"""


def test_ci_against_a_hand_worked_case():
    # 1, 2, 3, 4: mean 2.5, s = sqrt(5/3) = 1.2910, t(0.95; 3 dof) = 2.3534 -> 2.3534 * 1.2910 / 2 = 1.5191.
    mean, half, n = mean_ci(np.array([[1.0], [2.0], [3.0], [4.0]]))
    assert mean[0] == 2.5 and n[0] == 4
    assert half[0] == pytest.approx(2.353363 * math.sqrt(5 / 3) / 2, rel=1e-6)
    # A trial that never got there (NaN) is left out; one value has no interval.
    mean, half, n = mean_ci(np.array([[10.0, np.nan], [20.0, 7.0]]))
    assert list(n) == [2, 1] and mean[1] == 7.0 and math.isnan(half[1])
    assert half[0] == pytest.approx(6.313752 * math.sqrt(50) / math.sqrt(2), rel=1e-6)


def test_paper_experiment_rows():
    exp = paper_experiment()
    labels = [r.label for r in exp.rows]
    assert labels == ["lrsf-hardcoded", "lrsf-rl", "hrsf-hardcoded", "hrsf-rl", "lrsf-rl trained", "hrsf-rl trained"]
    assert exp.trials == 10 and exp.ticks == 10_000
    assert all(Path(r.qtable).is_file() for r in exp.rows if r.qtable)


def test_vary_expands_rows_and_bad_keys_are_refused(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('trials = 1\nticks = 10\n[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nlearning_rate = [0.05, 0.2]\n')
    exp = load_experiment(p)
    assert [r.label for r in exp.rows] == ["hrsf-rl learning_rate=0.05", "hrsf-rl learning_rate=0.2"]
    assert exp.scenario(exp.rows[1], 0).learning_rate == 0.2
    p.write_text('[[rows]]\ncontroller = "hrsf-rl"\ncolour = "red"\n')
    assert lcn(["experiment", str(p)]) == 2


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("exp")
    spec = d / "tiny.toml"
    spec.write_text(EXPERIMENT)
    out = d / "out"
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "2", "--quiet", "--snapshots", "1,150,300"]) == 0
    return spec, out


@pytest.mark.slow
def test_small_experiment_writes_trials_aggregates_figures_and_report(tiny):
    spec, out = tiny
    for row in ("lrsf-hardcoded", "lrsf-rl"):
        for seed in (0, 1):
            assert (out / row / f"trial-{seed}" / "summary.json").is_file()
        agg = (out / row / "aggregate.csv").read_text().splitlines()
        assert agg[0].startswith("tick,clusters_mean,clusters_ci90,aabb_largest_mean")
        assert len(agg) == 1 + 31  # ticks 0, 10, ..., 300
    # A custom grid of LRSF rows: one over-time figure (not the paper's names), no HRSF one, no "all" repeating it.
    assert sorted(p.name for p in (out / "figures").glob("*.png") if not p.name.startswith("snapshots-")) == ["lrsf.png"]
    for name in ("lrsf.png", "snapshots-lrsf-hardcoded.png", "snapshots-lrsf-rl.png"):
        with Image.open(out / "figures" / name) as im:
            assert im.size[0] > 600 and im.size[1] > 300
    report = (out / "report.md").read_text()
    # The table's numbers are the trials' own: recompute one from the summaries.
    finals = [json.loads((out / "lrsf-hardcoded" / f"trial-{s}" / "summary.json").read_text())["final"] for s in (0, 1)]
    mean_aabb = sum(f["aabb_largest"] for f in finals) / 2
    results = report.split("## Results", 1)[1]
    row = next(line for line in results.splitlines() if line.startswith("| lrsf-hardcoded |"))
    assert f"{mean_aabb:,.0f}" in row
    assert "Physical bound on the union area: N pi r_c^2 = 141,372" in report
    claims = report.split("## The paper's claims", 1)[1].split("## Figures")[0]
    line = next(ln for ln in claims.splitlines() if ln.startswith("| LRSF coverage"))
    rl_aabb = sum(json.loads((out / "lrsf-rl" / f"trial-{s}" / "summary.json").read_text())["final"]["aabb_largest"]
                  for s in (0, 1)) / 2
    assert f"{rl_aabb:,.0f}" in line and f"{mean_aabb:,.0f}" in line
    assert line.endswith("| **not judged: not the paper's set-up** |")  # 2 trials, a custom grid
    assert "(n<3)" in line and "±" not in line  # two trials: the means only, no interval
    assert "fastest to a stable cluster" not in claims or "| RL-LRSF" in claims
    assert "Welch's t-test" in claims and "## Environment" in report and "- pymunk " in report
    assert "![lrsf](figures/lrsf.png)" in report
    assert "| lrsf-hardcoded | lrsf-hardcoded | quadrants, nearest |" in report and "wait_ticks = 600" in report


@pytest.mark.slow
def test_rerun_skips_complete_trials_and_redoes_a_half_written_one(tiny, capsys):
    spec, out = tiny
    d = paper_experiment().trial_dir(out, Row("lrsf-rl", "lrsf-rl"), 1)
    before = json.loads((d / "summary.json").read_text())["trace_sha256"]
    (d / "summary.json").write_text('{"ticks": 300')  # interrupted mid-write
    (d.with_name("trial-0.partial")).mkdir()  # a worker's leftover
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "ran 1, skipped 3 complete" in printed
    assert json.loads((d / "summary.json").read_text())["trace_sha256"] == before  # same seed, same result


@pytest.mark.slow
def test_results_do_not_depend_on_jobs(tiny, tmp_path):
    spec, out = tiny
    other = tmp_path / "one-job"
    assert lcn(["experiment", str(spec), "--out", str(other), "--jobs", "1", "--quiet"]) == 0
    for row in ("lrsf-hardcoded", "lrsf-rl"):
        for s in (0, 1):
            a = json.loads((out / row / f"trial-{s}" / "summary.json").read_text())["trace_sha256"]
            b = json.loads((other / row / f"trial-{s}" / "summary.json").read_text())["trace_sha256"]
            assert a == b


def test_a_trials_files_are_made_in_memory_as_lcn_run_writes_them(tmp_path):
    """A worker's files (made in memory, no folder) are the bytes `lcn run` writes into its
    folder, with trial.json beside them."""
    from simhost.scenario import Scenario
    from simhost.sim import Simulation
    from tools.experiment import trial_files
    from tools.run import write_outputs

    sc = Scenario().with_overrides(ticks=30)
    sim = Simulation(sc)
    result = sim.run(record_every=10)
    write_outputs(tmp_path, result, sim, png=False)
    files = trial_files((sc, None, "", "", 10, {"record_every": 10}), result)
    assert files.pop("trial.json") == b'{\n  "record_every": 10\n}\n'
    assert files == {p.name: p.read_bytes() for p in sorted(tmp_path.iterdir())}
    assert list(files) == sorted(files) and files["metrics.csv"].startswith(b"tick,clusters,") and b"\r\n30," in files["metrics.csv"]


def _worker_facts(_: int) -> tuple:
    import os
    import sys

    from simhost.firmware_path import loaded

    return os.environ.get("OPENBLAS_NUM_THREADS"), loaded(), "tools.experiment" in sys.modules


@pytest.mark.slow
def test_the_pools_workers_start_with_one_blas_thread_the_same_path_and_the_server_stops(monkeypatch):
    """The pool's workers (forked from the fork server on Linux, else spawned) see WORKER_ENV and
    load the firmware path this process chose; this process's environment is left as it was, and
    the fork server is gone after the pool (its CPU then counts as this process's children's)."""
    import os
    from multiprocessing import forkserver

    from simhost.firmware_path import loaded
    from tools import experiment

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    ctx = experiment._pool_context()
    with experiment._worker_env(), experiment._server_stopped(ctx), ctx.Pool(2) as pool:
        facts = pool.map(_worker_facts, [0, 1])
    assert facts == [("1", loaded(), True)] * 2
    assert "OPENBLAS_NUM_THREADS" not in os.environ
    if ctx.get_start_method() == "forkserver":
        assert forkserver._forkserver._forkserver_pid is None
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")  # the user's own setting is kept
    with experiment._worker_env():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "2"


@pytest.mark.slow
def test_run_gif_is_an_animation(tmp_path):
    out = tmp_path / "g"
    assert lcn(["run", "--ticks", "60", "--gif", "--no-png", "--quiet", "--out", str(out)]) == 0
    with Image.open(out / "run.gif") as im:
        assert im.n_frames == 7  # ticks 0, 10, ..., 60
