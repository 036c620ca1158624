"""What a result was made with: lcn's version, the git commit, and the versions of the libraries
that decide its numbers (Python, numpy, pymunk and its Chipmunk, scipy, python-can, MicroPython),
and which firmware path ran (interpreted, or compiled by mypyc: simhost/firmware_path.py).

`provenance()` is written into every summary.json, report.md and `lcn bench --json`, and
`lcn --version` prints it, so that a number can always be traced to the environment it came
from (a new pymunk once moved every robot without a word: see simhost/world.py).

Nothing here fails: a library or tool that is missing is reported as "not installed" and a
folder that is not a git checkout as commit null.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import json
import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from simhost.firmware_path import describe

ROOT = Path(__file__).resolve().parents[1]
#: The npm MicroPython that the replay and the firmware tests run under (package-lock.json).
_MP_PACKAGE_JSON = ROOT / "node_modules" / "@micropython" / "micropython-webassembly-pyscript" / "package.json"

#: Distribution names whose versions are recorded, in the order they are printed.
LIBRARIES = ("numpy", "pymunk", "scipy", "python-can", "cantools", "pyserial", "mpy-cross")


def _dist_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def _git(*args: str) -> str | None:
    try:
        res = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def _micropython_version() -> str:
    try:
        return str(json.loads(_MP_PACKAGE_JSON.read_text())["version"]) + " (npm webassembly)"
    except (OSError, ValueError, KeyError):
        return "not installed"


def provenance() -> dict:
    """{"lcn": ..., "git_commit": ... or None, "git_dirty": bool or None, "python": ...,
    "chipmunk": ..., "micropython": ..., and one key per name in LIBRARIES} (a fresh copy)."""
    return dict(_provenance())


@lru_cache(maxsize=1)
def _provenance() -> dict:
    commit = _git("rev-parse", "HEAD")
    dirty = None
    if commit is not None:
        status = _git("status", "--porcelain", "--untracked-files=no")
        dirty = bool(status) if status is not None else None
    try:
        import pymunk

        chipmunk = str(pymunk.chipmunk_version)
    except ImportError:  # pragma: no cover - pymunk is a dependency
        chipmunk = "not installed"
    out: dict = {
        "lcn": _dist_version("lcn-swarm"),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": f"{platform.python_version()} ({platform.python_implementation()})",
    }
    for name in LIBRARIES:
        out[name] = _dist_version(name)
    out["chipmunk"] = chipmunk
    out["micropython"] = _micropython_version()
    out["firmware"] = describe()
    return out


def version_lines() -> list[str]:
    """`lcn --version`: the first line lcn and the commit, then one library a line."""
    p = provenance()
    commit = p["git_commit"]
    head = f"lcn {p['lcn']}"
    if commit:
        head += f" (git {commit[:12]}{', modified' if p['git_dirty'] else ''})"
    lines = [head, f"python {p['python']}"]
    lines += [f"{k} {p[k]}" for k in (*LIBRARIES, "chipmunk", "micropython", "firmware")]
    return lines


def markdown_lines() -> list[str]:
    """The same, as a markdown bullet list for report.md."""
    return [f"- {line}" for line in version_lines()]
