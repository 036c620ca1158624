"""Inputs that cannot hurt (issue 12, item 7): every bad input to `lcn run`, `lcn replay` and
`lcn qtable` is one line on stderr and exit code 2, refused before anything is allocated or
simulated, and nothing else is touched (no output folder made, an earlier run's files intact)."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import zlib
from array import array
from pathlib import Path

import pytest

from hal.replay import MAGIC, VERSION
from simhost import footprint
from simhost.footprint import check_memory, estimate_bytes
from simhost.scenario import Scenario
from tools import cli

ROOT = Path(__file__).resolve().parents[1]
HRSF_QT = ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt"
QUICK = ["--ticks", "20", "--no-png", "--quiet"]


def one_line_error(capsys, argv: list[str], cmd: str = "run") -> str:
    """Run `lcn argv` in this process; expect exit 2 and exactly one stderr line; return it."""
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert rc == 2, (out, err)
    assert len(lines) == 1 and lines[0].startswith(f"lcn {cmd}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# -- 1. scenario values ----------------------------------------------------------------------

CIRCLE = '[[obstacles]]\nkind = "circle"\nx_mm = 450\ny_mm = 450\nradius_mm = {}\n'


@pytest.mark.parametrize("text, key, words", [
    ("robot_radius_mm = 1e-300\n", "robot_radius_mm", ["1e-300", "[1, 449] mm"]),
    (CIRCLE.format("inf"), "obstacles[0].radius_mm", ["got inf", "(0, 1272.79] mm"]),
    (CIRCLE.format("1e200"), "obstacles[0].radius_mm", ["1e+200", "diagonal"]),
    ('[[obstacles]]\nkind = "box"\nx_mm = 450\ny_mm = 450\nwidth_mm = 1e308\nheight_mm = 1e308\n',
     "obstacles[0].width_mm", ["1e+308", "(0, 1272.79] mm"]),
    ('[learning]\nfrozen = "no"\n', "learning.frozen", ["true or false", "'no'"]),
    ("[learning]\ngreedy = 1\n", "learning.greedy", ["true or false"]),
    ("[learning]\ndiscount = 1.0\n", "learning.discount", ["[0, 1)"]),
    ("[speeds]\nmax_turn_rad_per_tick = 5.0\n", "speeds.max_turn_rad_per_tick", ["int16"]),
    ("[arena]\nwidth_mm = 1e308\n", "arena.width_mm", ["[10, 16000] mm"]),
    ("ticks = 10000000000\n", "ticks", ["1..1000000000"]),
])
def test_bad_scenario_value_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, text, key, words):
    scen = tmp_path / "s.toml"
    scen.write_text(text, encoding="utf-8")
    out = tmp_path / "o"
    line = one_line_error(capsys, ["run", "--scenario", str(scen), "--out", str(out)] + QUICK)
    assert f"'{key}'" in line
    for w in words:
        assert w in line, line
    assert not out.exists()


def test_every_numeric_scenario_key_is_in_the_range_table():
    """One place checks the numbers: every float or int field of Scenario has a row (or is
    checked per obstacle / per param), so a new key cannot slip through unchecked."""
    from dataclasses import fields

    from simhost.scenario import _RANGES

    checked = {attr for _, attr, *_ in _RANGES}
    numeric = {f.name for f in fields(Scenario) if f.type in ("int", "float")}
    assert numeric <= checked, numeric - checked
    assert {"field.resolution", "field.value"} <= checked


# -- 2. sizes bounded before anything is allocated ---------------------------------------------


def sparse(path: Path, size: int) -> Path:
    with path.open("wb") as fh:
        fh.truncate(size)  # no block is written: the file takes no disk and reading it is not tried
    return path


def test_a_1_gb_qtable_is_refused_by_its_size_before_it_is_read(tmp_path, capsys, monkeypatch):
    big = sparse(tmp_path / "big.qt", 2**30)
    reads = []
    monkeypatch.setattr(Path, "read_bytes", lambda self: reads.append(self) or b"")
    out = tmp_path / "o"
    line = one_line_error(capsys, ["run", "--controller", "hrsf-rl", "--qtable", str(big), "--out", str(out)] + QUICK)
    assert "1,073,741,824 bytes" in line and "130,096" in line and "big.qt" in line
    assert not out.exists() and reads == []
    line = one_line_error(capsys, ["qtable", "show", str(big)], cmd="qtable")
    assert "1,073,741,824 bytes" in line


def test_the_qtable_size_limit_is_the_formats_largest_table(tmp_path):
    from firmware.qtable import blob_size
    from simhost.qtfile import MAX_QT_BYTES, NAME_MAX, QTableError, read_qt_bytes

    assert MAX_QT_BYTES == blob_size(255, 255, NAME_MAX) == 130_096
    assert len(read_qt_bytes(sparse(tmp_path / "edge.qt", MAX_QT_BYTES))) == MAX_QT_BYTES  # read, then judged
    with pytest.raises(QTableError, match="130,097 bytes"):
        read_qt_bytes(sparse(tmp_path / "over.qt", MAX_QT_BYTES + 1))


def png_header(width: int, height: int) -> bytes:
    """A PNG that declares width x height grey pixels and holds one empty IDAT: 60 bytes."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")


