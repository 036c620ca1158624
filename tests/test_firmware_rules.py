"""The firmware rules, checked statically: hal/ and firmware/ import nothing a board lacks.

The project's shared checker (../shared/tools/check_firmware.py, beside the repository in the
team's checkout and in CI) flags foreign imports, float literals, `/` and float(); it is run
when present. Independently of it, every hal/ and firmware/ module must import in a Python
whose host-only packages are blocked.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKER = ROOT.parent / "shared" / "tools" / "check_firmware.py"
HOST_ONLY = ("numpy", "scipy", "pymunk", "can", "serial", "cantools", "matplotlib", "typing",
             "dataclasses", "enum", "abc", "functools", "simhost", "tools")


def firmware_modules() -> list[str]:
    mods = []
    for d in ("hal", "firmware"):
        for p in sorted((ROOT / d).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            mods.append(".".join(rel.parts[:-1]) if rel.name == "__init__" else ".".join(rel.parts))
    return mods


@pytest.mark.skipif(not CHECKER.is_file(), reason="the shared checker is not beside this checkout")
def test_shared_firmware_checker_reports_no_problems():
    out = subprocess.run([sys.executable, str(CHECKER), str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 problems" in out.stdout


def test_hal_and_firmware_import_with_host_packages_blocked():
    blocked = ", ".join(repr(m) for m in HOST_ONLY)
    mods = firmware_modules()
    assert "firmware.hrsf_hardcoded" in mods and "hal.contract" in mods
    code = (
        "import sys\n"
        f"for m in ({blocked},): sys.modules[m] = None\n"
        f"import importlib\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
