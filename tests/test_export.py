"""`lcn export`: the bundle's manifest, main.py, the C headers, the size report and the errors.

Running the MicroPython bundle is tests/mpy/test_export_mpy.py's job; here: the manifest's
sizes and SHA-256 match the files, main.py compiles with mpy-cross and keeps the firmware rules,
the C headers and the generated codec compile with gcc -Wall -Werror -std=c99 and hold exactly
the Q-table's, the lookup tables' and the parameters' values, and every refusal is one line with
exit code 2.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import pytest

from firmware import _tables
from firmware.params import Params
from hal import wire
from simhost.qtfile import read_qt
from tools.cli import main as lcn
from tools.export import BOARDS
from tools.mprun import PACKAGE, ROOT, compile_module, mpy_cross_version

HRSF_QT = ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt"
LRSF_QT = ROOT / "tables" / "lrsf-rl" / "lrsf-rl.qt"
CHECKER = ROOT.parent / "shared" / "tools" / "check_firmware.py"
GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not installed")


def export(capsys, *argv: str) -> tuple[int, str, str]:
    rc = lcn(["export", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def export_quiet(out: Path, target: str) -> tuple[Path, str]:
    """Export hrsf-rl with the shipped table; (folder, what the command printed)."""
    buf = StringIO()
    with redirect_stdout(buf):
        rc = lcn(["export", "--controller", "hrsf-rl", "--qtable", str(HRSF_QT), "--target", target, "--out", str(out)])
    assert rc == 0
    return out, buf.getvalue()


@pytest.fixture(scope="module")
def mp_bundle(tmp_path_factory) -> tuple[Path, str]:
    return export_quiet(tmp_path_factory.mktemp("mp") / "hrsf-rl", "micropython")


@pytest.fixture(scope="module")
def c_bundle(tmp_path_factory) -> tuple[Path, str]:
    return export_quiet(tmp_path_factory.mktemp("c") / "hrsf-rl", "c")


# -- MicroPython bundle ----------------------------------------------------------------------


@pytest.mark.mpy
def test_manifest_sizes_and_sha256_match_the_files(mp_bundle):
    out, _ = mp_bundle
    manifest = json.loads((out / "manifest.json").read_text())
    listed = {f["path"]: f for f in manifest["files"]}
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} - {"manifest.json"}
    assert set(listed) == on_disk
    for path, f in listed.items():
        data = (out / path).read_bytes()
        assert f["bytes"] == len(data) and f["sha256"] == hashlib.sha256(data).hexdigest(), path
    assert manifest["controller"] == "hrsf-rl" and manifest["target"] == "micropython"
    assert manifest["params"] == {f: getattr(Params(), f) for f in Params.FIELDS}
    table = read_qt(HRSF_QT)
    q = manifest["qtable"]
    assert (q["states"], q["actions"]) == (table.states, table.actions)
    assert int(q["crc32"], 16) == int.from_bytes(HRSF_QT.read_bytes()[-4:], "little")
    assert (out / "qtable.qt").read_bytes() == HRSF_QT.read_bytes()
    mp = manifest["micropython"]
    assert mp["mpy_version"] == 6 and mp["small_int_bits"] == 31 and mp["mpy_cross"] == mpy_cross_version()
    assert "hal/framing_rx.mpy" in mp["modules"] and "firmware/hrsf_rl.mpy" in mp["modules"]
    assert "hal/framing.mpy" not in mp["modules"]  # main.py only receives: the sender's half stays home
    assert "firmware/lrsf_rl.mpy" not in mp["modules"], "only the controller's own closure"
    assert "firmware/__init__.mpy" not in mp["modules"], "the registry would import every controller"


def test_mpy_cross_is_the_npm_micropythons_release():
    version = json.loads((PACKAGE / "package.json").read_text())["version"]
    assert f"MicroPython v{version} " in mpy_cross_version() + " "


@pytest.mark.mpy
def test_main_py_compiles_and_keeps_the_firmware_rules(mp_bundle, tmp_path):
    out, _ = mp_bundle
    main_py = out / "main.py"
    text = main_py.read_text()
    assert "from firmware.hrsf_rl import HrsfRl as Controller" in text
    for needed in ("ADC(", "PWM(", "UART(", "Pin(", "TICK_HZ", "# BOARD:", "class BoardHal:", "has_radio = False", ".step"):
        assert needed in text, needed
    assert compile_module(main_py, tmp_path / "main.mpy") > 0
    if CHECKER.is_file():
        spec = importlib.util.spec_from_file_location("check_firmware", CHECKER)
        checker = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(checker)
        assert checker.check_file(main_py) == []


@pytest.mark.mpy
def test_size_report_is_printed_and_written(mp_bundle):
    out, printed = mp_bundle
    report = (out / "size-report.txt").read_text()
    assert report.strip() in printed
    for b in BOARDS:
        row = next(ln for ln in report.splitlines() if ln.strip().startswith(b.name))
        assert f"/ {b.ram:,} B" in row and f"/ {b.flash:,} B" in row and re.search(r"(yes|no: .+)$", row)
    assert "Kilobot ATmega328P" in report and "no MicroPython port" in report
    assert "live heap under MicroPython" in report and "per module" in report
    for listed in ("main.py", "qtable.qt", "hal/", "firmware/", "manifest.json", "size-report.txt"):
        assert re.search(rf"^  {re.escape(listed)}\s", printed, re.M), listed


@pytest.mark.mpy
@pytest.mark.slow
def test_export_again_into_a_bundle_replaces_it(mp_bundle, tmp_path, capsys):
    out = tmp_path / "b"
    assert export(capsys, "--controller", "hrsf-rl", "--target", "micropython", "--out", str(out))[0] == 0
    rc, printed, _ = export(capsys, "--controller", "lrsf-hardcoded", "--target", "micropython", "--out", str(out))
    assert rc == 0
    assert not (out / "qtable.qt").exists() and not (out / "firmware" / "hrsf_rl.mpy").exists()
    assert (out / "firmware" / "lrsf_hardcoded.mpy").is_file()


@pytest.mark.mpy
@pytest.mark.slow
def test_a_learner_without_a_table_boots_from_zeros(tmp_path, capsys):
    rc, printed, _ = export(capsys, "--controller", "lrsf-rl", "--target", "micropython", "--out", str(tmp_path / "z"))
    assert rc == 0 and "all-zero table" in printed
    t = read_qt(tmp_path / "z" / "qtable.qt", "lrsf-rl")
    assert not any(t.values) and t.states * t.actions > 0


# -- C headers -------------------------------------------------------------------------------


@needs_gcc
def test_every_generated_c_file_compiles_with_wall_werror(c_bundle, tmp_path):
    out, _ = c_bundle
    sources = sorted(out.glob("*.c")) + sorted(out.glob("*.h"))
    assert {p.name for p in sources} >= {"lcn_tables.c", "lcn_can.c", "lcn_can.h", "lcn_tables.h",
                                        "lcn_params.h", "lcn_qtable.h"}
    for src in sources:
        res = subprocess.run([GCC, "-Wall", "-Werror", "-std=c99", "-x", "c", "-c", str(src), "-I", str(out),
                              "-o", str(tmp_path / (src.name + ".o"))], capture_output=True, text=True)
        assert res.returncode == 0, f"{src.name}: {res.stderr}"


@needs_gcc
def test_c_arrays_hold_the_tables_values(c_bundle, tmp_path):
    out, _ = c_bundle
    prog = tmp_path / "dump.c"
    prog.write_text("""
