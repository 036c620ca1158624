"""`lcn train --jobs N` and `--scheduler local:N`: the rates' chains split over workers give the
one-process run's .qt files and training CSV byte for byte, under one progress bar; bad values
are one line."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from simhost.scenario import Scenario
from tools.cli import main as lcn
from tools.train import plan_tasks

TRAIN = ["train", "--controller", "hrsf-rl", "--episodes", "2", "--ticks", "150", "--seed", "7",
         "--learning-rates", "0.1,0.5"]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_the_rates_are_dealt_out_so_every_worker_has_a_chain():
    sc = Scenario()
    tasks = plan_tasks(sc, 3, [0.1, 0.2, 0.3, 0.4, 0.5], True, 2)
    assert [t.rates for t in tasks] == [(0.1, 0.3, 0.5), (0.2, 0.4)]
    assert [t.positions for t in tasks] == [(0, 2, 4), (1, 3)]
    assert {t.kind for t in tasks} == {"chains"}
    assert len(plan_tasks(sc, 3, [0.1, 0.2], True, 16)) == 2  # never more tasks than rates
    assert [t.rates for t in plan_tasks(sc, 3, [0.1, 0.2], True, 1)] == [(0.1, 0.2)]


@pytest.mark.parametrize("extra, says", [
    (["--jobs", "0"], "--jobs must be an integer 1..1,024, got 0"),
    (["--scheduler", "10.0.0.5:8786"], "--scheduler takes tcp://HOST:PORT"),
    (["--scheduler", "local:2", "--scheduler-timeout", "0"], "--scheduler-timeout must be 0..3600 seconds"),
])
def test_bad_jobs_and_scheduler_values_are_one_line_before_anything_runs(tmp_path, capsys, extra, says):
    out = tmp_path / "t" / "hrsf-rl.qt"
    assert lcn([*TRAIN, "--out", str(out), *extra]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("lcn train: error: ") and says in err[0], err
    assert not out.parent.exists()


@pytest.mark.slow
def test_a_pool_and_a_local_cluster_write_the_one_process_runs_files(tmp_path, monkeypatch, capsys):
    runs = {"one": ["--jobs", "1"], "pool": ["--jobs", "2"], "dask": ["--scheduler", "local:2"]}
    bars = {}
    for name, extra in runs.items():
        bar = _Tty()
        monkeypatch.setattr(sys, "stderr", bar)
        assert lcn([*TRAIN, "--out", str(tmp_path / name / "hrsf-rl.qt"), *extra]) == 0
        monkeypatch.undo()
        bars[name] = bar.getvalue().split("\r")
    one = _files(tmp_path / "one")
    assert sorted(one) == ["hrsf-rl-lr0.1.qt", "hrsf-rl-lr0.5.qt", "hrsf-rl.qt", "hrsf-rl.train.json",
                           "hrsf-rl.training.csv"]
    assert one["hrsf-rl-lr0.1.qt"] != one["hrsf-rl-lr0.5.qt"]  # the comparison below could fail
    assert _files(tmp_path / "pool") == one
    assert _files(tmp_path / "dask") == one
    out = capsys.readouterr().out
    assert "ran on 1 job\n" in out and "ran on 2 job(s)" in out and "ran on Dask local:2 (2 worker(s)" in out
    for name, lines in bars.items():  # one bar over all the rates' ticks, nothing counted twice
        assert " 600/600 ticks 100.0%" in lines[-1], (name, lines[-1])
        assert all(int(ln.split("] ")[1].split("/")[0]) <= 600 for ln in lines if "] " in ln), name


@pytest.mark.slow
def test_a_worker_of_another_version_is_refused_before_any_episode_runs(old_worker, tmp_path, capsys):
    out = tmp_path / "t" / "hrsf-rl.qt"
    assert lcn([*TRAIN, "--out", str(out), "--scheduler", old_worker.address]) == 2
    got = capsys.readouterr()
    err = [ln for ln in got.err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("lcn train: error: worker tcp://127.0.0.1:"), err
    assert "runs numpy 0.0.1 (here " in err[0] and "install the same lock there" in err[0], err
    assert "episode" not in got.out and not out.parent.exists()  # no episode ran, nothing was written
