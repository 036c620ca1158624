"""`lcn bench`: it runs, its JSON has the documented shape, and its numbers are consistent.

No timing thresholds here: how fast a machine is is for the bench to say, not for a test.
"""

from __future__ import annotations

import json
import math

import pytest

from tools import bench, cli

STAGES = ("sensors", "firmware", "physics", "metrics")


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    assert cli.main(["bench", "--quick", "--json", str(out)]) == 0
    return json.loads(out.read_text())


@pytest.mark.slow
def test_quick_json_on_stdout_has_the_schema(capsys):
    assert cli.main(["bench", "--quick", "--no-experiment", "--json", "-"]) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)  # stdout is the JSON alone; the table went to stderr
    assert "closed loop" in err and "robots" in err
    assert set(data) >= {"closed_loop", "hil", "peak_rss_mb", "machine", "experiment"}
    assert data["experiment"] is None  # --no-experiment
    assert [row["robots"] for row in data["closed_loop"]] == list(bench.QUICK_ROBOTS)
    for row in data["closed_loop"]:
        assert set(row) >= {"robots", "ticks_per_s", "robot_steps_per_s", "bare_pymunk_ticks_per_s", "split_s"}
        assert set(row["split_s"]) == set(STAGES)
    assert set(data["hil"]) >= {"virtual_frames_per_s", "socketcand_frames_per_s"}
    assert set(data["machine"]) >= {"cpu", "cores", "python", "numpy", "pymunk"}


@pytest.mark.slow
def test_numbers_are_positive_and_the_split_fits_in_the_wall_time(quick):
    assert quick["peak_rss_mb"] > 0
    for row in quick["closed_loop"]:
        n, ticks = row["robots"], row["ticks"]
        assert row["ticks_per_s"] > 0 and row["bare_pymunk_ticks_per_s"] > 0
        assert row["robot_steps_per_s"] == pytest.approx(n * row["ticks_per_s"], rel=1e-3)
        assert row["ticks_per_s"] == pytest.approx(ticks / row["wall_s"], rel=1e-3)
        assert all(row["split_s"][k] > 0 for k in STAGES)
        assert sum(row["split_s"].values()) <= row["wall_s"] + 1e-6
        assert 0.0 <= row["gc_s"] <= row["wall_s"]
        assert row["faults"] == 0
        assert row["arena_mm"] == pytest.approx(900.0 * math.sqrt(n / 8), abs=0.1)


@pytest.mark.slow
def test_hil_rates_come_from_lockstep_runs(quick):
    hil = quick["hil"]
    assert hil["robots"] == 8 and hil["ticks"] == bench.QUICK_HIL_TICKS
    # A lockstep tick moves at least SYNC + 8 x (FLOOR, POSE, TRACK, DRIVE) frames: the rate is
    # a real count over a real run, not a placeholder.
    for key in ("virtual_frames_per_s", "socketcand_frames_per_s"):
        assert hil[key] > 0


@pytest.mark.slow
def test_experiment_timing_runs_the_four_controllers_at_one_and_two_jobs(quick):
    exp = quick["experiment"]
    assert exp["rows"] == ["lrsf-hardcoded", "lrsf-rl", "hrsf-hardcoded", "hrsf-rl"]
    assert (exp["trials"], exp["ticks"], exp["robots"]) == (bench.QUICK_EXPERIMENT_TRIALS, bench.QUICK_EXPERIMENT_TICKS, 8)
    assert set(exp["wall_s"]) == {"1", "2"} and all(w > 0 for w in exp["wall_s"].values())
    # --quick is far too short to measure a speed-up: none is given, and the note says why.
    assert exp["wall_s"]["1"] < bench.MIN_SPEEDUP_S
    assert exp["speedup"] == {} and "speed-up not given" in exp["speedup_note"]


def test_the_table_gives_a_speedup_only_when_measured(quick):
    result = dict(quick)
    text = bench.table(result)
    assert "speed-up not given" in text and "(x" not in text.split("experiment paper")[1]
    result["experiment"] = dict(quick["experiment"], wall_s={"1": 40.0, "2": 25.0}, speedup={"1": 1.0, "2": 1.6},
                                speedup_note=None)
    line = [ln for ln in bench.table(result).splitlines() if ln.startswith("experiment paper")][0]
    assert "1 job(s) 40.0 s (x1.00); 2 job(s) 25.0 s (x1.60)" in line and "not given" not in line