def test_a_6000_x_6000_field_image_is_refused_before_decoding(tmp_path, capsys):
    (tmp_path / "huge.png").write_bytes(png_header(6000, 6000))
    scen = tmp_path / "s.toml"
    scen.write_text('[field]\nkind = "image"\nimage = "huge.png"\n', encoding="utf-8")
    out = tmp_path / "o"
    line = one_line_error(capsys, ["run", "--scenario", str(scen), "--out", str(out)] + QUICK)
    assert "huge.png" in line and "6000 x 6000" in line and "4,194,304 pixels (2048 x 2048)" in line
    assert not out.exists()


def test_pils_own_bomb_limit_is_one_line_too(tmp_path, monkeypatch):
    from PIL import Image

    from simhost.field import Field, FieldImageError

    Image.new("L", (40, 40)).save(tmp_path / "small.png")
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 100)  # 1600 pixels > 2 x 100: PIL's DecompressionBombError
    with pytest.raises(FieldImageError) as info:
        Field.image(tmp_path / "small.png", 900, 900)
    assert "\n" not in str(info.value) and "refused before decoding" in str(info.value)


def recording_words(robots: int, name_len: int | None = None, streams: list[list[int]] | None = None) -> array:
    """A hand-made recording: the header of hal/replay.py, Params.FIELDS values, the streams."""
    from firmware.params import Params

    name = [ord(c) for c in "hrsf-hardcoded"]
    params = [int(getattr(Params(), f)) for f in Params.FIELDS]
    head = [MAGIC, VERSION, robots, 0, len(name) if name_len is None else name_len, *name, len(params), *params]
    streams = streams if streams is not None else [[] for _ in range(robots)]
    start, offsets, lengths = len(head) + 2 * robots, [], []
    for s in streams:
        offsets.append(start)
        lengths.append(len(s))
        start += len(s)
    words = array("i", head + offsets + lengths)
    for s in streams:
        words.extend(s)
    return words


def write_words(path: Path, words: array) -> Path:
    path.write_bytes(words.tobytes())
    return path


def test_a_recording_header_with_a_huge_name_length_is_refused_before_allocating(tmp_path, capsys):
    path = write_words(tmp_path / "bad.lcnr", recording_words(1, name_len=0x7FFFFFFF))
    line = one_line_error(capsys, ["replay", str(path), "--cpython"], cmd="replay")
    assert "damaged recording" in line and "2147483647" in line


def test_a_recording_header_with_a_huge_robot_count_is_refused(tmp_path, capsys):
    words = recording_words(1)
    words[2] = 0x7FFFFFFF
    line = one_line_error(capsys, ["replay", str(write_words(tmp_path / "bad.lcnr", words)), "--cpython"],
                          cmd="replay")
    assert "damaged recording" in line and "truncated" in line


def test_a_swarm_that_does_not_fit_in_memory_is_refused_with_the_estimate_before_it_is_built(
        tmp_path, capsys, monkeypatch):
    import simhost.links

    built = []
    monkeypatch.setattr(simhost.links, "Simulation", lambda *a, **k: built.append(a) or pytest.fail("built"))
    monkeypatch.setattr(footprint, "available_bytes", lambda: 24 * 10**9)  # the machine that was OOM-killed
    scen = tmp_path / "big.toml"
    scen.write_text("robots = 100000\n[arena]\nwidth_mm = 16000\nheight_mm = 16000\n", encoding="utf-8")
    out = tmp_path / "o"
    line = one_line_error(capsys, ["run", "--scenario", str(scen), "--ticks", "10000", "--out", str(out),
                                   "--no-png", "--quiet"])
    assert "100,000 robots x 10,000 ticks need about 29.0 GB" in line and "24.0 GB available" in line
    assert built == [] and not out.exists()


