"""`lcn train` in rounds: schedules per episode, the rounds' merge, held-out evaluation choosing the
best table, the curve and the sidecar, resume after an interruption or a kill, the seeds rule;
the same files whatever --jobs or --scheduler; bad input one line."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hal.errors import InitError
import tools.train_files as train_files
from simhost.qtfile import read_qt, sha256_hex
from simhost.rounds import EpisodeSpec, best_evaluation, held_out_score, merge_tables
from simhost.scenario import Scenario
from simhost.schedule import Schedule, ScheduleError
from simhost.training import train
from tools.cli import main as lcn
from tools.options import check_disjoint_seeds, parse_seeds, seeds_text
from tools.train import plan_episodes, plan_evaluation

ROOT = Path(__file__).resolve().parents[1]
#: 4 episodes in rounds of 2, evaluated after 2 and 4 on 4 held-out seeds, both schedules.
ROUNDS = ["train", "--controller", "hrsf-rl", "--episodes", "4", "--ticks", "150", "--seed", "7",
          "--episodes-per-round", "2", "--eval-every", "2", "--eval-seeds", "200-203",
          "--epsilon", "0.3:0.05", "--learning-rate-schedule", "0.3:0.1:exp", "--quiet"]
FILES = ["hrsf-rl-last.qt", "hrsf-rl.curve.csv", "hrsf-rl.curve.png", "hrsf-rl.qt", "hrsf-rl.train.json",
         "hrsf-rl.training.csv"]


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def _one_error(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("lcn train: error: "), err
    return err[0]


# -- the pieces -------------------------------------------------------------------------------


def test_schedules_give_each_episode_its_value():
    assert Schedule.parse("0.3:0.05", "--epsilon").values(6) == [0.3, 0.25, 0.2, 0.15, 0.1, 0.05]
    exp = Schedule.parse("0.4:0.1:exp", "--epsilon").values(3)
    assert exp == [0.4, 0.2, 0.1]  # the same ratio from episode to episode
    assert Schedule.parse("0.2", "--epsilon").values(3) == [0.2, 0.2, 0.2]
    assert Schedule.parse("0.3:0.05", "--epsilon").values(1) == [0.3]
    assert Schedule.parse("0.3:0.1:exp", "x").text() == "0.3:0.1:exp" and Schedule.constant(0.1).text() == "0.1"
    for bad in ("", "a:b", "0.3:0.1:cubic", "1.5", "0.1:0.2:exp:4", "nan"):
        with pytest.raises(ScheduleError, match="--epsilon takes START"):
            Schedule.parse(bad, "--epsilon")
    with pytest.raises(ScheduleError, match="needs both ends above 0"):
        Schedule.parse("0.3:0:exp", "--epsilon")
    with pytest.raises(ScheduleError):
        Schedule.parse("0:0.1", "--learning-rate-schedule", lo_open=True)  # a learning rate is above 0


def test_a_round_merges_to_start_plus_the_mean_delta_rounded_half_away_from_zero():
    start = (0, 10, -10, 32760, -32760, 5)
    ends = [(1, 11, -11, 32767, -32768, 5), (2, 12, -12, 32767, -32768, 6)]
    # deltas (1,2) -> 1.5 -> 2; (1,2) -> 2; (-1,-2) -> -2; saturated both ways; (0, 1) -> 0.5 -> 1
    assert merge_tables(start, ends) == (2, 12, -12, 32767, -32768, 6)
    assert merge_tables(start, [ends[0]]) == ends[0]  # a round of one episode is the chain
    assert merge_tables(start, ends[::-1]) == merge_tables(start, ends)  # no order in it
    assert merge_tables((0,), [(1,), (0,), (0,)]) == (0,)  # 1/3 rounds to 0


def test_episodes_and_seeds_are_dealt_out_in_order():
    sc = Scenario(controller="hrsf-rl")
    specs = [EpisodeSpec(e, 7 + e, 0.1, 0.1) for e in range(5)]
    tasks = plan_episodes(sc, None, specs, 2)
    assert [t.kind for t in tasks] == ["episodes"] * 2
    assert [[s.index for s in t.specs] for t in tasks] == [[0, 2, 4], [1, 3]]
    assert [t.positions for t in tasks] == [(0, 2, 4), (1, 3)]
    ev = plan_evaluation(sc, (0,) * 12, [200, 201, 202], 8)
    assert [t.seeds for t in ev] == [(200,), (201,), (202,)] and {t.kind for t in ev} == {"evaluation"}


def test_the_held_out_score_puts_one_cluster_first_then_union_then_time():
    a = {"one_cluster": 0.5, "union_over_bound": 0.99, "time_to_stable": 100.0}
    b = {"one_cluster": 0.6, "union_over_bound": 0.50, "time_to_stable": 9000.0}
    c = {"one_cluster": 0.6, "union_over_bound": 0.50, "time_to_stable": 8000.0}
    assert held_out_score(b) > held_out_score(a) and held_out_score(c) > held_out_score(b)
    assert best_evaluation([a, b, c]) == 2 and best_evaluation([a, b, b]) == 1  # the earliest on a tie


def test_best_by_speed_counts_the_union_only_up_to_97_percent_then_the_faster_table_wins():
    # hrsf-pace's run of tables/hrsf-pace: the 144-episode table (99.2%, 1,842 ticks) against the
    # 240-episode one (99.4%, 3,161 ticks), both 20/20 one cluster
    fast = {"one_cluster": 1.0, "union_over_bound": 0.992, "time_to_stable": 1842.0}
    wide = {"one_cluster": 1.0, "union_over_bound": 0.994, "time_to_stable": 3161.0}
    thin = {"one_cluster": 1.0, "union_over_bound": 0.960, "time_to_stable": 900.0}
    assert best_evaluation([fast, wide]) == 1 and best_evaluation([fast, wide], "speed") == 0
    assert best_evaluation([thin, fast], "speed") == 1  # under 97% the union still decides
    lonely = {"one_cluster": 0.95, "union_over_bound": 0.99, "time_to_stable": 500.0}
    assert best_evaluation([lonely, wide], "speed") == 1  # one cluster first, as always


def test_seeds_parse_and_must_be_disjoint():
    assert parse_seeds("200-203", "--eval-seeds") == [200, 201, 202, 203]
    assert parse_seeds("5,7-9", "--eval-seeds") == [5, 7, 8, 9] and seeds_text([5, 7, 8, 9]) == "5,7-9"
    for bad in ("", "a-b", "9-3", "1,1", "-3", "1-"):
        with pytest.raises(InitError, match="--eval-seeds takes seeds"):
            parse_seeds(bad, "--eval-seeds")
    with pytest.raises(InitError, match=r"the training seeds \(1000-1019\) and the test seeds \(1010-1012\) share "
                                        r"seed 1010 and 2 more"):
        check_disjoint_seeds({"the training seeds": range(1000, 1020), "the test seeds": [1010, 1011, 1012]})


@pytest.mark.parametrize("extra, says", [
    (["--seed", "1000", "--eval-seeds", "1002-1005"],
     "the training seeds (1000-1003) and --eval-seeds (1002-1005) share seed 1002 and 1 more"),
    (["--eval-seeds", "120-125"], "--eval-seeds (120-125) and the test seeds (100-129) share seed 120"),
    (["--seed", "110"], "the training seeds (110-113) and the test seeds (100-129) share seed 110"),
    (["--eval-every", "3"], "--eval-every 3 must be a multiple of --episodes-per-round 2"),
    (["--episodes-per-round", "5"], "--episodes-per-round must be an integer 1..4, got 5"),
    (["--epsilon", "2"], "--epsilon takes START[:END[:linear|exp]] with values in [0, 1]"),
    (["--learning-rate-schedule", "0:0.3"], "--learning-rate-schedule takes START[:END[:linear|exp]] with values in (0, 1]"),
    (["--epsilon", "0.3:0:exp"], "an exponential schedule needs both ends above 0"),
    (["--learning-rates", "0.1"], "give either --learning-rates A or --learning-rate-schedule START:END"),
    (["--eval-seeds", "200-19"], "--eval-seeds takes seeds as A-B"),
])
def test_bad_rounds_options_are_one_line_before_anything_runs(tmp_path, capsys, extra, says):
    out = tmp_path / "t" / "hrsf-rl.qt"
    assert lcn([*ROUNDS, "--out", str(out), *extra]) == 2
    line = _one_error(capsys)
    assert says in line, line
    assert not out.parent.exists()


@pytest.mark.parametrize("extra, says", [
    (["--eval-every", "2"], "--eval-every is not for a rate sweep"),
    (["--eval-seeds", "110-112"], "--eval-seeds (110-112) and the test seeds (100-129) share seed 110"),
    (["--epsilon", "0.3:0.1"], "--epsilon START:END (a schedule) is not for a rate sweep"),
])
def test_a_rate_sweep_refuses_the_rounds_options(tmp_path, capsys, extra, says):
    out = tmp_path / "t" / "hrsf-rl.qt"
    argv = ["train", "--controller", "hrsf-rl", "--episodes", "2", "--ticks", "30", "--learning-rates", "0.1,0.2"]
    assert lcn([*argv, "--out", str(out), *extra]) == 2
    assert says in _one_error(capsys)
    assert not out.parent.exists()


# -- whole runs ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rounds") / "one"
    assert lcn([*ROUNDS, "--out", str(d / "hrsf-rl.qt"), "--jobs", "1"]) == 0
    return d


@pytest.mark.slow
def test_a_run_writes_its_files_and_the_schedules_reach_every_episode(uninterrupted):
    d = uninterrupted
    assert sorted(p.name for p in d.iterdir()) == FILES  # the checkpoint is gone once the run is done
    assert (d / "hrsf-rl.curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader((d / "hrsf-rl.curve.csv").open()))
    assert [r["episodes"] for r in rows] == ["1", "2", "3", "4"] and [r["seed"] for r in rows] == ["7", "8", "9", "10"]
    eps = Schedule(0.3, 0.05).values(4)
    lr = Schedule(0.3, 0.1, "exp").values(4)
    assert [float(r["epsilon"]) for r in rows] == pytest.approx(eps, abs=1e-6)
    assert [float(r["learning_rate"]) for r in rows] == pytest.approx(lr, abs=1e-6)
    log = list(csv.DictReader((d / "hrsf-rl.training.csv").open()))
    assert [float(r["learning_rate"]) for r in log] == pytest.approx(lr, abs=1e-6)
    assert [r["eval_union_over_bound"] != "" for r in rows] == [False, True, False, True]  # after 2 and 4
    side = json.loads((d / "hrsf-rl.train.json").read_text())
    assert side["epsilon"]["schedule"] == "0.3:0.05" and side["learning_rate"]["schedule"] == "0.3:0.1:exp"
    assert side["training_seeds"] == "7-10" and side["eval_seeds"] == "200-203" and side["test_seeds"] == "100-129"
    assert side["episodes_per_round"] == 2 and len(side["evaluations"]) == 2
    assert side["tables"]["best"]["sha256"] == sha256_hex((d / "hrsf-rl.qt").read_bytes())
    assert "scenario_toml" in side and side["provenance"]["lcn"]


@pytest.mark.slow
def test_qtable_show_prints_the_sidecar_and_says_when_there_is_none(uninterrupted, tmp_path, capsys):
    assert lcn(["qtable", "show", str(uninterrupted / "hrsf-rl-last.qt")]) == 0
    out = capsys.readouterr().out
    assert "training record " in out and "hrsf-rl.train.json" in out and "table of that run" in out
    assert "  epsilon: " in out and "0.3:0.05" in out and "  eval_seeds: 200-203" in out
    lone = tmp_path / "lone.qt"
    lone.write_bytes((uninterrupted / "hrsf-rl.qt").read_bytes())
    assert lcn(["qtable", "show", str(lone)]) == 0
    assert "no training record: lone.train.json is not beside it" in capsys.readouterr().out
    other = tmp_path / "other.qt"  # a sidecar that describes another table says so
    other.write_bytes((ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt").read_bytes())
    (tmp_path / "other.train.json").write_text((uninterrupted / "hrsf-rl.train.json").read_text())
    assert lcn(["qtable", "show", str(other)]) == 0
    assert "does NOT describe this table" in capsys.readouterr().out


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.slow
def test_a_pool_and_a_local_cluster_write_the_one_process_runs_files_under_one_bar(uninterrupted, tmp_path, capsys,
                                                                                   monkeypatch):
    one = _files(uninterrupted)
    loud = [a for a in ROUNDS if a != "--quiet"]
    total = (4 + 2 * 4) * 150  # 4 episodes and 2 evaluations on 4 seeds, 150 ticks each
    for name, extra in {"pool": ["--jobs", "2"], "dask": ["--scheduler", "local:2"]}.items():
        bar = _Tty()
        monkeypatch.setattr(sys, "stderr", bar)
        assert lcn([*loud, "--out", str(tmp_path / name / "hrsf-rl.qt"), *extra]) == 0
        monkeypatch.undo()
        assert _files(tmp_path / name) == one, name
        lines = bar.getvalue().split("\r")
        assert f" {total}/{total} ticks 100.0%" in lines[-1], (name, lines[-1])
        counts = [int(ln.split("] ")[1].split("/")[0]) for ln in lines if "] " in ln]
        assert max(counts) == counts[-1] == total, name  # training and evaluation, nothing counted twice
    out = capsys.readouterr().out
    assert "ran on 2 job(s)" in out and "ran on Dask local:2 (2 worker(s)" in out


def _interrupt_after(monkeypatch, saves: int) -> None:
    """Ctrl-C right after the `saves`-th checkpoint is written."""
    real = train_files.Checkpoint.save
    count = [0]

    def save(self) -> None:
        real(self)
        count[0] += 1
        if count[0] == saves:
            raise KeyboardInterrupt

    monkeypatch.setattr(train_files.Checkpoint, "save", save)


@pytest.mark.slow
def test_an_interrupted_run_resumes_to_the_uninterrupted_files_and_refuses_another_config(
        uninterrupted, tmp_path, monkeypatch, capsys):
    out = tmp_path / "r" / "hrsf-rl.qt"
    for saves in (2, 1):  # after the first round's evaluation, then after the next round
        _interrupt_after(monkeypatch, saves)
        assert lcn([*ROUNDS, "--out", str(out), "--jobs", "1"]) == 130
        monkeypatch.undo()
        line = _one_error(capsys)
        assert "interrupted after" in line and "hrsf-rl.checkpoint keeps them" in line and "run the same command" in line
        assert (tmp_path / "r" / "hrsf-rl.checkpoint" / "state.json").is_file()
    assert not out.exists()
    # another configuration while the checkpoint is there: one line, nothing changed
    state = (tmp_path / "r" / "hrsf-rl.checkpoint" / "state.json").read_bytes()
    assert lcn([*ROUNDS, "--out", str(out), "--epsilon", "0.2"]) == 2
    line = _one_error(capsys)
    assert 'epsilon "0.3:0.05" (this command: "0.2")' in line and "rerun that command to finish it" in line
    assert "delete " in line and (tmp_path / "r" / "hrsf-rl.checkpoint" / "state.json").read_bytes() == state
    assert lcn([*ROUNDS, "--out", str(out), "--jobs", "2"]) == 0  # --jobs is not part of the configuration
    assert "resuming from " in capsys.readouterr().out
    assert _files(tmp_path / "r") == _files(uninterrupted)


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_uninterrupted_files(tmp_path, capsys):
    argv = ["train", "--controller", "lrsf-rl", "--episodes", "8", "--ticks", "150", "--seed", "7",
            "--episodes-per-round", "2", "--eval-every", "4", "--eval-seeds", "200-201", "--quiet", "--jobs", "1"]
    assert lcn([*argv, "--out", str(tmp_path / "one" / "lrsf-rl.qt")]) == 0
    out = tmp_path / "killed" / "lrsf-rl.qt"
    state = tmp_path / "killed" / "lrsf-rl.checkpoint" / "state.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", *argv, "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not state.is_file() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    alive = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert alive and state.is_file() and not out.exists()  # killed between two checkpoints, nothing written
    assert lcn([*argv, "--out", str(out)]) == 0
    assert _files(tmp_path / "killed") == _files(tmp_path / "one")


@pytest.mark.slow
def test_the_best_table_is_the_held_out_best_not_the_last(tmp_path, capsys):
    # Found by running it: the greedy table after episode 2 covers 29.3% of the bound on seeds
    # 200-203 (no trial of 150 ticks ends as one cluster), after 4 only 25.3%, though its
    # held-out reward is the higher: the score is not the reward.
    out = tmp_path / "b" / "hrsf-rl.qt"
    assert lcn(["train", "--controller", "hrsf-rl", "--episodes", "4", "--ticks", "150", "--seed", "7",
                "--eval-every", "1", "--eval-seeds", "200-203", "--epsilon", "0.5", "--learning-rate-schedule",
                "0.5", "--quiet", "--jobs", "1", "--out", str(out)]) == 0
    side = json.loads(out.with_name("hrsf-rl.train.json").read_text())
    evals = side["evaluations"]
    best = max(range(4), key=lambda k: (held_out_score(evals[k]), -k))
    assert best == 1 and side["best"]["episodes"] == 2 and best != len(evals) - 1
    assert max(e["reward"] for e in evals) > evals[best]["reward"]
    assert out.read_bytes() != out.with_name("hrsf-rl-last.qt").read_bytes()
    assert side["tables"]["best"]["sha256"] == sha256_hex(out.read_bytes())
    rows = list(csv.DictReader(out.with_name("hrsf-rl.curve.csv").open()))
    assert [r["best"] for r in rows] == ["0", "1", "0", "0"]
    assert "held-out after 2 episodes: " in capsys.readouterr().out


@pytest.mark.slow
def test_one_episode_a_round_is_the_old_chain_byte_for_byte(tmp_path):
    out = tmp_path / "c" / "lrsf-rl.qt"
    assert lcn(["train", "--controller", "lrsf-rl", "--episodes", "3", "--ticks", "150", "--seed", "7", "--quiet",
                "--jobs", "1", "--out", str(out)]) == 0
    sc = Scenario(controller="lrsf-rl", ticks=150, seed=7)
    old = train(sc, 3, sc.learning_rate)
    assert read_qt(out).blob() == old.table.blob() == read_qt(out.with_name("lrsf-rl-last.qt")).blob()
    log = list(csv.reader(out.with_name("lrsf-rl.training.csv").open()))
    assert [int(r[2]) for r in log[1:]] == [7, 8, 9]
    assert [float(r[3]) for r in log[1:]] == pytest.approx([row[3] for row in old.rows], abs=1e-6)


@pytest.mark.parametrize("text, says", [
    ("{", "not a readable lcn train checkpoint (JSONDecodeError"),
    ('{"format": 99}', "a checkpoint of another format; delete "),
])
def test_a_broken_checkpoint_is_one_line(tmp_path, capsys, text, says):
    out = tmp_path / "t" / "hrsf-rl.qt"
    state = tmp_path / "t" / "hrsf-rl.checkpoint" / "state.json"
    state.parent.mkdir(parents=True)
    state.write_text(text)
    assert lcn([*ROUNDS, "--out", str(out)]) == 2
    assert says in _one_error(capsys)
    assert not out.exists() and state.read_text() == text


@pytest.mark.slow
def test_a_rate_sweep_with_eval_seeds_picks_the_rate_by_its_held_out_score(tmp_path, capsys):
    # Found by running it: by training reward over the last quarter 0.9 wins (-0.557 against
    # -0.558 for 0.1), held out on seeds 200-203 0.1 covers 34.4% of the bound, 0.9 28.4%.
    argv = ["train", "--controller", "hrsf-rl", "--episodes", "3", "--ticks", "150", "--seed", "7",
            "--learning-rates", "0.1,0.5,0.9", "--quiet", "--jobs", "1"]
    held = tmp_path / "held" / "hrsf-rl.qt"
    assert lcn([*argv, "--eval-seeds", "200-203", "--out", str(held)]) == 0
    reward = tmp_path / "reward" / "hrsf-rl.qt"
    assert lcn([*argv, "--out", str(reward)]) == 0
    assert held.read_bytes() == held.with_name("hrsf-rl-lr0.1.qt").read_bytes()
    assert reward.read_bytes() == reward.with_name("hrsf-rl-lr0.9.qt").read_bytes()
    side = json.loads(held.with_name("hrsf-rl.train.json").read_text())
    assert side["best"]["learning_rate"] == 0.1 and "held-out score" in side["best"]["why"]
    assert [e["learning_rate"] for e in side["evaluations"]] == [0.1, 0.5, 0.9] and side["eval_seeds"] == "200-203"
    assert "best (by the held-out score)" in capsys.readouterr().out


def test_each_episode_boots_its_firmware_with_its_own_epsilon_and_learning_rate(monkeypatch):
    import simhost.rounds as rounds

    seen = []

    class Recording(rounds.Simulation):
        def __init__(self, sc, *a, **k) -> None:
            super().__init__(sc, *a, **k)
            seen.append((sc.seed, self.params.eps16, self.params.alpha_256, self.params.learn, self.params.greedy))

    monkeypatch.setattr(rounds, "Simulation", Recording)
    sc = Scenario(controller="lrsf-rl", ticks=20)
    eps, lr = Schedule(0.5, 0.25), Schedule(0.5, 0.125, "exp")
    specs = [EpisodeSpec(e, 7 + e, eps.value(e, 3), lr.value(e, 3)) for e in range(3)]
    got = rounds.run_episodes(sc, None, specs)
    assert seen == [(7, 32768, 128, 1, 0), (8, 24576, 64, 1, 0), (9, 16384, 32, 1, 0)]
    assert [r.row[2] for r in got] == [7, 8, 9] and len({r.start for r in got}) == 1  # one round, one start
    seen.clear()
    rounds.evaluate(sc, got[0].end, [200, 201])
    assert [(s[0], s[3], s[4]) for s in seen] == [(200, 0, 1), (201, 0, 1)]  # frozen and greedy
