"""The two firmware paths (simhost/firmware_path.py, tools/compiled.py): which one loads, the
refusal of a stale build, LCN_FIRMWARE, and the golden traces in the path this run did not load.

The whole suite runs in one path (compiled when `make compiled` has built it, as `make test`
does); test_other_path_same_traces runs the golden-trace, closed-loop, replay, sensor, HAL and
radio tests again in a child process under the other path, so that one pytest run checks both.
The compiled path compiles the simulator's HAL and field (simhost/simhal.py, simhost/field.py)
too: test_the_host_modules_follow_the_path.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from simhost import firmware_path as fp
from tools import compiled
from tools.compiled import mark_for_mypyc

ROOT = Path(__file__).resolve().parents[1]
BUILT = fp.build_problem() is None


def _fake_build(tmp: Path, digest: str) -> Path:
    """A build folder whose manifest records `digest`, with a (dummy) file per module."""
    build = tmp / "compiled"
    (build / "firmware").mkdir(parents=True)
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    (build / "firmware" / f"orbit{suffix}").write_bytes(b"")
    (build / fp.MANIFEST).write_text(json.dumps({"sources_sha256": digest, "modules": ["firmware/orbit.py"],
                                                 "ext_suffix": suffix, "mypy": "x"}))
    return build


def test_current_build_is_chosen(tmp_path: Path) -> None:
    build = _fake_build(tmp_path, fp.sources_sha256())
    assert fp.resolve(None, build) == ("compiled", "")
    assert fp.resolve("auto", build) == ("compiled", "")
    assert fp.resolve("interpreted", build) == ("interpreted", "")


def test_stale_build_is_refused(tmp_path: Path) -> None:
    build = _fake_build(tmp_path, "0" * 64)
    path, note = fp.resolve(None, build)
    assert path == "interpreted"
    assert "stale" in note and "make compiled" in note
    with pytest.raises(SystemExit, match="LCN_FIRMWARE=compiled.*stale.*make compiled"):
        fp.resolve("compiled", build)


def test_a_source_edit_makes_the_build_stale(tmp_path: Path) -> None:
    for pkg in fp.SOURCE_PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / fp.RECIPE).parent.mkdir()
    shutil.copy(ROOT / fp.RECIPE, tmp_path / fp.RECIPE)
    build = _fake_build(tmp_path, fp.sources_sha256(tmp_path))
    assert fp.resolve(None, build, tmp_path) == ("compiled", "")
    orbit = tmp_path / "firmware" / "orbit.py"
    orbit.write_text(orbit.read_text() + "\n# one more line\n")
    assert fp.resolve(None, build, tmp_path)[0] == "interpreted"


def test_other_python_and_incomplete_builds_are_refused(tmp_path: Path) -> None:
    build = _fake_build(tmp_path, fp.sources_sha256())
    manifest = json.loads((build / fp.MANIFEST).read_text())
    (build / fp.MANIFEST).write_text(json.dumps({**manifest, "modules": ["firmware/orbit.py", "firmware/qtable.py"]}))
    assert "incomplete" in fp.resolve(None, build)[1]
    (build / fp.MANIFEST).write_text(json.dumps({**manifest, "ext_suffix": ".cpython-99.so"}))
    assert "another Python" in fp.resolve(None, build)[1]


def test_no_build_is_interpreted_without_a_note_unless_forced(tmp_path: Path) -> None:
    assert fp.resolve(None, tmp_path / "none") == ("interpreted", "")
    with pytest.raises(SystemExit, match="not built.*make compiled"):
        fp.resolve("compiled", tmp_path / "none")


@pytest.mark.parametrize("value", ["compiled", "bogus"])
def test_env_var_errors_are_one_line(value: str) -> None:
    if value == "compiled" and BUILT:
        pytest.skip("a current build exists: LCN_FIRMWARE=compiled is no error here")
    res = subprocess.run([sys.executable, "-c", "import simhost.sim"], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, fp.ENV: value})
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"lcn: {fp.ENV}="), res.stderr


def test_env_var_forces_interpreted_and_children_inherit_the_path() -> None:
    code = ("import os, simhost.sim; from simhost.firmware_path import describe, loaded; "
            "print(loaded(), os.environ['LCN_FIRMWARE'])")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, fp.ENV: "interpreted"}, check=True)
    assert res.stdout.split() == ["interpreted", "interpreted"]


def _child_path(_: int) -> str:
    from simhost.firmware_path import loaded

    return loaded()


@pytest.mark.slow
def test_spawned_workers_load_the_same_path() -> None:
    """`--jobs` workers are spawned (tools/experiment.py): they inherit the choice, not redo it."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.map(_child_path, [0]) == [fp.loaded()]