@pytest.mark.slow
def test_options_sizes_ticks_and_repeat(capsys):
    assert cli.main(["bench", "--robots", "3,5", "--ticks", "7,9", "--repeat", "2", "--no-experiment", "--json", "-"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["closed_loop"]
    assert [(r["robots"], r["ticks"], r["repeat"], len(r["wall_s_all"])) for r in rows] == [(3, 7, 2, 2), (5, 9, 2, 2)]


@pytest.mark.parametrize("argv, message", [
    (["--robots", "8,x"], "--robots"),
    (["--robots", "0"], "--robots"),
    (["--ticks", "-3"], "--ticks"),
])
def test_bad_options_are_refused_by_the_parser(argv, message, capsys):
    assert cli.main(["bench", *argv]) == 2
    assert message in capsys.readouterr().err


def test_mismatched_ticks_and_bad_repeat_are_one_line_errors(capsys):
    assert cli.main(["bench", "--robots", "8,64", "--ticks", "1,2,3"]) == 2
    assert capsys.readouterr().err.startswith("lcn bench: error: --ticks gives 3 values for 2 sizes")
    assert cli.main(["bench", "--quick", "--repeat", "0"]) == 2
    assert "--repeat must be >= 1" in capsys.readouterr().err


def test_scaled_scenario_keeps_the_papers_density():
    for n in (8, 64, 512, 4096):
        sc = bench.scaled_scenario(n, 10)
        assert sc.robots == n and sc.controller == "hrsf-hardcoded"
        assert n / (sc.arena_width_mm * sc.arena_height_mm) == pytest.approx(8 / 900.0**2)


@pytest.mark.slow
def test_the_json_records_the_versions_it_was_measured_with(quick):
    p = quick["provenance"]
    import pymunk

    assert p["pymunk"] == pymunk.version and p["numpy"] and p["python"] and "micropython" in p
    assert "git_commit" in p


def test_a_failure_mid_bench_keeps_the_sizes_already_measured(tmp_path, monkeypatch, capsys):
    from hal.errors import LinkError

    real = bench.bench_size

    def failing(n, t, repeat, tick):
        if n == 64:
            raise LinkError("node 3 went silent (test)")
        return real(n, t, repeat, tick)

    monkeypatch.setattr(bench, "bench_size", failing)
    out = tmp_path / "b.json"
    assert cli.main(["bench", "--quick", "--no-experiment", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "lcn bench: error: node 3 went silent (test)" in err
    data = json.loads(out.read_text())
    assert [row["robots"] for row in data["closed_loop"]] == [8] and data["error"] == "node 3 went silent (test)"


@pytest.mark.slow
def test_the_whole_paper_experiment_is_timed_batched_beside_the_one_at_a_time_figure(quick):
    exp = quick["experiment"]
    b = exp["batched"]
    assert len(b["rows"]) == 6 and b["rows"][:4] == exp["rows"] and b["batch"] == bench_options().BATCH_TRIALS
    assert set(b["wall_s"]) == set(b["robot_steps_per_s"]) == {"1", "2"}
    steps = 6 * exp["trials"] * exp["ticks"] * exp["robots"]
    for j, w in b["wall_s"].items():  # the rate is the work over the wall time, not a separate figure
        assert math.isclose(b["robot_steps_per_s"][j], steps / w, rel_tol=1e-3, abs_tol=1)
    text = bench.table(quick)
    assert "one trial at a time (--batch 1)" in text and f"stepped together (--batch {b['batch']})" in text


def bench_options():
    from tools import options

    return options


@pytest.mark.slow
def test_dask_is_timed_beside_the_pool_at_one_and_two_workers_with_a_projection(quick):
    d = quick["dask"]
    assert d["trials"] == 6 * bench.QUICK_EXPERIMENT_TRIALS and d["ticks"] == bench.QUICK_EXPERIMENT_TICKS
    assert set(d["workers"]) == {"1", "2"}
    for w, row in d["workers"].items():
        for engine in ("pool", "dask"):
            r = row[engine]
            assert r["wall_s"] > 0 and math.isclose(r["trials_per_hour"], 3600 * d["trials"] / r["wall_s"], rel_tol=0.01)
        assert row["dask_over_pool_wall"] > 0 and row["dask_over_pool_cpu"] > 0
    assert d["task_cost"]["tasks"] == bench.QUICK_DASK_NOOP_TASKS and d["task_cost"]["wall_s_per_task"] > 0
    proj = d["projection_trials_per_hour"]
    assert set(proj) == {str(w) for w in bench.PROJECTED_WORKERS}
    assert proj["16"] <= proj["64"] <= proj["256"]  # more workers never fewer trials, up to the client's bound
    text = bench.table(quick)
    assert "experiment paper through Dask" in text and "projected trials/h: 16 workers" in text
