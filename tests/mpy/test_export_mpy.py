"""`lcn export --target micropython`: the bundle's .mpy files run under real MicroPython.

For every controller, the bundle (only its own .mpy modules: the runner's --modules is the bundle
folder, not the repository) is imported under the WebAssembly MicroPython, the controller boots
from the exported qtable.qt, and 400 step() calls against tests/scripted.py's ScriptedHal with
scripted readings (tests/mpy/export_drive.py) must give CPython's drive() and led() calls,
tick for tick.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from firmware import CONTROLLERS
from tests.mpy import export_drive
from tools.cli import main as lcn
from tools.mprun import ROOT, run_script

pytestmark = pytest.mark.mpy

HERE = Path(__file__).parent
TICKS = 400
SEED = 7
#: Issue 18's bound on one controller's own heap (bytes, live after a collection).
CONTROLLER_HEAP_MAX = 1024
#: Issue 18's bound on the heap of the modules main.py imports plus one controller, loaded from the
#: file system (live, bytes): 24 KB, taken as 24 KiB. Measured with MicroPython 1.27 (fourth round,
#: the Hal base class off the board): lrsf-hardcoded 20,192, hrsf-hardcoded 19,696, lrsf-rl 24,432,
#: hrsf-rl 22,368 B; third round 21,888-28,896 B, second 24,432-32,592 B (main.py on hal.tracklink
#: and hal.wire_rx), first 34,256-40,304 B (hal.link), the issue's 49,712-57,168 B (hal.wire's
#: catalog as tuples, the estimators always imported). The qstr pool grows by 320 entries (2.3 KB)
#: at the 301st runtime name (lrsf-rl has 299 in this measurement), so a few names more move a
#: figure by that much.
BUNDLE_HEAP_MAX = 24_576
#: The codec's import heap on the board (hal.wire_rx, its receiving half): 2.8-5.2 KB as constant tables
#: (a share of the qstr pool's growth included); hal.wire with the catalog's tuples took 20.6 KB.
WIRE_HEAP_MAX = 8_192
TABLES = {name: ROOT / "tables" / name / f"{name}.qt" for name in CONTROLLERS
          if hasattr(CONTROLLERS[name], "RL_STATES")}


@pytest.fixture(scope="module")
def bundles(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("export")
    out = {}
    for name in CONTROLLERS:
        argv = ["export", "--controller", name, "--target", "micropython", "--out", str(root / name)]
        if name in TABLES:
            argv += ["--qtable", str(TABLES[name])]
        assert lcn(argv) == 0
        out[name] = root / name
    return out


def run_bundle(bundle: Path, name: str, blob: Path | None, tmp_path: Path) -> tuple[int, list[tuple[int, ...]]]:
    cls = CONTROLLERS[name]
    shim = tmp_path / "__future__.py"
    shim.write_text("annotations = 1\n")  # tests/scripted.py's `from __future__ import annotations`
    files = {"/scripted.py": ROOT / "tests" / "scripted.py", "/export_drive.py": HERE / "export_drive.py",
             "/__future__.py": shim}
    if blob is not None:
        files["/qtable.qt"] = blob
    code = (f"from {cls.__module__} import {cls.__name__}\nfrom export_drive import main\n"
            f"main({cls.__name__}, {'/qtable.qt' if blob else ''!r}, {TICKS}, {SEED})\n")
    res = run_script(code, files=files, modules=bundle, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    load = int(res.lines("LOAD")[0].split()[1])
    return load, [tuple(int(x) for x in ln.split()[1:]) for ln in res.lines("ACT")]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_bundle_runs_under_micropython_with_cpythons_actions(name, bundles, tmp_path):
    bundle = bundles[name]
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert manifest["controller"] == name and manifest["micropython"]["mpy_version"] == 6
    assert sorted(p.name for p in bundle.rglob("*.py")) == ["main.py", "manifest.py"], (
        "the modules are .mpy; main.py the only source, with the freezing manifest beside it")
    blob = bundle / "qtable.qt" if name in TABLES else None
    load, acts = run_bundle(bundle, name, blob, tmp_path)
    ref_load, ref = export_drive.run(CONTROLLERS[name], blob.read_bytes() if blob else b"", TICKS, SEED)
    assert load == ref_load == (0 if blob else -2), "the exported Q-table must load (BLOB_OK)"
    assert len(acts) == TICKS
    first = next((t for t in range(TICKS) if acts[t] != tuple(ref[t])), None)
    assert first is None, f"{name}: MicroPython {acts[first]} != CPython {ref[first]} at tick {first}"
    assert len(set(acts)) > 3, "the script must exercise the controller"
    if blob is not None:  # the table is what decides: an empty store acts otherwise
        _, untrained = export_drive.run(CONTROLLERS[name], b"", TICKS, SEED)
        assert untrained != ref


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_bundle_heap_stays_within_its_bounds(name, bundles):
    size = json.loads((bundles[name] / "manifest.json").read_text())["size"]
    ctrl, imports = size["controller_heap_bytes"], size["imports_heap_bytes"]
    assert 0 < ctrl <= CONTROLLER_HEAP_MAX, f"{name}: one controller takes {ctrl:,} B of heap"
    assert 0 < imports + ctrl <= BUNDLE_HEAP_MAX, (
        f"{name}: imports {imports:,} B + controller {ctrl:,} B of heap (bound {BUNDLE_HEAP_MAX:,})")
    heap = size["module_heap"]
    assert sum(m["live"] for m in heap.values()) == imports and heap["hal.wire_rx"]["live"] <= WIRE_HEAP_MAX
    # main.py with the arena tracker never loads the radio-only estimators (the controller imports them
    # only with params.tracker = 0): in the bundle (flash), not on the heap.
    assert "firmware.cluster_estimate" in size["module_mpy_bytes"] and "firmware.cluster_estimate" not in heap
    # main.py keeps the tracker's readings in hal.tracklink over hal.wire_rx: a bus node's hal.link and the
    # whole codec (hal.wire, its encoder and catalog constants) are not loaded on the board.
    assert "hal.tracklink" in heap and "hal.wire_rx" in heap and "hal.link" not in heap and "hal.wire" not in heap
    # Nor the Hal base class (hal.base: a sentence for every call a HAL lacks): BoardHal and TrackLink do
    # without it, and hal.contract imports it only when a host asks for `Hal`.
    assert "hal.base" in size["module_mpy_bytes"] and "hal.base" not in heap
    assert imports <= size["imports_alloc_bytes"] and ctrl <= size["controller_alloc_bytes"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_freeze_manifest_lists_exactly_the_bundles_modules(name, bundles):
    bundle = bundles[name]
    tree = ast.parse((bundle / "manifest.py").read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
    assert [c.func.id for c in calls] == ["include", "freeze_mpy"]  # MicroPython's manifest functions
    freeze = calls[1]
    assert ast.literal_eval(freeze.args[0]) == "."
    frozen = ast.literal_eval(freeze.args[1])
    assert sorted(frozen) == sorted(p.relative_to(bundle).as_posix() for p in bundle.rglob("*.mpy"))
    listed = {f["path"] for f in json.loads((bundle / "manifest.json").read_text())["files"]}
    assert set(frozen) <= listed and "manifest.py" in listed and "main.py" not in frozen