def test_this_run_loaded_what_was_chosen() -> None:
    assert fp.loaded() == os.environ[fp.ENV]
    assert fp.loaded_hal() == fp.loaded(), "firmware and simhost.simhal come from the same path"
    if os.environ.get("CI"):
        # Both paths run in CI (test_other_path_same_traces reruns these tests interpreted), so
        # what CI must have is a current build, whichever path this run was told to load.
        assert BUILT, f"in CI the compiled firmware must be built (make compiled) and tested: {fp.build_problem()}"


def test_the_marked_copy_keeps_every_line_in_place() -> None:
    src = 'import x\n\n\nclass A:\n    NAME = "a"\n    T = (1, 2)\n\n    def f(self):\n        x = 1\n        return x\n'
    out = mark_for_mypyc(src).splitlines()
    assert out[:10] == ['import x', '', '@mypyc_attr(allow_interpreted_subclasses=True)', 'class A:',
                        '    NAME: "ClassVar" = "a"', '    T: "ClassVar" = (1, 2)', '', '    def f(self):',
                        '        x = 1', '        return x']
    assert out[10].startswith("from typing import ClassVar") and out[11].startswith("from mypy_extensions import")
    assert mark_for_mypyc("x = 1\n") == "x = 1\n"
    with pytest.raises(SystemExit, match="blank line above"):
        mark_for_mypyc("x = 1\nclass B:\n    pass\n")


def test_the_copies_type_the_hal_and_the_constants() -> None:
    """The firmware's `self.hal = hal` is typed Union[SimHal, Any] (native calls on a SimHal, the
    generic call on any other HAL), `_X = const(v)` becomes a Final, and so, in the HAL modules
    named, do the int constants; lines stay in place, the imports go at the end."""
    src = 'from hal.compat import const\n_A = const(3)  # why (x)\nB = const(1 << 4)\nC = 5\n\n\nclass K:\n' \
          '    def __init__(self, hal):\n        self.hal = hal\n        self.hal2 = hal\n'
    out = mark_for_mypyc(src, native_hal=True).splitlines()
    assert out[1:4] == ['_A: "Final" = 3  # why (x)', 'B: "Final" = 1 << 4', 'C = 5']
    assert out[8:10] == ['        self.hal: "Union[SimHal, Any]" = hal', '        self.hal2 = hal']
    assert out[10:] == ["from typing import Any, Union, Final, ClassVar  # noqa: E402  (added by tools/compiled.py)",
                        "from simhost.simhal import SimHal  # noqa: E402", "from mypy_extensions import mypyc_attr  # noqa: E402"]
    assert mark_for_mypyc(src).splitlines()[8] == "        self.hal = hal"  # a host module: untyped
    assert mark_for_mypyc("X = 1\nlower = 2\nY = (1, 2)\n", literal_finals=True).splitlines()[:3] == [
        'X: "Final" = 1', 'lower = 2', 'Y = (1, 2)']


def test_the_copies_declare_the_firmware_ints() -> None:
    """tools/compiled_types.py's signatures go into the def lines (line for line), `params` is typed
    Params in the firmware, the HAL's other branch is the AnyHal protocol (imported for the type
    checks only); a name the source lacks stops the build."""
    from tools.compiled import annotate

    src = 'def f(a, b=2):  # why\n    return a\n\n\nclass K:\n    def g(self, hal, params, x):\n        pass\n'
    out = annotate(src, "x.py", {"f": "(a: int, b: int) -> int", "K.g": "(x: int) -> None"}, "Params").splitlines()
    assert out[0] == "def f(a: int, b: int=2) -> int:  # why"
    assert out[5] == '    def g(self, hal, params: "Params", x: int) -> None:'
    assert out[7].startswith("from firmware.params import Params")
    assert annotate(src, "x.py", {}) == src
    with pytest.raises(SystemExit, match="has no K.h"):
        annotate(src, "x.py", {"K.h": "() -> int"})
    with pytest.raises(SystemExit, match="no argument 'y'"):
        annotate(src, "x.py", {"f": "(y: int) -> int"})
    marked = mark_for_mypyc("\n\nclass K:\n    def __init__(self, hal):\n        self.hal = hal\n", native_hal=True,
                            hal_other="AnyHal")
    assert '        self.hal: "Union[SimHal, AnyHal]" = hal' in marked.splitlines()
    assert "if TYPE_CHECKING:\n    from _compiled_hal import AnyHal" in marked
    # Every table entry names a function of today's sources (the build would stop otherwise).
    from tools.compiled_types import SIGNATURES

    for rel, table in SIGNATURES.items():
        annotate((fp.ROOT / rel).read_text(encoding="utf-8"), rel, table)


