"""`lcn experiment` under bad input: wrong types and values, clashing or escaping row labels,
refused Q-tables, a second experiment into the same folder, and trials made for another scenario.

Each case asserts the one-line error, exit code 2 and that nothing else was touched."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import tools.experiment as experiment
from simhost.scenario import Scenario
from tools.cli import main as lcn
from tools.experiment import LOCK_NAME, TRIAL_KEY, ExperimentError, Row, slug_of

ROOT = Path(__file__).resolve().parents[1]
ROW = '[[rows]]\ncontroller = "lrsf-hardcoded"\n'


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lcn experiment: error: "), err
    return lines[0]


def refused(tmp_path: Path, capsys, text: str) -> str:
    """Run an experiment file made of `text`; it must be refused in one line, with nothing written."""
    spec = tmp_path / "e.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 2
    assert not out.exists()
    return one_line_error(capsys)


@pytest.mark.parametrize("text, words", [
    ('trials = "abc"\n' + ROW, ["'trials' must be an integer", "'abc'"]),
    ("trials = 0\n" + ROW, ["'trials' must be an integer 1..10,000", "got 0"]),
    ("trials = -3\n" + ROW, ["'trials'", "got -3"]),
    ("trials = true\n" + ROW, ["'trials' must be an integer", "True"]),
    ("record_every = 0\n" + ROW, ["'record_every'", "got 0"]),
    ("ticks = 1.5\n" + ROW, ["'ticks' must be an integer"]),
    ("rows = [1]\n", ["'rows[0]' must be a table", "got 1"]),
    ('rows = "lrsf-rl"\n', ["'rows' must be"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nlearning_rate = ["0.1"]\n',
     ["'rows[0].vary.learning_rate' must hold numbers", "'0.1' (str)"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nrobots = [8, 2.5]\n', ["vary.robots' must hold integers", "2.5"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nlearning_rate = 0.1\n', ["vary.learning_rate' must be a non-empty list"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nlearning_rate = []\n', ["must be a non-empty list"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nspeed = [1]\n', ["unknown key 'rows[0].vary.speed'"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\nfrozen = "no"\n', ["'rows[0].frozen' must be true or false", "'no'"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\nlabel = 3\n', ["'rows[0].label' must be a string"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.vary]\nlearning_rate = [5.0]\n',
     ["row 'hrsf-rl learning_rate=5.0'", "'learning.learning_rate' must be", "5.0"]),
    ('[[rows]]\ncontroller = "hrsf-hardcoded"\nqtable = "x.qt"\n', ["'rows[0].qtable' needs a learning controller"]),
    ("trials = 2\n", ["no [[rows]]"]),
    (ROW + "[rows.params]\ntrackr = 0\n", ["unknown key 'rows[0].params.trackr'", "allowed here:", "tracker"]),
    (ROW + "[rows.params]\ntracker = true\n", ["'rows[0].params.tracker' must be an integer", "True"]),
    (ROW + "[rows.params]\ntracker = 2\n", ["row 'lrsf-hardcoded'", "'params.tracker' must be 0..1", "got 2"]),
    (ROW + "[rows.radio]\nloss = 1.5\n", ["row 'lrsf-hardcoded'", "'radio.loss' must be", "1.5"]),
    (ROW + '[rows.radio]\nloss = "a"\n', ["'rows[0].radio.loss' must be a number", "'a'"]),
    (ROW + "[rows.radio]\nlatency = 1\n", ["unknown key 'rows[0].radio.latency'", "latency_ticks"]),
    (ROW + "[rows.vary]\ntracker = [0, 0.5]\n", ["'rows[0].vary.tracker' must hold integers", "0.5"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.learning]\ndecision = 300\n',
     ["unknown key 'rows[0].learning.decision'", "decision_ticks"]),
    ('[[rows]]\ncontroller = "hrsf-rl"\n[rows.learning]\ndecision_ticks = 0\n',
     ["row 'hrsf-rl'", "decision_ticks", "got 0"]),
    (ROW + "[rows.vary]\nradio_loss = [0.1, -0.1]\n", ["row 'lrsf-hardcoded radio_loss=-0.1'", "'radio.loss'"]),
])
def test_bad_experiment_files_are_one_line_errors(tmp_path, capsys, text, words):
    line = refused(tmp_path, capsys, text)
    assert str(tmp_path / "e.toml") in line
    for w in words:
        assert w in line


def test_cli_counts_are_checked(tmp_path, capsys):
    spec = tmp_path / "e.toml"
    spec.write_text(ROW)
    for flag, value in (("--trials", "0"), ("--trials", "-3"), ("--ticks", "0"), ("--jobs", "0")):
        assert lcn(["experiment", str(spec), flag, value, "--out", str(tmp_path / "out")]) == 2
        assert f"{flag} must be an integer" in one_line_error(capsys)
    assert not (tmp_path / "out").exists()


def test_slugs_are_safe_folder_names():
    for label in ("..", ".", "a/../../b", "/etc", "C:\\x", ".hidden", "Ünïcode row", "a b", "x" * 300):
        s = slug_of(label)
        assert s == "" or (set(s) <= set("abcdefghijklmnopqrstuvwxyz0123456789._-") and not s.startswith(".")
                           and s not in (".", "..") and len(s) <= 80)
    assert slug_of("..") == "" and slug_of("a/../../b") == "a_.._.._b" and slug_of("hrsf-rl trained") == "hrsf-rl_trained"


def test_rows_whose_folders_collide_are_refused_naming_both(tmp_path, capsys):
    line = refused(tmp_path, capsys, '[[rows]]\ncontroller = "lrsf-rl"\nlabel = "a b"\n'
                                     '[[rows]]\ncontroller = "hrsf-rl"\nlabel = "a/b"\n')
    assert "rows 'a b' and 'a/b' would share the folder 'a_b'" in line
    line = refused(tmp_path, capsys, '[[rows]]\ncontroller = "lrsf-rl"\nlabel = "Same"\n'
                                     '[[rows]]\ncontroller = "hrsf-rl"\nlabel = "same"\n')
    assert "'Same' and 'same'" in line  # one folder on a case-insensitive disk
    assert "report uses" in refused(tmp_path, capsys, '[[rows]]\ncontroller = "lrsf-rl"\nlabel = "figures"\n')


def test_a_dot_dot_label_never_leaves_out_nor_deletes_a_sibling(tmp_path, capsys):
    sibling = tmp_path / "trial-0"  # what out/../trial-0 named before
    sibling.mkdir()
    (sibling / "keep.txt").write_text("mine")
    line = refused(tmp_path, capsys, '[[rows]]\ncontroller = "lrsf-rl"\nlabel = ".."\n')
    assert "row label '..' gives no folder name" in line
    assert (sibling / "keep.txt").read_text() == "mine"
    with pytest.raises(ExperimentError, match="not inside --out"):  # the last guard before any rmtree
        experiment._inside(tmp_path / "out", tmp_path / "out" / ".." / "trial-0")


@pytest.mark.parametrize("content, words", [
    (b"not a table", ["Q-table refused"]),
    (None, ["does not exist"]),
    ("other", ["Q-table refused", "'hrsf-rl'"]),  # another controller's table
])
def test_a_refused_q_table_fails_the_row_and_nothing_runs(tmp_path, capsys, content, words):
    qt = tmp_path / "t.qt"
    if content == "other":
        qt.write_bytes((ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt").read_bytes())
    elif content is not None:
        qt.write_bytes(content)
    line = refused(tmp_path, capsys, 'trials = 1\nticks = 10\n[[rows]]\ncontroller = "lrsf-rl"\n'
                                     'label = "lrsf-rl trained"\nqtable = "t.qt"\n')
    assert "row 'lrsf-rl trained': " in line and "nothing was run" in line
    for w in words:
        assert w in line


def test_a_rows_params_and_radio_go_over_the_base_scenarios(tmp_path):
    (tmp_path / "base.toml").write_text("[params]\nwait_ticks = 600\ntracker = 1\n[radio]\nlatency_ticks = 2\n")
    spec = tmp_path / "e.toml"
    spec.write_text('scenario = "base.toml"\n' + ROW
                    + '[[rows]]\nlabel = "messages"\ncontroller = "lrsf-hardcoded"\n[rows.params]\ntracker = 0\n'
                    '[rows.radio]\nlatency_ticks = 0\n[rows.vary]\nradio_loss = [0.0, 0.3]\n')
    exp = experiment.load_experiment(spec)
    assert [r.label for r in exp.rows] == ["lrsf-hardcoded", "messages radio_loss=0.0", "messages radio_loss=0.3"]
    plain, *talk = (exp.scenario(r, 0) for r in exp.rows)
    assert dict(plain.params) == {"wait_ticks": 600, "tracker": 1} and plain.radio_latency_ticks == 2
    for sc, loss in zip(talk, (0.0, 0.3)):
        # the row's tracker replaces the base's; the base's other params stay
        assert dict(sc.params) == {"wait_ticks": 600, "tracker": 0}
        assert (sc.radio_loss, sc.radio_latency_ticks) == (loss, 0)
        assert sc.firmware_params(0).tracker == 0
    # a trial's key covers them: the three rows' trials can never be mistaken for each other
    keys = {experiment.trial_key(exp.scenario(r, 0), None, 10)["scenario_sha256"] for r in exp.rows}
    assert len(keys) == 3


def test_a_rows_learning_table_sets_the_period_a_table_was_trained_with(tmp_path):
    spec = tmp_path / "e.toml"
    spec.write_text('[[rows]]\ncontroller = "hrsf-hardcoded"\n[[rows]]\nlabel = "pace"\ncontroller = "hrsf-pace"\n'
                    'twin = "hrsf-hardcoded"\n[rows.learning]\ndecision_ticks = 300\ndiscount = 0.5\n')
    exp = experiment.load_experiment(spec)
    hard, pace = (exp.scenario(r, 0) for r in exp.rows)
    assert (pace.decision_ticks, pace.discount) == (300, 0.5)
    assert (hard.decision_ticks, hard.discount) == (Scenario().decision_ticks, Scenario().discount)
    assert pace.firmware_params(0).decision_ticks == 300


# -- one experiment per --out ------------------------------------------------------------------

TINY = 'name = "tiny"\ntrials = 2\nticks = 30\nscenario = "base.toml"\n[[rows]]\ncontroller = "lrsf-hardcoded"\n'


@pytest.fixture
def tiny(tmp_path):
    (tmp_path / "base.toml").write_text("[params]\nwait_ticks = 600\n")
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    return spec, tmp_path / "out"


def run_tiny(spec: Path, out: Path) -> int:
    return lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet", "--snapshots", "1,30"])


def snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_a_second_experiment_into_a_busy_out_is_refused(tiny, capsys):
    spec, out = tiny
    assert run_tiny(spec, out) == 0
    assert not (out / LOCK_NAME).exists()  # removed at the end
    capsys.readouterr()
    (out / LOCK_NAME).write_text(f"{os.getpid()}\n")  # a live experiment holds it
    before = snapshot(out)
    (spec.parent / "base.toml").write_text("[params]\nwait_ticks = 300\n")  # it would redo every trial
    assert run_tiny(spec, out) == 2
    line = one_line_error(capsys)
    assert f"is in use by another lcn experiment (pid {os.getpid()}" in line and LOCK_NAME in line
    assert snapshot(out) == before  # the first experiment's files, its lock included, untouched


@pytest.mark.slow
def test_a_stale_lock_is_taken_over_with_a_warning(tiny, capsys):
    spec, out = tiny
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    out.mkdir()
    (out / LOCK_NAME).write_text(dead.stdout)
    assert run_tiny(spec, out) == 0
    err = capsys.readouterr().err
    assert f"warning: {str(out / LOCK_NAME)!r} was left by pid {int(dead.stdout)}, which no longer runs" in err
    assert not (out / LOCK_NAME).exists()


def test_the_lock_is_removed_when_the_experiment_fails(tiny, capsys, monkeypatch):
    spec, out = tiny

    def broken(job):
        raise ExperimentError("a trial failed")

    monkeypatch.setattr(experiment, "_run_batch", broken)
    assert run_tiny(spec, out) == 2
    assert "a trial failed" in one_line_error(capsys)
    assert not (out / LOCK_NAME).exists()


# -- resuming -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_trial_is_reused_only_for_the_same_scenario(tiny, capsys):
    spec, out = tiny
    assert run_tiny(spec, out) == 0
    d = out / "lrsf-hardcoded" / "trial-1"
    key = json.loads((d / TRIAL_KEY).read_text())
    # The recorded hash is the one of the resolved scenario the trial folder holds.
    assert key["scenario_sha256"] == hashlib.sha256((d / "scenario.toml").read_bytes()).hexdigest()
    assert key["qtable_sha256"] is None and key["record_every"] == 10
    capsys.readouterr()
    assert run_tiny(spec, out) == 0
    assert "ran 0, skipped 2 complete" in capsys.readouterr().out

    (spec.parent / "base.toml").write_text("[params]\nwait_ticks = 300\n")  # same label, another scenario
    assert run_tiny(spec, out) == 0
    assert "ran 2 (2 redone: made for another scenario, Q-table or record_every), skipped 0" in capsys.readouterr().out
    assert "wait_ticks = 300" in (d / "scenario.toml").read_text()
    assert "2 of the 2 were redone" in (out / "report.md").read_text()

    (d / TRIAL_KEY).unlink()  # a trial from before trial.json: its scenario cannot be told, so it is redone
    assert run_tiny(spec, out) == 0
    assert "ran 1 (1 redone" in capsys.readouterr().out
    summary = json.loads((out / "lrsf-hardcoded" / "summary.json").read_text())
    assert summary["provenance"]["pymunk"] and "git_commit" in summary["provenance"]


@pytest.mark.slow
def test_changing_the_q_table_redoes_the_trained_row(tmp_path, capsys):
    qt = tmp_path / "t.qt"
    qt.write_bytes((ROOT / "tables" / "lrsf-rl" / "lrsf-rl.qt").read_bytes())
    spec = tmp_path / "e.toml"
    spec.write_text('trials = 1\nticks = 20\n[[rows]]\ncontroller = "lrsf-rl"\nlabel = "trained"\nqtable = "t.qt"\n')
    out = tmp_path / "out"
    args = ["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet", "--snapshots", "1"]
    assert lcn(args) == 0
    key = json.loads((out / "trained" / "trial-0" / TRIAL_KEY).read_text())
    assert key["qtable_sha256"] == hashlib.sha256(qt.read_bytes()).hexdigest()
    # report.md's set-up names the row's field and table, with the SHA-256 its trials booted from
    setup = (out / "report.md").read_text().split("## Set-up", 1)[1].split("## Results")[0]
    assert f"| trained | lrsf-rl | quadrants, nearest | `t.qt` (trained by lcn train) | `{key['qtable_sha256']}` |" in setup
    from simhost.qtfile import QTableFile, read_qt, write_qt

    t = read_qt(qt)
    write_qt(qt, QTableFile(t.controller, t.states, t.actions, tuple(v // 2 for v in t.values)))
    capsys.readouterr()
    assert lcn(args) == 0
    assert "ran 1 (1 redone" in capsys.readouterr().out


def test_row_is_a_safe_folder_even_built_by_hand():
    with pytest.raises(ExperimentError, match="share the folder"):
        experiment.Experiment("x", [Row("a b", "lrsf-rl"), Row("a/b", "lrsf-rl")])
