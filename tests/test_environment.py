"""What the tests run on is what users install: the venv equals the committed lock, the lock
covers every declared dependency, and an unsupported Python is refused in one line."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tools.lockdiff import differences, read_pins

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
DEVLOCK = ROOT / "requirements-dev.lock"

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _names(reqs: list[str]) -> set[str]:
    return {re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9._-]+", r).group(0)).lower() for r in reqs
            if "python_version < '3.11'" not in r}


def test_every_declared_dependency_is_pinned_with_hashes():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime, dev = read_pins(LOCK), read_pins(DEVLOCK)
    assert _names(project["dependencies"]) <= set(runtime)
    assert _names(project["optional-dependencies"]["dev"]) <= set(dev)
    assert {k: v for k, v in dev.items() if k in runtime} == runtime  # the dev lock is the runtime lock, plus
    text = LOCK.read_text()
    assert text.count("--hash=sha256:") >= len(runtime)
    assert {"pip", "setuptools", "wheel"} <= set(runtime)  # the installer and the build backend too


def test_this_environment_is_the_lock():
    if (ROOT / ".venv-latest") in Path(sys.prefix).parents or Path(sys.prefix).name == ".venv-latest":
        pytest.skip("make test-latest runs on the newest releases on purpose")
    assert differences(read_pins(DEVLOCK)) == []


def test_lockdiff_names_a_drifted_package(tmp_path, capsys):
    from tools import lockdiff

    lock = tmp_path / "x.lock"
    lock.write_text("numpy==0.0.1 \\\n    --hash=sha256:00\npymunk==7.4.0 ; sys_platform == 'linux'\n")
    assert read_pins(lock) == {"numpy": "0.0.1", "pymunk": "7.4.0"}
    assert lockdiff.main([str(lock)]) == 0
    out = capsys.readouterr().out
    assert "numpy: lock 0.0.1, installed " in out


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_an_unsupported_python_is_refused_in_one_line(tmp_path):
    fake = tmp_path / "python3.10"
    fake.write_text("#!/bin/sh\nshift\nexec " + sys.executable +
                    " -c \"import sys; sys.version_info = (3, 10, 4, 'final', 0); exec(sys.argv[1])\" \"$1\"\n")
    fake.chmod(0o755)
    res = subprocess.run(["make", "-s", "-C", str(ROOT), "check-python", f"PYTHON={fake}"], capture_output=True,
                         text=True)
    assert res.returncode != 0
    line = [ln for ln in res.stderr.splitlines() if ln.startswith("make: lcn-swarm")]
    assert line == [f"make: lcn-swarm supports Python 3.11 to 3.13 and {fake} is 3.10: install one of those and "
                    "run make PYTHON=python3.12 (for example)"]
    ok = subprocess.run(["make", "-s", "-C", str(ROOT), "check-python", f"PYTHON={sys.executable}"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
