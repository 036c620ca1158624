"""`lcn train`, `lcn qtable show` and `lcn run --qtable/--frozen/--verbose`."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from simhost.qtfile import QTableFile, read_qt, write_qt
from tools.cli import main as lcn


def run_lcn(*args: str, cwd=None):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    out = d / "hrsf-rl.qt"
    code = lcn(["train", "--controller", "hrsf-rl", "--episodes", "3", "--ticks", "300", "--seed", "5",
                "--learning-rates", "0.1,0.5", "--out", str(out), "--quiet"])
    assert code == 0
    return d


def test_train_writes_the_best_table_one_per_rate_and_training_csv(trained, capsys):
    t = read_qt(trained / "hrsf-rl.qt", "hrsf-rl", 4, 3)
    assert any(t.values)  # it learned something
    assert (trained / "hrsf-rl-lr0.1.qt").is_file() and (trained / "hrsf-rl-lr0.5.qt").is_file()
    assert not (trained / "training.csv").exists()  # named after the table: another table's log stays
    rows = list(csv.DictReader((trained / "hrsf-rl.training.csv").open()))
    assert list(rows[0]) == ["learning_rate", "episode", "seed", "mean_reward", "ticks_to_one_cluster",
                             "final_lcn_ratio"]
    assert [(r["learning_rate"][:3], r["episode"], r["seed"]) for r in rows] == [
        ("0.1", "0", "5"), ("0.1", "1", "6"), ("0.1", "2", "7"), ("0.5", "0", "5"), ("0.5", "1", "6"), ("0.5", "2", "7")]
    assert all(-1.5 < float(r["mean_reward"]) < 1.5 for r in rows)


def test_qtable_show_prints_states_actions_values_and_greedy_choice(trained, capsys):
    assert lcn(["qtable", "show", str(trained / "hrsf-rl.qt")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("hrsf-rl: 4 states x 3 actions")
    for word in ("alone", "overlap>2/3", "keep", "speed-up", "stop", "greedy"):
        assert word in out
    lines = out.strip().splitlines()
    assert lines[6].startswith("training record ") and lines[6].endswith("hrsf-rl.train.json:")  # tools.train_files
    assert all(ln.startswith("  ") for ln in lines[7:])


def test_run_from_a_trained_table_frozen_keeps_it_unchanged(trained, tmp_path, capsys):
    out = tmp_path / "run"
    assert lcn(["run", "--controller", "hrsf-rl", "--ticks", "200", "--qtable", str(trained / "hrsf-rl.qt"),
                "--frozen", "--verbose", "--no-png", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "controller state" in printed and "Q-table 24 B" in printed
    start = read_qt(trained / "hrsf-rl.qt")
    for k in range(8):
        assert read_qt(out / "qtables" / f"robot-{k}.qt").values == start.values
    assert "frozen = true" in (out / "scenario.toml").read_text()


def test_run_learning_online_changes_each_robots_own_table(trained, tmp_path):
    out = tmp_path / "online"
    assert lcn(["run", "--controller", "hrsf-rl", "--ticks", "400", "--qtable", str(trained / "hrsf-rl.qt"),
                "--no-png", "--quiet", "--out", str(out)]) == 0
    tables = [read_qt(out / "qtables" / f"robot-{k}.qt").values for k in range(8)]
    assert any(t != read_qt(trained / "hrsf-rl.qt").values for t in tables)
    assert len(set(tables)) > 1  # one table per robot: they learned apart


@pytest.mark.slow
def test_a_table_that_does_not_fit_is_refused_in_one_line_and_nothing_runs(trained, tmp_path):
    """One rule for a table that does not fit its controller (corrupt, another controller's):
    refused, exit 2, as lcn bridge and lcn export do; the run does not go on from a default table."""
    bad = tmp_path / "bad.qt"
    bad.write_bytes((trained / "hrsf-rl.qt").read_bytes()[:-3])  # truncated
    other = write_qt(tmp_path / "l.qt", QTableFile("lrsf-rl", 4, 8, tuple(range(32))))
    for table, words in ((bad, "Q-table refused"), (other, "another controller")):
        res = run_lcn("run", "--controller", "hrsf-rl", "--ticks", "50", "--qtable", str(table), "--no-png",
                      "--out", str(tmp_path / "r"))
        assert res.returncode == 2, res.stderr
        assert res.stderr.count("\n") == 1 and res.stderr.startswith("lcn run: error:") and "Traceback" not in res.stderr
        assert words in res.stderr, res.stderr
        assert not (tmp_path / "r").exists()


def test_train_writes_under_runs_by_default_and_two_tables_keep_their_logs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert lcn(["train", "--controller", "hrsf-rl", "--episodes", "1", "--ticks", "30", "--quiet"]) == 0
    folder = tmp_path / "runs" / "train-hrsf-rl"
    one = ["-last.qt", ".curve.csv", ".curve.png", ".qt", ".train.json", ".training.csv"]  # tools.train's files
    assert sorted(p.name for p in folder.iterdir()) == [f"hrsf-rl{s}" for s in one]
    assert not (tmp_path / "tables").exists()
    assert lcn(["train", "--controller", "lrsf-rl", "--episodes", "1", "--ticks", "30", "--quiet",
                "--out", str(folder / "lrsf-rl.qt")]) == 0
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"{c}{s}" for c in ("hrsf-rl", "lrsf-rl") for s in one]


@pytest.mark.slow
def test_qtable_errors_are_one_line(tmp_path):
    res = run_lcn("run", "--controller", "hrsf-hardcoded", "--qtable", str(tmp_path / "x.qt"))
    assert res.returncode == 2 and "is for the learning controllers" in res.stderr and "Traceback" not in res.stderr
    res = run_lcn("qtable", "show", str(tmp_path / "missing.qt"))
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "does not exist" in res.stderr
    res = run_lcn("train", "--controller", "hrsf-rl", "--episodes", "0", "--out", str(tmp_path / "t.qt"))
    assert res.returncode == 2 and "episodes" in res.stderr
    res = run_lcn("train", "--controller", "hrsf-rl", "--out", str(tmp_path / "t.txt"))
    assert res.returncode == 2 and ".qt" in res.stderr


def test_learning_parameters_are_scenario_keys(tmp_path):
    sc = tmp_path / "rl.toml"
    sc.write_text('controller = "lrsf-rl"\n[learning]\nlearning_rate = 0.3\ndiscount = 0.8\nepsilon = 0.05\n'
                  'decision_ticks = 30\n')
    out = tmp_path / "o"
    assert lcn(["run", "--scenario", str(sc), "--ticks", "60", "--no-png", "--quiet", "--out", str(out)]) == 0
    text = (out / "scenario.toml").read_text()
    for line in ("learning_rate = 0.3", "discount = 0.8", "epsilon = 0.05", "decision_ticks = 30"):
        assert line in text
    sc.write_text("[learning]\ndiscount = 1.5\n")
    res = run_lcn("run", "--scenario", str(sc))
    assert res.returncode == 2 and "learning.discount" in res.stderr