#include <stdio.h>
#include "lcn_tables.h"
#include "lcn_params.h"
#include "lcn_qtable.h"
#include "lcn_can.h"
int main(void) {
    int k;
    uint8_t frame[8];
    struct lcn_can_drive_t drive = {-123, 4567, 5, 2, 0xBEEF};
    printf("Q");
    for (k = 0; k < LCN_QTABLE_STATES * LCN_QTABLE_ACTIONS; k++) printf(" %d", lcn_qtable[k]);
    printf("\\nLENS");
    for (k = 0; k < LCN_LENS_LEN; k++) printf(" %u", (unsigned)lcn_lens[k]);
    printf("\\nEXP");
    for (k = 0; k < LCN_EXP_LEN; k++) printf(" %u", (unsigned)lcn_exp[k]);
    printf("\\nATAN");
    for (k = 0; k < LCN_ATAN_LEN; k++) printf(" %u", (unsigned)lcn_atan[k]);
    printf("\\nP");
    for (k = 0; k < LCN_PARAM_COUNT; k++) printf(" %ld", (long)lcn_params[k]);
    printf("\\nSHAPE %d %d %s %lu\\n", LCN_QTABLE_STATES, LCN_QTABLE_ACTIONS, LCN_QTABLE_CONTROLLER,
           (unsigned long)LCN_QTABLE_BLOB_CRC32);
    printf("DRIVE %d", lcn_can_drive_pack(frame, &drive, sizeof frame));
    for (k = 0; k < 8; k++) printf(" %u", (unsigned)frame[k]);
    printf("\\n");
    return 0;
}
""")
    exe = tmp_path / "dump"
    res = subprocess.run([GCC, "-Wall", "-Werror", "-std=c99", "-I", str(out), str(prog), str(out / "lcn_tables.c"),
                          str(out / "lcn_can.c"), "-o", str(exe)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    lines = {ln.split()[0]: ln.split()[1:] for ln in run.stdout.splitlines()}
    table = read_qt(HRSF_QT)
    assert [int(x) for x in lines["Q"]] == list(table.values)
    assert [int(x) for x in lines["LENS"]] == list(_tables.LENS)
    assert [int(x) for x in lines["EXP"]] == list(_tables.EXP)
    assert [int(x) for x in lines["ATAN"]] == list(_tables.ATAN)
    assert [int(x) for x in lines["P"]] == [getattr(Params(), f) for f in Params.FIELDS]
    assert lines["SHAPE"] == ["4", "3", "hrsf-rl", str(int.from_bytes(HRSF_QT.read_bytes()[-4:], "little"))]
    # cantools' codec packs a DRIVE frame byte for byte as the firmware's own codec (hal.wire) does.
    frame = bytearray(8)
    assert wire.encode(wire.M_DRIVE, [-123, 4567, 5, 2, 0xBEEF], frame) == 8
    assert [int(x) for x in lines["DRIVE"]] == [8, *frame]


def test_c_report_and_no_floats_in_the_codec(c_bundle):
    out, printed = c_bundle
    assert "size report: hrsf-rl, c (the C bundle: tables, parameters and CAN codec, not the controller)" in printed
    # It says what the bundle holds and that the controller is not in it: "fits" is the bundle's.
    report = printed[printed.index("size report: hrsf-rl, c"):]
    assert "C bundle fits" in report and "\n  holds: the lookup tables (LENS, EXP, ATAN)" in report
    assert "CAN codec" in report and "\n  not in it: the controller itself: hrsf-rl's step()" in report
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["size"]["not_in_it"].startswith("the controller itself")
    # Packing, unpacking and the raw range checks are integers only. cantools (since its PR #783)
    # also emits a `*_is_in_phys_range(double)` check per signal whatever floating_point_numbers
    # says; nothing else calls them, so a linker with --gc-sections drops them.
    for name in ("lcn_can.c", "lcn_can.h"):
        text = re.sub(r"bool \w+_is_in_phys_range\(double value\)(;|\n\{\n.*?\n\})", "", (out / name).read_text(),
                      flags=re.S)
        assert not re.search(r"\b(float|double)\b|\d\.\d", re.sub(r"/\*.*?\*/", "", text, flags=re.S)), name
    comment = (out / "lcn_qtable.h").read_text()
    assert str(HRSF_QT) in comment and "CRC-32" in comment and "#ifndef LCN_QTABLE_H" in comment


# -- errors ------------------------------------------------------------------------------------


def corrupt(tmp_path: Path) -> Path:
    data = bytearray(HRSF_QT.read_bytes())
    data[-6] ^= 0x40  # a value byte: only the CRC-32 can tell
    bad = tmp_path / "bad.qt"
    bad.write_bytes(bytes(data))
    return bad


@pytest.mark.parametrize("case,args,expect", [
    ("unknown controller", ["--controller", "nope", "--target", "c"], "invalid choice: 'nope'"),
    ("missing table", ["--controller", "hrsf-rl", "--qtable", "{tmp}/none.qt", "--target", "c"], "does not exist"),
    ("corrupt table", ["--controller", "hrsf-rl", "--qtable", "{bad}", "--target", "c"], "corrupted (CRC-32"),
    ("other controller's table", ["--controller", "hrsf-rl", "--qtable", str(LRSF_QT), "--target", "c"],
     "made for another controller"),
    ("table for a hard-coded controller", ["--controller", "hrsf-hardcoded", "--qtable", str(HRSF_QT),
                                           "--target", "c"], "hrsf-hardcoded does not learn"),
    ("out dir under a file", ["--controller", "hrsf-hardcoded", "--target", "c", "--out", "{tmp}/file/sub"],
     "cannot create"),
    ("out dir not empty", ["--controller", "hrsf-hardcoded", "--target", "c", "--out", "{tmp}"],
     "not empty and holds no earlier bundle"),
])
def test_errors_are_one_line_and_exit_2(case, args, expect, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    argv = [a.format(tmp=tmp_path, bad=corrupt(tmp_path)) for a in args]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    rc, out, err = export(capsys, *argv)
    assert rc == 2, case
    assert len(err.strip().splitlines()) == 1 and err.startswith("lcn export: error: "), err
    assert expect in err, err
    assert not (tmp_path / "out").exists(), "nothing is written when the inputs are refused"


def test_missing_mpy_cross_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    monkeypatch.setenv("PATH", str(tmp_path))
    rc, _, err = export(capsys, "--controller", "hrsf-hardcoded", "--target", "micropython",
                        "--out", str(tmp_path / "out"))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith("lcn export: error: mpy-cross is missing")
    assert not (tmp_path / "out").exists()


def test_without_micropython_the_ram_figure_is_an_estimate_and_says_so(tmp_path, capsys, monkeypatch):
    from tools import mprun

    def missing() -> str:
        raise mprun.MicroPythonMissing("node is not on PATH")

    monkeypatch.setattr(mprun, "node", missing)
    rc, printed, _ = export(capsys, "--controller", "hrsf-rl", "--qtable", str(HRSF_QT), "--target", "micropython",
                            "--out", str(tmp_path / "est"))
    assert rc == 0
    assert "RAM: estimated: the controller's state" in printed and "not measured (node is not on PATH)" in printed
