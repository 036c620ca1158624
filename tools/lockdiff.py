"""`python -m tools.lockdiff LOCK`: which installed packages differ from a lock file's pins.

`make test-latest` prints this before its tests, so that a failure there reads as "pymunk
7.4.0 -> 7.5.0 moved the trajectories", not as a list of failed assertions. Reads the lock's
`name==version` lines only (hashes and markers ignored); prints one line per difference, or
that there is none. Always exits 0: it informs, the tests decide.

Host code, the standard library and `packaging` only; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)\s*(?:;\s*([^\\]+?))?\s*\\?$")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_pins(path: Path) -> dict[str, str]:
    """{normalized name: version} of every `name==version` line of a pip/uv lock whose
    environment marker (if any) holds for this interpreter."""
    from packaging.markers import Marker  # a dependency of matplotlib, so in every lcn venv

    pins = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        m = _PIN.match(line.strip())
        if m and (m.group(3) is None or Marker(m.group(3)).evaluate()):
            pins[_norm(m.group(1))] = m.group(2)
    return pins


def differences(pins: dict[str, str]) -> list[str]:
    """'name: lock X, installed Y' for each pinned package installed at another version."""
    out = []
    for name, want in sorted(pins.items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
        if have != want:
            out.append(f"{name}: lock {want}, installed {have}")
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tools.lockdiff requirements-dev.lock", file=sys.stderr)
        return 2
    path = Path(argv[0])
    try:
        pins = read_pins(path)
    except OSError as exc:
        print(f"lockdiff: cannot read {path}: {exc.strerror}", file=sys.stderr)
        return 2
    diff = differences(pins)
    print(f"versions that differ from {path} ({len(diff)}):" if diff else f"every installed package matches {path}")
    for line in diff:
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