def test_the_copies_type_the_named_globals() -> None:
    """GLOBAL_TYPES annotates a module-level assignment in place (hal/crc.py's nibble table, a
    tuple of any length); a name the module does not assign at its top level stops the build."""
    from tools.compiled import type_globals
    from tools.compiled_types import GLOBAL_TYPES

    src = "T = (\n    1, 2,\n)\n\n\ndef f():\n    T = 3\n    return T\n"
    out = type_globals(src, "x.py", {"T": "Tuple[int, ...]"}).splitlines()
    assert out[0] == 'T: "Tuple[int, ...]" = (' and out[1:] == src.splitlines()[1:]
    with pytest.raises(SystemExit, match="assigns no U"):
        type_globals(src, "x.py", {"U": "int"})
    for rel, types in GLOBAL_TYPES.items():
        type_globals((fp.ROOT / rel).read_text(encoding="utf-8"), rel, types)


def test_a_controller_runs_on_any_hal() -> None:
    """Compiled, a controller's HAL calls take the native branch for a SimHal (and its interpreted
    subclasses, whose overrides still run) and the generic one for any other object with the
    HAL's methods: the same commands either way."""
    from firmware.hrsf_hardcoded import HrsfHardcoded
    from firmware.params import Params
    from simhost.recording import EV_DRIVE, EV_LED, RecordingSimHal
    from simhost.simhal import SimClock
    from tests.scripted import ScriptedHal

    class Duck:  # no Hal, no SimHal: the HAL's methods only
        def __init__(self) -> None:
            self._hal = ScriptedHal()

        def __getattr__(self, name: str) -> object:
            return getattr(self._hal, name)

    duck = Duck()
    c = HrsfHardcoded(duck, Params())
    for _ in range(3):
        c.step()
    assert c.hal is duck and len(duck.drives) == 3 and len(duck.leds) == 3
    rec = RecordingSimHal(0, SimClock(), [0], [0], [0], 90, 9000, 0)
    f = rec.frame
    f.floor, f.obstacle, f.nb_count, f.nb_start, f.cluster_size = [500, 600, 400], [0], [0], [0], [1]
    c = HrsfHardcoded(rec, Params())
    c.step()
    assert c.hal is rec and rec._cmd_led[0] == duck.leds[0]  # the same colour as on the duck
    assert EV_DRIVE in rec.events and EV_LED in rec.events  # the interpreted overrides ran


def test_an_interpreted_subclass_of_a_controller_works() -> None:
    """Tests and users subclass controllers (tests/test_hil_radio.py's TalkingHrsf); compiled
    classes allow it, and the subclass may add attributes."""
    import firmware
    from firmware.params import Params

    base = firmware.CONTROLLERS["hrsf-hardcoded"]

    class Sub(base):
        NAME = "sub"

        def __init__(self, hal, params):
            super().__init__(hal, params)
            self.extra = 1

    assert Sub.NAME == "sub" and base.NAME == "hrsf-hardcoded" and base.STATE_NAMES[0] == "orbit"
    assert Params.FIELDS[0] == "tr"


def test_no_compiler_is_a_note_and_exit_3(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """make compiled on a machine without gcc: one line, status 3 (make test goes on interpreted)."""
    monkeypatch.setattr(compiled, "build_problem", lambda: "is not built: run make compiled")
    monkeypatch.setattr(compiled, "missing_tools", lambda: "no C compiler (gcc) on PATH")
    monkeypatch.setattr(compiled, "build", lambda: pytest.fail("must not build"))
    assert compiled.main([]) == compiled.NO_COMPILER == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no C compiler" in err[0] and "interpreted" in err[0]
    assert compiled.main(["--check"]) == 1


@pytest.mark.slow
@pytest.mark.skipif(not BUILT, reason="no current compiled build (make compiled): one path only")
def test_other_path_same_traces() -> None:
    """The golden traces, closed-loop and replay tests under the path this run did not load."""
    other = "interpreted" if fp.loaded() == "compiled" else "compiled"
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "tests/test_golden_traces.py", "tests/test_closed_loop.py", "tests/test_replay.py",
                          "tests/test_sensors.py", "tests/test_simhal.py", "tests/test_radio.py", "tests/test_field.py",
                          "tests/test_metrics.py", "tests/test_geometry.py", "tests/test_spatial.py", "tests/test_batch.py",
                          "tests/test_compiled.py::test_this_run_loaded_what_was_chosen"],
                         cwd=ROOT, capture_output=True, text=True, env={**os.environ, fp.ENV: other})
    assert res.returncode == 0, f"{other} firmware: {res.stdout[-3000:]}{res.stderr[-1000:]}"
    assert " passed" in res.stdout and " failed" not in res.stdout


