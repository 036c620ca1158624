"""`lcn experiment --scheduler`: trials on a Dask cluster (tools/cluster.py) give the local pool's
results, resume, survive a worker killed mid-trial, and refuse a worker of another environment."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.cli import main as lcn
from tools.cluster import ClusterError, _task, differences, fingerprint, parse_scheduler
from tools.experiment import load_experiment, run_trials

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = """
name = "tiny"
trials = 2
ticks = {ticks}
[[rows]]
controller = "lrsf-hardcoded"
[[rows]]
label = "lrsf-rl"
controller = "lrsf-rl"
"""


def _spec(tmp_path: Path, ticks: int = 120, trials: int = 2) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(EXPERIMENT.format(ticks=ticks).replace("trials = 2", f"trials = {trials}"))
    return p


def _trials(out: Path) -> dict[str, dict]:
    """{row/trial-N: summary.json} of every trial folder in `out`."""
    return {f"{d.parent.name}/{d.name}": json.loads((d / "summary.json").read_text())
            for d in sorted(out.glob("*/trial-*")) if d.is_dir()}


def one_line_error(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


# -- without a cluster ----------------------------------------------------------------------------


def test_scheduler_values_are_parsed_or_refused_in_one_line():
    assert parse_scheduler("local:2") == ("local", 2)
    assert parse_scheduler("tcp://10.0.0.5:8786") == ("remote", "tcp://10.0.0.5:8786")
    assert parse_scheduler("tls://sched.lab:8786") == ("remote", "tls://sched.lab:8786")
    for bad in ("local:0", "local:-1", "local:x", "local:", "garbage", "10.0.0.5:8786", "tcp://h:0", "tcp://h:99999",
                "http://h:8786", "tcp://h", "tcp://h:87 86"):
        with pytest.raises(ClusterError, match=r"--scheduler takes tcp://HOST:PORT .* got "):
            parse_scheduler(bad)


@pytest.mark.slow
def test_bad_scheduler_values_fail_before_anything_runs(tmp_path, capsys):
    spec = _spec(tmp_path)
    for bad in ("local:0", "garbage"):
        assert lcn(["experiment", str(spec), "--out", str(tmp_path / "o"), "--scheduler", bad, "--quiet"]) == 2
        assert f"got {bad!r}" in one_line_error(capsys)
    assert lcn(["experiment", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "local:1",
                "--scheduler-timeout", "0", "--quiet"]) == 2
    assert "--scheduler-timeout must be" in one_line_error(capsys)
    assert not (tmp_path / "o").exists()  # refused before --out was made or locked


def test_differences_and_the_tasks_own_check():
    mine = fingerprint()
    assert {"lcn", "python", "numpy", "pymunk", "chipmunk", "dask", "distributed"} <= set(mine)
    assert differences(mine, dict(mine)) == []
    other = {**mine, "numpy": "0.0.1", "git_commit": None}  # a wheel install knows no commit: not compared
    assert differences(mine, other) == [f"numpy 0.0.1 (here {mine['numpy']})"]
    # What a worker runs refuses itself when its environment is not the one the client expects.
    with pytest.raises(ClusterError, match=r"runs numpy .* install the same lock there"):
        _task(len, [1, 2], {**mine, "numpy": "0.0.1"}, None, "k")
    assert _task(len, [1, 2], mine, None, "k") == 2


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = _spec(tmp_path)
    t0 = time.monotonic()
    assert lcn(["experiment", str(spec), "--out", str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}",
                "--scheduler-timeout", "1", "--quiet"]) == 2
    assert time.monotonic() - t0 < 20
    line = one_line_error(capsys)
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered within 1 s" in line
    assert not list((tmp_path / "o").glob("*/trial-*"))


# -- a LocalCluster -------------------------------------------------------------------------------


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.slow
def test_a_local_cluster_gives_the_pools_results_and_resumes(tmp_path, monkeypatch):
    exp = load_experiment(_spec(tmp_path))
    pool, dask = tmp_path / "pool", tmp_path / "dask"
    g = run_trials(exp, pool, jobs=2, quiet=True, batch=1)
    assert g.ran == 4
    bar = _Tty()
    monkeypatch.setattr(sys, "stderr", bar)
    g = run_trials(exp, dask, jobs=1, batch=2, scheduler="local:2")  # two tasks of two trials (BatchSimulation)
    monkeypatch.undo()
    assert (g.ran, g.skipped, g.slots) == (4, 0, 2) and g.engine.startswith("Dask local:2 (2 worker(s)")
    a, b = _trials(pool), _trials(dask)
    assert len(a) == 4 and {k: v["trace_sha256"] for k, v in a.items()} == {k: v["trace_sha256"] for k, v in b.items()}
    for k in a:  # the files the client wrote are the pool's, byte for byte (the trace's zip dates aside)
        for name in ("metrics.csv", "scenario.toml", "trial.json"):
            assert (pool / k / name).read_bytes() == (dask / k / name).read_bytes(), (k, name)
    assert not list(dask.glob("*/*.partial"))
    lines = bar.getvalue().split("\r")
    assert lines[-1].startswith("experiment tiny [") and " 4/4 trials 100.0%" in lines[-1]
    assert all(" 5/4 " not in ln for ln in lines)  # one bar over all the trials, nothing counted twice

    # Resume: complete trials are skipped (no cluster started), a half-written one is redone.
    assert run_trials(exp, dask, jobs=1, quiet=True, scheduler="local:1").ran == 0
    (dask / "lrsf-rl" / "trial-1" / "summary.json").write_text('{"ticks": 1')
    g = run_trials(exp, dask, jobs=1, quiet=True, scheduler="local:1")
    assert (g.ran, g.skipped) == (1, 3)
    assert _trials(dask)["lrsf-rl/trial-1"]["trace_sha256"] == a["lrsf-rl/trial-1"]["trace_sha256"]


# -- a scheduler and workers started by hand (as README: More than one machine) ---------------------


@pytest.mark.slow
def test_a_worker_killed_mid_trial_has_its_trial_rerun_elsewhere(processes, tmp_path, capsys):
    from distributed import Client

    spec = _spec(tmp_path, ticks=600, trials=3)
    out = tmp_path / "out"
    # A scheduler with no worker yet: one line, after --scheduler-timeout.
    assert lcn(["experiment", str(spec), "--out", str(out), "--scheduler", processes.address,
                "--scheduler-timeout", "1", "--quiet"]) == 2
    assert f"--scheduler {processes.address}: the scheduler has no worker after 1 s" in one_line_error(capsys)
    for name in ("w1", "w2"):
        processes.worker(name)
    with Client(processes.address, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)
        addr = {info["name"]: a for a, info in client.scheduler_info()["workers"].items()}
        run = subprocess.Popen([sys.executable, "-m", "tools.cli", "experiment", str(spec), "--out", str(out),
                                "--batch", "1", "--scheduler", processes.address, "--quiet"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        killed = False
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline and run.poll() is None:
            if any(str(k).startswith("lcn-") for k in client.processing().get(addr["w1"], ())):
                processes.workers["w1"].kill()  # SIGKILL while its trial runs
                killed = True
            time.sleep(0.02)
        stdout, stderr = run.communicate(timeout=180)
        assert killed, "w1 never got a trial"
        assert processes.workers["w1"].wait(timeout=10) != 0
        assert run.returncode == 0, stderr
        # What the scheduler says: w1 died with trials under way (running, or sent to it next)...
        removed = [e for _, e in client.get_events(addr["w1"]) if e.get("action") == "remove-worker"]
        assert len(removed) == 1 and not removed[0]["expected"], removed
        lost = sorted(k for k in removed[0]["processing-tasks"] if str(k).startswith("lcn-"))
        assert lost, removed
        # ... each was processed again after that (w2 is the only worker left), and its result came
        # back once: one transition into memory, from the rerun.
        story = client.run_on_scheduler(lambda dask_scheduler: [tuple(t[:3]) for t in dask_scheduler.story(*lost)])
        for key in lost:
            mine = [t[1:] for t in story if t[0] == key]
            assert sum(f == "processing" for _, f in mine) >= 2, (key, mine)
            assert sum(f == "memory" for _, f in mine) == 1, (key, mine)
            assert [f for _, f in mine if f in ("processing", "memory")][-1] == "memory", (key, mine)
        # What w2 says: it ran each of them to the end itself.
        w2 = client.run(lambda dask_worker, keys=lost: [tuple(t[:3]) for t in dask_worker.state.story(*keys)],
                        workers=[addr["w2"]])[addr["w2"]]
        for key in lost:
            assert (key, "executing", "memory") in w2, (key, w2)
    # The client stored every trial once: 2 rows x 3 seeds, each complete.
    assert "ran 6, skipped 0 complete" in stdout
    trials = _trials(out)
    assert len(trials) == 6 and all(s["ticks"] == 600 for s in trials.values())
    assert not list(out.glob("*/*.partial"))
    assert "Traceback" not in stderr


@pytest.mark.slow
def test_a_worker_of_another_version_is_refused_before_any_trial_runs(old_worker, tmp_path, capsys):
    out = tmp_path / "out"
    assert lcn(["experiment", str(_spec(tmp_path)), "--out", str(out), "--scheduler", old_worker.address,
                "--quiet"]) == 2
    line = one_line_error(capsys)
    assert "worker tcp://127.0.0.1:" in line and "runs numpy 0.0.1 (here " in line
    assert "install the same lock there" in line
    assert not list(out.glob("*/trial-*"))  # no trial ran
