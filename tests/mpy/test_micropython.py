"""The firmware on real MicroPython: same decisions as CPython, no allocation in step(), bytecode.

For every controller in firmware.CONTROLLERS, a 2,000-tick x 8-robot simulation is recorded in
CPython (`--record-io`), then replayed robot by robot under the WebAssembly MicroPython (a 32-bit
port: small ints have 31 bits, so a wider intermediate would be a heap allocation), from the
.mpy bytecode mpy-cross made, every step() inside micropython.heap_lock(). Every drive(), led()
and store_write() must equal CPython's, call for call, and a learning robot's Q-table must end
byte for byte equal to CPython's.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firmware import CONTROLLERS
from simhost.qtfile import encode_blob
from simhost.scenario import Scenario
from simhost.sim import Simulation
from tools.alloc_scan import allocating_constructs
from tools.mprun import REPLAY_MAIN, ROOT, compile_mpy, module_closure, run_script

pytestmark = pytest.mark.mpy

TICKS = 2000
ROBOTS = 8
HERE = Path(__file__).parent
REPLAY = REPLAY_MAIN.read_text()


def parse(line: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


@pytest.fixture(scope="session")
def mpy_build(tmp_path_factory) -> tuple[Path, dict[str, int]]:
    out = tmp_path_factory.mktemp("mpy")
    return out, compile_mpy(out)


@pytest.fixture(scope="session")
def recordings(tmp_path_factory) -> dict[str, tuple[Path, list[str]]]:
    """controller -> (recording file, each robot's final Q-table blob as hex, or '-')."""
    out = tmp_path_factory.mktemp("rec")
    recs = {}
    for name in CONTROLLERS:
        # save_ticks = 500: the learners write their tables during the replay (store_write compared).
        sc = Scenario(controller=name, ticks=TICKS, robots=ROBOTS, seed=11, save_ticks=500)
        sim = Simulation(sc, record_io=True)
        sim.run(record_every=100)
        path = sim.save_recording(out / f"{name}.lcnr")
        tables = []
        for c in sim.controllers:
            lr = getattr(c, "learner", None)
            tables.append("-" if lr is None else encode_blob(name, lr.q.states, lr.q.actions, lr.q.values).hex())
        recs[name] = (path, tables)
    return recs


def test_micropython_is_the_real_32_bit_port(mp_report):
    res = run_script(
        "import sys, micropython\n"
        "print('IMPL', sys.implementation.name, sys.version)\n"
        "def width():\n"
        "    a = 1 << 29\n"
        "    micropython.heap_lock()\n"
        "    try:\n"
        "        b = a - 1 + a\n"
        "        ok = 1\n"
        "        c = a + a\n"
        "        ok = 2\n"
        "    except MemoryError:\n"
        "        pass\n"
        "    micropython.heap_unlock()\n"
        "    return ok\n"
        "print('WIDTH', width())\n"
    )
    assert res.returncode == 0, res.stderr
    impl = res.lines("IMPL")[0].split(" ", 2)
    assert impl[1] == "micropython"
    mp_report["version"] = impl[2]
    # 2**30 - 1 is a small int, 2**30 is not: the 31-bit small ints of a 32-bit board.
    assert res.lines("WIDTH") == ["WIDTH 1"]


def test_every_hal_and_firmware_module_compiles_with_mpy_cross(mpy_build):
    _, sizes = mpy_build
    for pkg in ("hal", "firmware"):
        for src in (ROOT / pkg).glob("*.py"):
            assert sizes.get(f"{pkg}.{src.stem}", 0) > 0, src


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_replay_under_micropython_equals_cpython_without_allocating(name, recordings, mpy_build, mp_report):
    path, tables = recordings[name]
    modules, sizes = mpy_build
    res = run_script(REPLAY + "\nmain('/rec.lcnr', None)\n", files={"/rec.lcnr": path}, modules=modules)
    assert res.returncode == 0, res.stderr[-2000:]
    src = ROOT / Path(*CONTROLLERS[name].__module__.split(".")).with_suffix(".py")
    failure = describe_failure(name, src, res)
    assert not failure and not res.lines("ERROR"), failure or res.lines("ERROR")[:3]
    results = [parse(ln) for ln in res.lines("RESULT")]
    assert len(results) == ROBOTS
    calls = 0
    for r in results:
        k = int(r["robot"])
        assert r["mismatch"] == "0", (
            f"{name} robot {k} diverged at tick {r['tick']}, actuator call {r['call']}: "
            f"expected event code {r['code']}")
        assert r["done"] == "1" and int(r["ticks"]) == TICKS
        assert r["table"] == tables[k], f"{name} robot {k}: Q-table differs from CPython's"
        calls += int(r["calls"])
    assert calls >= 2 * TICKS * ROBOTS  # at least a drive() and a led() per step
    heap = max(int(parse(ln)["bytes"]) for ln in res.lines("HEAP"))
    module = CONTROLLERS[name].__module__
    flash = sum(sizes[m] for m in module_closure(module) if m in sizes)
    mp_report["rows"].append((name, TICKS * ROBOTS, calls, flash, heap))
    assert 0 < heap < 4096


@pytest.mark.parametrize("fixture,cls,expect", [
    ("bad_float", "BadFloat", r"bad_float\.py:11: float literal 0\.5"),
    ("bad_list", "BadList", r"bad_list\.py:11: list display"),
    ("bad_typing", "BadTyping", r"typing"),
])
def test_a_bad_controller_fails_with_a_message_naming_the_fault(fixture, cls, expect, recordings):
    path, _ = recordings["hrsf-hardcoded"]
    src = HERE / "bad" / f"{fixture}.py"
    code = REPLAY + f"\nfrom firmware.{fixture} import {cls}\nmain('/rec.lcnr', {cls})\n"
    res = run_script(code, files={"/rec.lcnr": path, f"/firmware/{fixture}.py": src})
    message = describe_failure(fixture, src, res)
    assert message, f"{fixture} was not caught"
    assert re.search(expect, message), message


def describe_failure(name: str, src: Path, res) -> str:
    """The one-line verdict a firmware author sees, or '' if the controller passed."""
    if res.returncode != 0:
        last = [ln for ln in res.stderr.splitlines() if ln.strip()][-1:]
        return f"{name}: does not run on MicroPython: {last[0] if last else res.stderr}"
    mem = res.lines("MEMERR")
    if mem:
        where = "; ".join(allocating_constructs(src)) or "no allocating construct found in its source"
        info = parse(mem[0])
        return f"{name}: step() allocates (MemoryError under heap_lock at tick {info['tick']}, robot {info['robot']}): {where}"
    return ""


def test_integer_widths_stay_in_31_bits_at_the_extremes():
    """The products the issue names, at their worst inputs, under heap_lock on the 32-bit port."""
    code = """
import micropython
from array import array
from firmware.qtable import QTable, crc32_write
from firmware.reward import reward_q10, estimate_coverage_q10
from firmware.geometry import lens_frac, exp_q10, atan2_mrad, wrap_mrad

class H:
    def rand(self):
        return 65535

def extremes():
    q = QTable(H(), 2, 2, 256, 256, 65535)
    buf = bytearray(64)
    dist = array("H", [0, 0, 0, 0, 0, 0, 0])
    micropython.heap_lock()
    try:
        for v in (32767, -32768):
            for k in range(4):
                q.values[k] = v
            q.update(0, 0, 1024 if v > 0 else -1024, 1)
            q.choose(0)
        reward_q10(100000, 1024, 100000)
        reward_q10(1, 0, 100000)
        estimate_coverage_q10(100000, dist, 7, 8000, 100000)
        lens_frac(65535, 8000)
        lens_frac(15999, 8000)
        lens_frac(1, 1)
        exp_q10(16384)
        atan2_mrad(-32768, -32767)
        atan2_mrad(32767, 1)
        wrap_mrad(6282 * 2)
        crc32_write(buf, 60, buf, 60)
    except MemoryError:
        micropython.heap_unlock()
        return "allocated"
    micropython.heap_unlock()
    return "ok"

print("WIDTHS", extremes())
"""
    res = run_script(code)
    assert res.returncode == 0, res.stderr
    assert res.lines("WIDTHS") == ["WIDTHS ok"]


@pytest.mark.slow
def test_lcn_replay_runs_a_recording_under_micropython(recordings, capsys):
    from tools.cli import main as lcn

    path, _ = recordings["lrsf-hardcoded"]
    assert lcn(["replay", str(path)]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert "replayed under MicroPython" in last and "heap-locked" in last and last.endswith("all equal")


@pytest.mark.slow
@pytest.mark.parametrize("layout, controller, seed, counter", [
    ("walls-off-orbit", "lrsf-hardcoded", 3, "sidesteps"),  # LRSF's sidestep round an obstacle
    ("measured-on-orbit", "hrsf-hardcoded", 0, "detours"),  # HRSF's detour (issue 15's measured layout)
])
def test_obstacle_paths_replay_under_micropython_without_allocating(tmp_path, mpy_build, layout, controller, seed,
                                                                    counter):
    """The obstacle paths of the hard-coded controllers (they never fire in the obstacle-free
    recordings above), on a layout where they do: same calls as CPython, heap locked."""
    from simhost.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "obstacles" / f"{layout}.toml").with_overrides(
        controller=controller, ticks=TICKS, robots=ROBOTS, seed=seed)
    sim = Simulation(sc, record_io=True)
    sim.run(record_every=100)
    assert sum(getattr(c, counter) for c in sim.controllers) > 0  # the path under test ran
    path = sim.save_recording(tmp_path / f"{layout}.lcnr")
    modules, _ = mpy_build
    res = run_script(REPLAY + "\nmain('/rec.lcnr', None)\n", files={"/rec.lcnr": path}, modules=modules)
    assert res.returncode == 0, res.stderr[-2000:]
    assert not res.lines("ERROR"), res.lines("ERROR")[:3]
    results = [parse(ln) for ln in res.lines("RESULT")]
    assert len(results) == ROBOTS
    for r in results:
        assert r["mismatch"] == "0", f"robot {r['robot']} diverged at tick {r['tick']}, call {r['call']}"
        assert r["done"] == "1" and int(r["ticks"]) == TICKS