def test_the_memory_estimate_grows_with_record_io_and_passes_small_swarms():
    sc = Scenario(robots=4096, arena_width_mm=16000, arena_height_mm=16000)
    assert estimate_bytes(sc, record_io=True) > 10 * estimate_bytes(sc)
    assert check_memory(Scenario(), available=footprint.FIXED_BYTES * 2) < footprint.FIXED_BYTES * 2
    avail = footprint.available_bytes()
    assert avail is None or avail > 0


@pytest.mark.slow
def test_the_memory_estimate_covers_a_measured_build(tmp_path):
    """The model against a real process: build 4,000 robots and step twice, peak RSS growth.
    The estimate must cover it and not exceed it by more than 3x (then it would refuse swarms
    that fit)."""
    import subprocess
    import sys

    # VmHWM (the peak RSS of this process image), not ru_maxrss: Linux carries ru_maxrss over
    # from the parent across exec, and pytest's process is larger than the build.
    code = (
        "import gc\n"
        "from simhost.scenario import Scenario\nfrom simhost.sim import Simulation\n"
        "def kb(key):\n"
        "    return int(next(ln for ln in open('/proc/self/status') if ln.startswith(key)).split()[1])\n"
        "sc = Scenario(robots=4000, ticks=2, arena_width_mm=16000, arena_height_mm=16000)\n"
        "gc.collect(); base = kb('VmRSS:')\n"
        "sim = Simulation(sc); sim.run(record_every=1)\n"
        "print((kb('VmHWM:') - base) * 1024)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    measured = int(proc.stdout.split()[-1])
    est = estimate_bytes(Scenario(robots=4000, ticks=2, arena_width_mm=16000, arena_height_mm=16000), 1)
    assert measured <= est <= 3 * measured, (measured, est)


# -- 3. lcn replay of nothing, or of a damaged file --------------------------------------------


def test_replay_of_a_recording_with_no_robots_fails(tmp_path, capsys):
    path = write_words(tmp_path / "none.lcnr", recording_words(0))
    line = one_line_error(capsys, ["replay", str(path), "--cpython"], cmd="replay")
    assert "no robots" in line


def test_replay_of_a_recording_with_no_calls_fails(tmp_path, capsys):
    path = write_words(tmp_path / "empty.lcnr", recording_words(2))
    line = one_line_error(capsys, ["replay", str(path), "--cpython"], cmd="replay")
    assert "no actuator call" in line and "2 robot(s)" in line


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    from simhost.sim import Simulation

    sim = Simulation(Scenario(ticks=30), record_io=True)
    sim.run(record_every=10)
    return sim.save_recording(tmp_path_factory.mktemp("rec") / "io.lcnr")


@pytest.mark.parametrize("cut", [4, 400, 1])
def test_a_truncated_recording_is_a_damaged_file_not_a_divergence(tmp_path, capsys, recording, cut):
    data = recording.read_bytes()
    path = tmp_path / "cut.lcnr"
    path.write_bytes(data[:-cut])
    line = one_line_error(capsys, ["replay", str(path), "--cpython"], cmd="replay")
    assert "damaged recording" in line and "truncated" in line and "diverged" not in line


def test_the_whole_recording_still_replays_equal(capsys, recording):
    assert cli.main(["replay", str(recording), "--cpython"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith("all equal")


# -- 4. --qtable runs record the table ---------------------------------------------------------


def test_a_qtable_run_records_the_table_and_its_rerun_gives_the_same_trace(tmp_path, capsys):
    first, again, moved = tmp_path / "first", tmp_path / "again", tmp_path / "moved"
    args = ["run", "--controller", "hrsf-rl", "--ticks", "60", "--no-png", "--quiet"]
    assert cli.main(args + ["--qtable", str(HRSF_QT), "--out", str(first)]) == 0
    table = HRSF_QT.read_bytes()
    sha = hashlib.sha256(table).hexdigest()
    assert (first / "qtable.qt").read_bytes() == table
    s1 = json.loads((first / "summary.json").read_text())
    assert s1["qtable"] == {"source": str(HRSF_QT.resolve()), "sha256": sha, "bytes": len(table), "copy": "qtable.qt"}
    toml = (first / "scenario.toml").read_text()
    assert 'qtable = "qtable.qt"' in toml and f'qtable_sha256 = "{sha}"' in toml
    # the resolved scenario alone boots from the same bytes, also from a moved copy of the folder
    assert cli.main(["run", "--scenario", str(first / "scenario.toml"), "--out", str(again), "--no-png", "--quiet"]) == 0
    shutil.copytree(first, tmp_path / "elsewhere")
    assert cli.main(["run", "--scenario", str(tmp_path / "elsewhere" / "scenario.toml"), "--out", str(moved),
                     "--no-png", "--quiet"]) == 0
    traces = {json.loads((d / "summary.json").read_text())["trace_sha256"] for d in (first, again, moved)}
    assert traces == {s1["trace_sha256"]}
    # ... and the table mattered: without it the trace differs
    assert cli.main(args + ["--out", str(tmp_path / "none")]) == 0
    assert json.loads((tmp_path / "none" / "summary.json").read_text())["trace_sha256"] != s1["trace_sha256"]
    capsys.readouterr()


def test_a_resolved_scenario_whose_table_changed_is_refused(tmp_path, capsys):
    first = tmp_path / "first"
    assert cli.main(["run", "--controller", "hrsf-rl", "--ticks", "20", "--qtable", str(HRSF_QT), "--out", str(first),
                     "--no-png", "--quiet"]) == 0
    capsys.readouterr()
    (first / "qtable.qt").write_bytes((ROOT / "tables" / "lrsf-rl" / "lrsf-rl.qt").read_bytes())
    out = tmp_path / "o"
    line = one_line_error(capsys, ["run", "--scenario", str(first / "scenario.toml"), "--out", str(out)] + QUICK)
    assert "'learning.qtable'" in line and "SHA-256" in line and not out.exists()


# -- 5. --out ----------------------------------------------------------------------------------


def test_out_below_a_file_is_refused_before_the_simulation(tmp_path, capsys, monkeypatch):
    import simhost.links

    monkeypatch.setattr(simhost.links, "Simulation", lambda *a, **k: pytest.fail("simulated"))
    (tmp_path / "file").write_text("x")
    line = one_line_error(capsys, ["run", "--out", str(tmp_path / "file" / "sub")] + QUICK)
    assert "is a file" in line and "file" in line
    assert (tmp_path / "file").read_text() == "x"


def test_out_that_is_not_a_run_folder_is_refused_and_left_alone(tmp_path, capsys):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "scenario.toml").write_text("robots = 4\n")
    (folder / "notes.txt").write_text("mine")
    before = snapshot(folder)
    line = one_line_error(capsys, ["run", "--out", str(folder)] + QUICK)
    assert "'notes.txt'" in line and "not a run folder" in line
    assert snapshot(folder) == before


def test_a_record_io_that_names_a_folder_is_refused_before_the_simulation(tmp_path, capsys):
    line = one_line_error(capsys, ["run", "--record-io", str(tmp_path), "--out", str(tmp_path / "o")] + QUICK)
    assert "--record-io" in line and "folder" in line
    assert not (tmp_path / "o").exists()


def test_a_run_into_an_earlier_runs_folder_replaces_all_its_files(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", "--controller", "hrsf-rl", "--ticks", "20", "--qtable", str(HRSF_QT), "--out", str(out),
                     "--quiet"]) == 0
    (out / "run.gif").write_bytes(b"GIF89a")  # as --gif would have left it
    (out / "notes.txt").write_text("keep me")  # the user's, beside the run
    assert (out / "final.png").exists() and (out / "qtables" / "robot-0.qt").exists()
    assert cli.main(["run", "--controller", "hrsf-hardcoded", "--ticks", "20", "--no-png", "--quiet",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in out.iterdir())
    assert names == ["metrics.csv", "notes.txt", "scenario.toml", "summary.json", "trace.npz"]
    assert (out / "notes.txt").read_text() == "keep me"
    assert json.loads((out / "summary.json").read_text())["controller"] == "hrsf-hardcoded"


def test_a_refused_run_leaves_the_earlier_run_intact(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", "--out", str(out)] + QUICK) == 0
    capsys.readouterr()
    before = snapshot(out)
    scen = tmp_path / "bad.toml"
    scen.write_text("robot_radius_mm = 1e-300\n")
    one_line_error(capsys, ["run", "--scenario", str(scen), "--out", str(out)] + QUICK)
    assert snapshot(out) == before


def test_a_huge_scenario_file_is_refused_by_its_size(tmp_path, capsys):
    scen = sparse(tmp_path / "s.toml", 2**30)
    line = one_line_error(capsys, ["run", "--scenario", str(scen), "--out", str(tmp_path / "o")] + QUICK)
    assert "1,073,741,824 bytes" in line and not (tmp_path / "o").exists()
