"""`lcn run`: the files it writes, what it prints, reproducibility across processes, and errors
as one line on stderr with exit code 2."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tools import cli

HEADER = "tick,clusters,largest,union_largest,union_all,aabb_largest,max_overlap,pairs_over_2pct,lcn_ratio"
FILES = ("scenario.toml", "metrics.csv", "trace.npz", "summary.json", "final.png")
OPTIONS = ("--scenario", "--controller", "--robots", "--ticks", "--seed", "--coverage-radius", "--record-every", "--out")


def lcn_command() -> list[str]:
    script = Path(sys.executable).parent / "lcn"
    return [str(script)] if script.exists() else [sys.executable, "-m", "tools.cli"]


def lcn(args: list[str], cwd: Path, hashseed: str = "0") -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONHASHSEED=hashseed, MPLBACKEND="Agg")
    return subprocess.run(lcn_command() + args, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def run_inproc(args: list[str], capsys) -> tuple[int, str, str]:
    rc = cli.main(args)
    out, err = capsys.readouterr()
    return rc, out, err


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def run200(tmp_path_factory):
    """One `lcn run --ticks 200 --seed 3 --out DIR` in its own process, with final.png."""
    root = tmp_path_factory.mktemp("run200")
    out = root / "out"
    proc = lcn(["run", "--ticks", "200", "--seed", "3", "--out", str(out)], cwd=root, hashseed="1")
    assert proc.returncode == 0, proc.stderr
    return out, proc


# -- one run's files -------------------------------------------------------------------------


def test_run_writes_every_file(run200):
    out, _ = run200
    for name in FILES:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name


def test_final_png_is_a_png(run200):
    from PIL import Image

    out, _ = run200
    assert (out / "final.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out / "final.png") as im:
        im.load()
        assert im.format == "PNG"
        assert im.size[0] > 0 and im.size[1] > 0


_BIG = 2 ** 70


@pytest.mark.parametrize("rows", [
    [(0, 1, 8, 5.0e4, 1e300, -0.0, 0.02, 0, 1.0), (10, 2, 7, float("nan"), float("inf"), -float("inf"), 1 / 3, _BIG, 2.5)],
    [(0, 1, 8, 0, 0.5, 0.0, 0.0, 0, 1.0), (10, 1, 8, 0.25, 0.5, 0.0, 0.0, 0, 1.0)],  # an int in a float column
    [(0, 1, 8, np.float64(0.1), 0.5, 0.0, 0.0, np.int64(3), True)],  # numpy scalars, a bool
    [(0, None, 8, 0.1, 0.5, 0.0, 0.0, 3, 1.0)], [(0, 1), (10, 2, 3)], [],
])
def test_metrics_csv_is_what_csv_writer_writes(rows):
    """metrics.csv's fast path (one %-format a row) gives csv.writer's text, character for
    character, and anything it cannot format so takes csv.writer itself."""
    import io

    from simhost.metrics import METRIC_COLUMNS
    from tools.run import metrics_csv

    ref = io.StringIO(newline="")
    w = csv.writer(ref)
    w.writerow(METRIC_COLUMNS)
    for row in rows:
        w.writerow([f"{v:.6f}" if isinstance(v, float) else v for v in row])
    assert metrics_csv(rows) == ref.getvalue()


def test_metrics_csv_header_and_ticks(run200):
    out, _ = run200
    assert (out / "metrics.csv").read_text(encoding="utf-8").splitlines()[0] == HEADER
    header, rows = read_csv(out / "metrics.csv")
    assert [int(r[0]) for r in rows] == list(range(0, 201, 10))  # last tick once
    assert all(len(r) == len(header) for r in rows)
    for r in rows:
        clusters, largest = int(r[1]), int(r[2])
        assert 1 <= clusters <= 8 and 1 <= largest <= 8
        assert 0.0 <= float(r[6])  # max_overlap
        assert 0.0 < float(r[3]) <= float(r[4]) + 1e-3  # union of the largest <= union of all
        assert 0.0 < float(r[8]) <= 1.0 + 1e-9  # lcn_ratio


def test_trace_npz(run200):
    out, _ = run200
    with np.load(out / "trace.npz") as z:
        assert set(z.files) == {"tick", "x", "y", "heading", "led", "state"}
        assert z["tick"].tolist() == list(range(0, 201, 10))
        t = len(z["tick"])
        for key in ("x", "y", "heading", "led", "state"):
            assert z[key].shape == (t, 8), key
        x, y, h = z["x"], z["y"], z["heading"]
        assert np.all((x > 0) & (x < 900)) and np.all((y > 0) & (y < 900))
        assert np.all((h >= 0) & (h < 2 * math.pi))
        assert np.all(z["led"] < 8)
        # robots move in 200 ticks
        assert np.abs(x[-1] - x[0]).max() > 1.0


def test_summary_json(run200):
    out, _ = run200
    s = summary(out)
    for key in ("final", "time_to_one_cluster", "time_to_stable_cluster", "wall_s", "robot_steps_per_s",
                "trace_sha256"):
        assert key in s, key
    assert re.fullmatch(r"[0-9a-f]{64}", s["trace_sha256"])
    assert (s["controller"], s["seed"], s["robots"], s["ticks"]) == ("hrsf-hardcoded", 3, 8, 200)
    assert s["wall_s"] >= 0
    assert s["robot_steps_per_s"] is None or s["robot_steps_per_s"] > 0
    assert s["time_to_one_cluster"] is None or 0 <= s["time_to_one_cluster"] <= 200
    # the final metrics are the CSV's last row
    header, rows = read_csv(out / "metrics.csv")
    assert list(s["final"]) == header
    for name, cell in zip(header, rows[-1]):
        assert s["final"][name] == pytest.approx(float(cell), abs=1e-5), name


def test_stdout_summary_and_wrote_lines(run200):
    out, proc = run200
    lines = proc.stdout.splitlines()
    assert len(lines) == 2, proc.stdout
    assert lines[0].startswith("hrsf-hardcoded seed 3: 8 robots x 200 ticks")
    assert "cluster(s)" in lines[0]
    assert lines[1].startswith("wrote ")
    assert str(out) in lines[1]
    for name in FILES:
        assert name in lines[1]
    assert "Traceback" not in proc.stderr


def test_resolved_scenario_records_the_run(run200):
    from simhost.scenario import load_scenario

    out, _ = run200
    sc = load_scenario(out / "scenario.toml")
    assert (sc.controller, sc.seed, sc.ticks, sc.robots, sc.coverage_radius_mm) == ("hrsf-hardcoded", 3, 200, 8, 75)
    assert sc.field_kind == "cone"


# -- reproducibility -------------------------------------------------------------------------


def test_rerun_of_resolved_scenario_reproduces_the_trace(run200, tmp_path, capsys):
    out, _ = run200
    again = tmp_path / "again"
    rc, _, err = run_inproc(["run", "--scenario", str(out / "scenario.toml"), "--out", str(again),
                             "--no-png", "--quiet"], capsys)
    assert rc == 0, err
    assert summary(again)["trace_sha256"] == summary(out)["trace_sha256"]
    assert (again / "metrics.csv").read_bytes() == (out / "metrics.csv").read_bytes()
    assert not (again / "final.png").exists()  # --no-png
    with np.load(out / "trace.npz") as a, np.load(again / "trace.npz") as b:
        for key in a.files:
            assert np.array_equal(a[key], b[key]), key


@pytest.mark.slow
def test_same_seed_two_processes_same_trace_other_seed_differs(run200, tmp_path):
    out, _ = run200
    same = lcn(["run", "--ticks", "200", "--seed", "3", "--out", str(tmp_path / "same"), "--no-png"],
               cwd=tmp_path, hashseed="12345")
    assert same.returncode == 0, same.stderr
    other = lcn(["run", "--ticks", "200", "--seed", "4", "--out", str(tmp_path / "other"), "--no-png"],
                cwd=tmp_path, hashseed="1")
    assert other.returncode == 0, other.stderr
    sha = summary(out)["trace_sha256"]
    assert summary(tmp_path / "same")["trace_sha256"] == sha
    assert summary(tmp_path / "other")["trace_sha256"] != sha


# -- options ---------------------------------------------------------------------------------


def test_default_out_dir_is_runs_controller_seed(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    rc, stdout, err = run_inproc(["run", "--ticks", "50", "--seed", "5", "--no-png", "--quiet"], capsys)
    assert rc == 0, err
    folder = tmp_path / "runs" / "hrsf-hardcoded-5"
    for name in FILES[:-1]:
        assert (folder / name).is_file(), name
    assert not (folder / "final.png").exists()
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["hrsf-hardcoded-5"]
    assert "runs/hrsf-hardcoded-5/" in stdout


def test_lrsf_run_records_a_quadrants_field(tmp_path, monkeypatch, capsys):
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    monkeypatch.chdir(tmp_path)
    rc, _, err = run_inproc(["run", "--controller", "lrsf-hardcoded", "--ticks", "50", "--seed", "2",
                             "--robots", "6", "--coverage-radius", "60", "--no-png", "--quiet"], capsys)
    assert rc == 0, err
    folder = tmp_path / "runs" / "lrsf-hardcoded-2"
    data = tomllib.loads((folder / "scenario.toml").read_text(encoding="utf-8"))
    assert data["controller"] == "lrsf-hardcoded"
    assert data["field"]["kind"] == "quadrants"
    assert data["field"]["sampling"] == "nearest"
    assert (data["robots"], data["coverage_radius_mm"], data["ticks"], data["seed"]) == (6, 60, 50, 2)
    with np.load(folder / "trace.npz") as z:
        assert z["x"].shape == (6, 6)  # ticks 0, 10, ..., 50 x 6 robots
    assert summary(folder)["controller"] == "lrsf-hardcoded"


@pytest.mark.parametrize("ticks, every, want", [
    (200, 25, list(range(0, 201, 25))),
    (110, 25, [0, 25, 50, 75, 100, 110]),  # the last tick is recorded even off the grid
    (30, 1, list(range(31))),
])
def test_record_every(tmp_path, capsys, ticks, every, want):
    out = tmp_path / "o"
    rc, _, err = run_inproc(["run", "--ticks", str(ticks), "--record-every", str(every), "--out", str(out),
                             "--no-png", "--quiet"], capsys)
    assert rc == 0, err
    _, rows = read_csv(out / "metrics.csv")
    assert [int(r[0]) for r in rows] == want
    with np.load(out / "trace.npz") as z:
        assert z["tick"].tolist() == want
        assert z["x"].shape == (len(want), 8)


def test_record_every_does_not_change_the_trace(tmp_path, capsys):
    shas = []
    for every in ("10", "7"):
        out = tmp_path / every
        rc, _, err = run_inproc(["run", "--ticks", "60", "--record-every", every, "--out", str(out),
                                 "--no-png", "--quiet"], capsys)
        assert rc == 0, err
        shas.append(summary(out)["trace_sha256"])
    assert shas[0] == shas[1]


def test_help_lists_every_option(capsys):
    assert cli.main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    for opt in OPTIONS:
        assert opt in text, opt


# -- errors ----------------------------------------------------------------------------------


def check_one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("lcn run: error:"), lines[0]
    return lines[0]


def test_error_unknown_scenario_key(tmp_path):
    (tmp_path / "bad.toml").write_text("robots = 8\ncolour = \"red\"\n", encoding="utf-8")
    proc = lcn(["run", "--scenario", "bad.toml", "--ticks", "20", "--no-png"], cwd=tmp_path)
    line = check_one_line_error(proc)
    assert "'colour'" in line and "bad.toml" in line
    assert not (tmp_path / "runs").exists()


def test_error_missing_scenario_file(tmp_path):
    proc = lcn(["run", "--scenario", "absent.toml", "--no-png"], cwd=tmp_path)
    line = check_one_line_error(proc)
    assert "absent.toml" in line and "does not exist" in line
    assert not (tmp_path / "runs").exists()


def test_error_zero_robots(tmp_path):
    proc = lcn(["run", "--robots", "0", "--ticks", "20", "--no-png"], cwd=tmp_path)
    line = check_one_line_error(proc)
    assert "'robots'" in line
    assert proc.stdout == ""
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("args, words", [
    (["--record-every", "0"], ["--record-every"]),
    (["--coverage-radius", "-3"], ["'coverage_radius_mm'"]),
    (["--seed", "-1"], ["'seed'"]),
    (["--ticks", "0"], ["'ticks'"]),
])
def test_error_bad_option_values_in_process(tmp_path, capsys, args, words):
    rc, stdout, err = run_inproc(["run", "--out", str(tmp_path / "o"), "--no-png", "--quiet"] + args, capsys)
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lcn run: error:"), err
    for w in words:
        assert w in lines[0]
    assert stdout == ""
    assert not (tmp_path / "o").exists()


def test_error_field_image_not_an_image(tmp_path, capsys):
    (tmp_path / "floor.png").write_bytes(b"not a png at all")
    (tmp_path / "s.toml").write_text('[field]\nkind = "image"\nimage = "floor.png"\n', encoding="utf-8")
    rc, _, err = run_inproc(["run", "--scenario", str(tmp_path / "s.toml"), "--ticks", "10",
                             "--out", str(tmp_path / "o"), "--no-png", "--quiet"], capsys)
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lcn run: error:"), err
    assert "floor.png" in lines[0]


def test_error_out_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "taken"
    blocker.write_text("x", encoding="utf-8")
    rc, _, err = run_inproc(["run", "--ticks", "10", "--out", str(blocker), "--no-png", "--quiet"], capsys)
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lcn run: error:"), err
    assert "taken" in lines[0]
