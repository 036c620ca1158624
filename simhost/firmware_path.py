"""Which firmware the host runs: the interpreted sources, or the compiled fast path.

The fast path is the same firmware/*.py compiled by mypyc into build/compiled/ (`make compiled`,
tools/compiled.py), with hal/crc.py (HAL_MODULES: the CRC-32 of the Q-table blobs) and six
modules of the host compiled beside it (HOST_MODULES): the
simulator's HAL (simhost/simhal.py), so that the firmware's HAL calls are native calls too,
the floor field (simhost/field.py), whose plain-Python sampling is a third of a small swarm's
sensor frame, the metrics (simhost/metrics.py), whose plain-Python union of discs a small
swarm's coverage (the learners ask for it every tick) and metrics run, and the neighbour search
(simhost/spatial.py), whose plain-Python union-find labels the clusters of up to 512 edges; the
sensors (simhost/sensors.py, simhost/batch_sensors.py), whose plain-Python frames small swarms
build, and whose SensorFrame every HAL call reads.
`select()` chooses before anything imports `firmware` or those modules; simhost/__init__,
tools/__init__ and tests/conftest call it, so every host that loads firmware (simhost.sim,
simhost.node, the HIL nodes in their own processes, training, `--jobs` workers) chooses alike:

- LCN_FIRMWARE unset (or "auto"): compiled when build/compiled/ holds a build whose recorded
  hash matches today's sources (firmware/, hal/, SOURCE_FILES and the recipe), else
  interpreted; a stale build is never used, and `describe()` says why in one line;
- LCN_FIRMWARE=interpreted or compiled forces one; compiled with no usable build is a one-line
  error (SystemExit), not a quiet fall-back.

The choice is written back to os.environ["LCN_FIRMWARE"], so that a child process (a node, a
pool worker) loads the same path even if the build changes under it. `describe()` reports what
was actually imported ("compiled (mypyc 2.4.1)", "interpreted", "interpreted (the compiled build
is stale: ...)"): `lcn bench` prints it and tools/provenance.py records it in every summary.

Host code: imports only the standard library (it runs before firmware, numpy or pymunk load).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import sysconfig
from pathlib import Path

ENV = "LCN_FIRMWARE"
CHOICES = ("auto", "interpreted", "compiled")
ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "compiled"
MANIFEST = "BUILD.json"
#: The packages whose sources a build is checked against: firmware is compiled, hal is what it
#: was type-checked against; and the recipe that marks and compiles them. A change to any makes
#: the build stale.
SOURCE_PACKAGES = ("firmware", "hal")
RECIPE = "tools/compiled.py"
#: The host's modules compiled with the firmware (the HAL it calls, the field the sensors sample,
#: the metrics, whose plain-Python union of discs a small swarm's coverage and metrics run every
#: tick, the neighbour search, whose plain-Python union-find labels clusters of up to 512 edges,
#: the sensors, whose plain-Python frame a small swarm builds every tick and whose SensorFrame
#: every HAL call reads, and the batch's frames, each arena's built in plain Python), loaded from
#: BUILD/simhost/ (the rest of simhost from the checkout).
HOST_MODULES = ("simhost/simhal.py", "simhost/field.py", "simhost/metrics.py", "simhost/spatial.py",
                "simhost/sensors.py", "simhost/batch_sensors.py")
#: The HAL modules compiled with the firmware (the rest of hal/ stays interpreted), loaded from
#: BUILD/hal/: hal/crc.py, whose bit-at-a-time CRC-32 (firmware.qtable's blobs, a learning robot's
#: table at boot and at every save) took ~3 ms of each RL trial interpreted. hal/ is in
#: SOURCE_PACKAGES, so its sources make a build stale like the firmware's.
HAL_MODULES = ("hal/crc.py",)
#: The host files a build is checked against besides SOURCE_PACKAGES: the compiled host modules,
#: the modules whose types they were compiled against (the frame's lists, the radio's inboxes),
#: the types table of the copies, and the recipe.
SOURCE_FILES = HOST_MODULES + ("simhost/radio.py", "tools/compiled_types.py", RECIPE)

_state: dict[str, str] = {}


def sources_sha256(root: Path = ROOT) -> str:
    """sha256 over the names and bytes of every .py file of SOURCE_PACKAGES and of SOURCE_FILES."""
    h = hashlib.sha256()
    files = [p for pkg in SOURCE_PACKAGES for p in sorted((root / pkg).rglob("*.py"))]
    files += [root / f for f in SOURCE_FILES]
    for p in files:
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes() if p.is_file() else b"(missing)")
        h.update(b"\0")
    return h.hexdigest()


def build_problem(build: Path = BUILD, root: Path = ROOT) -> str | None:
    """None when `build` holds a usable compiled firmware for today's sources and this Python;
    else why not, in words that fit after "the compiled build ..."."""
    try:
        manifest = json.loads((build / MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return "is not built: run make compiled"
    except (OSError, ValueError) as exc:
        return f"has an unreadable {build / MANIFEST} ({exc}): run make compiled"
    if not isinstance(manifest, dict):
        return f"has a malformed {build / MANIFEST}: run make compiled"
    if manifest.get("ext_suffix") != sysconfig.get_config_var("EXT_SUFFIX"):
        return f"is for another Python ({manifest.get('ext_suffix')}): run make compiled"
    if manifest.get("sources_sha256") != sources_sha256(root):
        return (f"is stale (firmware/, hal/, {', '.join(SOURCE_FILES[:-1])} or {RECIPE} changed since it was built): "
                "run make compiled")
    if not all((build / Path(m).with_suffix(sysconfig.get_config_var("EXT_SUFFIX") or ".so")).is_file()
               for m in manifest.get("modules", ["missing"])):
        return "is incomplete: run make compiled"
    return None


def resolve(env: str | None, build: Path = BUILD, root: Path = ROOT) -> tuple[str, str]:
    """(path, note) for an LCN_FIRMWARE value: path "compiled" or "interpreted", note "" or
    one line on why the build was not used. SystemExit (one line) for a forced compiled path
    with no usable build, or a value that is none of CHOICES."""
    want = (env or "auto").strip().lower()
    if want not in CHOICES:
        raise SystemExit(f"lcn: {ENV}={env!r} is not one of {', '.join(CHOICES)}: "
                         f"set it to one of them, or unset it")
    if want == "interpreted":
        return "interpreted", ""
    problem = build_problem(build, root)
    if problem is None:
        return "compiled", ""
    if want == "compiled":
        raise SystemExit(f"lcn: {ENV}=compiled, but the compiled firmware in {build} {problem}, "
                         f"or unset {ENV} to run the interpreted firmware")
    return "interpreted", "" if problem.startswith("is not built") else f"the compiled build {problem}"


def select() -> str:
    """Choose the firmware path once per process (before `firmware` is imported) and return it."""
    if "path" in _state:
        return _state["path"]
    path, note = resolve(os.environ.get(ENV))
    if path == "compiled" and "firmware" not in sys.modules:
        # Chosen before the imports below: simhost/__init__ (when simhost is not imported yet)
        # calls select() again, which must return at once.
        _state.update(path=path, note=note)
        # simhost is the checkout's package (this module's, being imported): its compiled
        # modules (HOST_MODULES) are found first in the build's simhost/, the rest in the checkout.
        # Before firmware: the compiled firmware imports the compiled SimHal (tools/compiled.py).
        import simhost

        simhost.__path__.insert(0, str(BUILD / "simhost"))
        # Likewise hal's compiled modules (HAL_MODULES), before the compiled firmware imports them
        # (a hal module imported before this point stays interpreted: the same results).
        import hal

        hal.__path__.insert(0, str(BUILD / "hal"))
        # Imported here and now: the package's __path__ is then the build's, and every later
        # `import firmware.x` follows it, whatever else is put before it on sys.path later
        # (pytest puts the checkout there).
        sys.path.insert(0, str(BUILD))
        import firmware  # noqa: F401
    _state.update(path=path, note=note)
    os.environ[ENV] = path  # children (nodes, pool workers) load the same path
    return path


def _loaded_as(module: str) -> str:
    """"compiled" or "interpreted": what `module` was imported as (it imports it if need be)."""
    import importlib

    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return "compiled" if (importlib.import_module(module).__file__ or "").endswith(suffix) else "interpreted"


def loaded() -> str:
    """"compiled" or "interpreted": what `firmware` was imported as (it imports it if need be)."""
    return _loaded_as("firmware.orbit")  # a plain module: the package's __init__ may be either


def loaded_hal() -> str:
    """"compiled" or "interpreted": what simhost.simhal was imported as (it imports it if need be)."""
    return _loaded_as("simhost.simhal")


def describe() -> str:
    """One line for headers and provenance: the path that runs, and why the build was not used."""
    select()
    path = loaded()
    if path == "compiled":
        try:
            manifest = json.loads((BUILD / MANIFEST).read_text(encoding="utf-8"))
            return f"compiled (mypyc {manifest.get('mypy', '?')})"
        except (OSError, ValueError):
            return "compiled"
    note = _state.get("note")
    return f"interpreted ({note})" if note else "interpreted"