def test_the_host_modules_follow_the_path() -> None:
    """Compiled: hal.crc, simhost.simhal and simhost.field come from the build, SimHal a native class (its
    constants still class attributes, interpreted subclasses still work); interpreted: the
    checkout's sources."""
    import importlib

    import simhost.simhal as sh
    from simhost.recording import EV_DRIVE, RecordingSimHal

    base = fp.BUILD if fp.loaded() == "compiled" else ROOT
    for m in fp.HAL_MODULES + fp.HOST_MODULES:
        assert Path(importlib.import_module(m[:-3].replace("/", ".")).__file__).parent == base / Path(m).parent, m
    assert sh.SimHal.has_pose is True and sh.SimHal.has_radio is True
    hal = RecordingSimHal(0, sh.SimClock(), [0], [0], [0], 90, 9000, 0)
    hal.drive(200, -5)
    assert hal.events == [EV_DRIVE, 200, -5]  # the interpreted override ran, then the base's
    assert hal._cmd_v == [90] and hal._cmd_w == [-5] and hal.ticks() == 0


def test_the_hal_sources_make_the_build_stale(tmp_path: Path) -> None:
    """An edit of the compiled HAL, or of a module it was compiled against, makes the build stale."""
    for f in fp.SOURCE_FILES:
        assert (ROOT / f).is_file(), f
    for pkg in fp.SOURCE_PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for f in fp.SOURCE_FILES:
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / f, tmp_path / f)
    build = _fake_build(tmp_path, fp.sources_sha256(tmp_path))
    for f in ("simhost/simhal.py", "simhost/field.py", "simhost/sensors.py"):
        assert fp.resolve(None, build, tmp_path) == ("compiled", "")
        before = (tmp_path / f).read_text()
        (tmp_path / f).write_text(before + "\n# one more line\n")
        assert "stale" in fp.resolve(None, build, tmp_path)[1]
        (tmp_path / f).write_text(before)


def test_staged_copies_declare_the_hal_int_constants_final(tmp_path, monkeypatch):
    """stage_sources marks the int constants of FINAL_CONSTANTS `Final` in the copies it writes, so
    mypyc puts LED_RED, OBSTACLE_LEFT, MSG_MAX ... into the compiled firmware as literals (a check of
    a Path against these strings once made it skip them silently: a dict lookup at every use)."""
    monkeypatch.setattr(compiled, "SRC", tmp_path / "src")
    compiled.stage_sources()
    palette = (tmp_path / "src" / "hal" / "palette.py").read_text(encoding="utf-8")
    contract = (tmp_path / "src" / "hal" / "contract.py").read_text(encoding="utf-8")
    assert 'LED_RED: "Final" = 1' in palette
    assert 'OBSTACLE_LEFT: "Final" = 1' in contract
    assert 'MSG_MAX: "Final" = 8' in contract
    # the board's sources themselves stay plain
    assert "Final" not in (compiled.ROOT / "hal" / "palette.py").read_text(encoding="utf-8")


def test_list_buffers_turns_only_the_sensor_buffers_into_lists():
    """The compiled copies hold the firmware's floor and pose buffers as lists of ints (indexed
    natively by mypyc); the neighbour distances (TR - 1 a robot: a list would be 4x the memory) and
    the Q-table's values (whose int16 range matters) stay arrays."""
    from tools.compiled import list_buffers

    src = ('        self.floor = zeros("H", 3)\n'
           '        self.dist = zeros("H", size if size > 0 else 1)\n'
           '        self.pose = zeros("h", 3)  # x, y, heading\n'
           '        self.values = zeros("h", states * actions)\n')
    out = list_buffers(src).split("\n")
    assert out[0] == "        self.floor = [0] * (3)"
    assert out[1] == '        self.dist = zeros("H", size if size > 0 else 1)'
    assert out[2] == "        self.pose = [0] * (3)  # x, y, heading"
    assert out[3] == '        self.values = zeros("h", states * actions)'
    staged = [p for p in (compiled.ROOT / "firmware").glob("*.py")
              if list_buffers(p.read_text(encoding="utf-8")) != p.read_text(encoding="utf-8")]
    assert {p.name for p in staged} >= {"orbit.py", "navigate.py", "lrsf_hardcoded.py"}
