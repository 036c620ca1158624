"""`lcn export --target micropython`: the bundle's .mpy files run under real MicroPython.

For every controller, the bundle (only its own .mpy modules: the runner's --modules is the bundle
folder, not the repository) is imported under the WebAssembly MicroPython, the controller boots
from the exported qtable.qt, and 400 step() calls against tests/scripted.py's ScriptedHal with
scripted readings (tests/mpy/export_drive.py) must give CPython's drive() and led() calls,
tick for tick.
"""

from __future__ import annotations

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
    assert [p.name for p in bundle.rglob("*.py")] == ["main.py"], "the modules are .mpy, main.py the only source"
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
