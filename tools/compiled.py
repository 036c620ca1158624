"""`make compiled` (python -m tools.compiled): the firmware compiled by mypyc, for the host only.

    python -m tools.compiled            # build build/compiled/ unless it is current
    python -m tools.compiled --check    # exit 0 when the build is current, 1 (one line) if not

Every firmware/*.py, hal/crc.py (`firmware_path.HAL_MODULES`: the Q-table blobs' CRC-32), and the
host modules of `firmware_path.HOST_MODULES` (the simulator's HAL,
simhost/simhal.py, the floor field, simhost/field.py, and the plain-Python frames, metrics and
union-find of small swarms: sensors.py, batch_sensors.py, metrics.py, spatial.py), is copied to
build/compiled-src/ and compiled there with mypyc into C extension modules under
build/compiled/firmware/, build/compiled/hal/ and build/compiled/simhost/; simhost/firmware_path.py then loads them
in place of the sources when their recorded hash (BUILD.json) still matches firmware/, hal/,
`firmware_path.SOURCE_FILES` and this recipe. The HAL is compiled so that the firmware's eight
or so HAL calls a robot-step are calls of native methods, not of interpreted functions; the field
because its bilinear sampling (`Field.readings_around`) is a third of an 8-robot sensor frame;
the frames, metrics and union-find because small swarms run them in plain Python every tick.
The C is compiled with -ffp-contract=off: the host modules' floats must be Python's, bit for bit,
and a compiler may otherwise fuse a * b + c into one FMA (clang, and gcc on a target with FMA).
The rest of hal/ and of simhost/ is copied beside them for the type checks only (hal/base.py
marked as well: SimHal's class constants override those of its base, Hal) and stays interpreted.

The copies differ from the sources in four mechanical ways, line for line (`mark_for_mypyc`):
a class-body constant (`NAME = ...`, `STATE_NAMES = (...)`, ...) gets the annotation `: "ClassVar"`,
since mypyc's native classes otherwise make such a name a per-instance default and `cls.NAME`
on the class would stop working; every class gets `@mypyc_attr(allow_interpreted_subclasses=True)`
on the blank line above it, since tests and users subclass controllers in interpreted code; in
firmware/, `self.hal = hal` becomes `self.hal: "Union[SimHal, Any]" = hal`, so that each HAL
call is one type check and a native (vtable) call of the compiled SimHal, or of an interpreted
subclass's override (RecordingSimHal), and the generic call for any other HAL (ReplayHal, a
node's LinkHal, a test's duck-typed double), which the attribute still accepts; and a
module-level `NAME = const(value)` becomes `NAME: "Final" = value`, as do the int constants of
FINAL_CONSTANTS (LED_RED, OBSTACLE_LEFT, ...) in their type-check copies, so that mypyc puts
the values into the C as literals instead of looking each name up in the module's globals and
doing generic arithmetic on it (const() is the identity on CPython: the same values). The
imports these need go at the end of the module (the compiled firmware imports simhost.simhal;
simhost/firmware_path.py sets up simhost's build path before it imports firmware). The
firmware itself may not import typing (MicroPython lacks it). Nothing else changes: the golden
traces (tests/test_golden_traces.py, tests/test_compiled.py) prove the compiled firmware makes
the same trajectories, call for call, as the interpreted one.

And the types (`annotate`, tools/compiled_types.py): the int arguments and return values of the
firmware's functions written into their def lines, every `params` typed as the compiled Params,
`hal.compat.zeros` an array of ints, and the HAL's other branch the AnyHal protocol instead of
Any (its calls return ints), so that a robot-step's arithmetic is native: the firmware stage
went from 0.92 / 1.14 / 1.17 to 0.65 / 0.76 / 0.89 us a robot-step at 8 / 512 / 4,096 robots
(CPU time of the main thread, the better of 2 runs each, the bench's scenarios); `FINAL_LISTS` makes
the lookup tables C statics; `GLOBAL_TYPES` and `TYPE_IMPORTS` type hal/crc.py's buffer and nibble
table (CRC-32 of 1,200 bytes: 1,380 us interpreted, 130 compiled). Measured in the README (Speed: the compiled firmware): the typed HAL calls and constants took the firmware stage from
1.07 / 1.25 / 1.40 to 0.90 / 1.09 / 1.23 us a robot-step at 8 / 512 / 4,096 robots (CPU time,
the best of 5 interleaved rounds).

No C compiler, or no mypy: one line on stderr and exit status 3, so that `make test` can go on
with the interpreted firmware (in CI, with CI set, it fails instead).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from simhost.firmware_path import BUILD, HAL_MODULES, HOST_MODULES, MANIFEST, ROOT, build_problem, sources_sha256
from tools.compiled_types import (FINAL_LISTS, GLOBAL_TYPES, HAL_PROTOCOL, HAL_PROTOCOL_MODULE, PARAMS_TYPE,
                                  SIGNATURES, TYPE_IMPORTS)

SRC = ROOT / "build" / "compiled-src"
#: mypy's --check-untyped-defs lets mypyc infer local and attribute types (ints, the helper
#: objects) in the firmware's un-annotated methods instead of treating every value as object;
#: --follow-imports=silent: the modules a compiled one imports (simhost.sensors, numpy, ...) give
#: their types, their own type errors are not this build's.
MYPY_FLAGS = ("--check-untyped-defs", "--follow-imports=silent")
#: Copied unmarked for the type checks only, except these (whose classes compiled ones subclass).
TYPECHECK_MARKED = ("hal/base.py",)
#: The HAL modules whose module-level int constants (LED_RED = 1, OBSTACLE_LEFT = 1, ...) the
#: copies declare Final, so that mypyc puts their values into the compiled firmware as literals.
FINAL_CONSTANTS = ("hal/contract.py", "hal/palette.py")
NO_COMPILER = 3


#: The firmware's `self.hal = hal` (a controller or helper keeping its HAL), typed in the copies.
_HAL_ATTR = re.compile(r"^(\s*)self\.hal\s*=\s*hal\s*$")


def mark_for_mypyc(text: str, native_hal: bool = False, literal_finals: bool = False,
                   hal_other: str = "Any") -> str:
    """The source marked for mypyc, line for line: every class-body `NAME = value` becomes
    `NAME: "ClassVar" = value`, and every class gets `@mypyc_attr(allow_interpreted_subclasses=True)`
    on the (blank) line above it; the imports of both go at the end of the module. With native_hal,
    `self.hal = hal` is typed Union[SimHal, hal_other] (hal_other: "Any", or the AnyHal protocol of
    tools/compiled_types.py, which stage_sources uses)."""
    lines = text.split("\n")
    classes = 0
    for node in ast.walk(ast.parse(text)):
        if not isinstance(node, ast.ClassDef):
            continue
        classes += 1
        top = min([node.lineno] + [d.lineno for d in node.decorator_list]) - 1
        indent = re.match(r"\s*", lines[top]).group(0)
        if top == 0 or lines[top - 1].strip():
            raise SystemExit(f"make compiled: class {node.name} (line {node.lineno}) needs a blank line above it")
        lines[top - 1] = f"{indent}@mypyc_attr(allow_interpreted_subclasses=True)"
        for st in node.body:
            if isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name):
                name = st.targets[0].id
                i = st.lineno - 1
                lines[i], n = re.subn(rf"^(\s*){re.escape(name)}\s*=", rf'\1{name}: "ClassVar" =', lines[i], count=1)
                if n != 1:
                    raise SystemExit(f"make compiled: cannot mark {name} (line {st.lineno}) as ClassVar")
    finals = 0
    for node in ast.parse(text).body:  # module-level NAME = const(value), on one line
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and isinstance(node.value, ast.Call) and isinstance(node.value.func, ast.Name)
                and node.value.func.id == "const" and len(node.value.args) == 1 and not node.value.keywords
                and node.lineno == node.end_lineno):
            i = node.lineno - 1
            raw = lines[i].encode("utf-8")
            arg = node.value.args[0]
            value = raw[arg.col_offset:arg.end_col_offset]
            name = node.targets[0].id.encode()
            lines[i] = (name + b': "Final" = ' + value + raw[node.value.end_col_offset:]).decode("utf-8")
            finals += 1
        elif (literal_finals and isinstance(node, ast.Assign) and len(node.targets) == 1
              and isinstance(node.targets[0], ast.Name) and node.targets[0].id.isupper()
              and isinstance(node.value, ast.Constant) and type(node.value.value) is int
              and node.lineno == node.end_lineno):
            i = node.lineno - 1
            name = node.targets[0].id
            lines[i], n = re.subn(rf"^{re.escape(name)}\s*=", f'{name}: "Final" =', lines[i], count=1)
            finals += n
    typed_hal = False
    if native_hal:
        for i, line in enumerate(lines):
            lines[i], n = _HAL_ATTR.subn(rf'\1self.hal: "Union[SimHal, {hal_other}]" = hal', line)
            typed_hal = typed_hal or n > 0
    out = "\n".join(lines)
    protocol = typed_hal and hal_other != "Any"
    typing = ((["TYPE_CHECKING", "Union"] if protocol else ["Any", "Union"]) if typed_hal else []) + (
        ["Final"] if finals else []) + (["ClassVar"] if classes else [])
    if typing:
        out = out.rstrip("\n") + f"\nfrom typing import {', '.join(typing)}  # noqa: E402  (added by tools/compiled.py)\n"
    if typed_hal:
        out += "from simhost.simhal import SimHal  # noqa: E402\n"
    if protocol:  # the protocol is the type checks' only: never imported at run time
        out += f"if TYPE_CHECKING:\n    from {HAL_PROTOCOL_MODULE} import {hal_other}  # noqa: E402\n"
    if classes:
        out += "from mypy_extensions import mypyc_attr  # noqa: E402\n"
    return out


_SPEC = re.compile(r"^\((?P<args>.*)\)\s*->\s*(?P<ret>.+)$")


def annotate(text: str, where: str, signatures: dict[str, str], params_type: str | None = None) -> str:
    """`text` with the arguments and return types of `signatures` (tools/compiled_types.py) written
    into its def lines, and every argument named `params` typed `params_type`; line for line. A
    name the source lacks stops the build (the table must follow the source)."""
    lines = text.split("\n")
    found: set[str] = set()
    funcs: list[tuple[str, ast.FunctionDef]] = []
    tree = ast.parse(text)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            funcs.append((node.name, node))
        elif isinstance(node, ast.ClassDef):
            funcs += [(f"{node.name}.{f.name}", f) for f in node.body if isinstance(f, ast.FunctionDef)]
    typed_params = False
    for qual, node in funcs:
        spec = signatures.get(qual)
        arg_types: dict[str, str] = {}
        ret = None
        if spec is not None:
            m = _SPEC.match(spec)
            if m is None:
                raise SystemExit(f"make compiled: {where} {qual}: bad signature {spec!r}")
            ret = m.group("ret").strip()
            for part in filter(None, (a.strip() for a in m.group("args").split(","))):
                name, _, typ = part.partition(":")
                arg_types[name.strip()] = typ.strip()
            found.add(qual)
        args = {a.arg: a for a in node.args.args + node.args.kwonlyargs}
        if params_type is not None and "params" in args and "params" not in arg_types:
            arg_types["params"] = f'"{params_type}"'
            typed_params = True
        if not arg_types and ret is None:
            continue
        i = node.lineno - 1
        if node.body[0].lineno - 1 == i or not re.search(r"\)\s*:\s*(#.*)?$", lines[i]):
            raise SystemExit(f"make compiled: {where} {qual} (line {node.lineno}): annotate needs a one-line def")
        inserts = []
        for name, typ in arg_types.items():
            if name not in args:
                raise SystemExit(f"make compiled: {where} {qual} has no argument {name!r} (tools/compiled_types.py)")
            a = args[name]
            if a.lineno != node.lineno:
                raise SystemExit(f"make compiled: {where} {qual} (line {node.lineno}): annotate needs a one-line def")
            inserts.append((a.end_col_offset, f": {typ}"))
        raw = lines[i].encode("utf-8")  # ast offsets count bytes
        for col, add in sorted(inserts, reverse=True):
            raw = raw[:col] + add.encode("utf-8") + raw[col:]
        line = raw.decode("utf-8")
        if ret is not None:
            line = re.sub(r"\)(\s*):(\s*(#.*)?)$", lambda m: f") -> {ret}{m.group(1)}:{m.group(2)}", line, count=1)
        lines[i] = line
    missing = sorted(set(signatures) - found)
    if missing:
        raise SystemExit(f"make compiled: {where} has no {', '.join(missing)} (tools/compiled_types.py)")
    out = "\n".join(lines)
    if typed_params:
        out = out.rstrip("\n") + "\nfrom firmware.params import Params  # noqa: E402  (added by tools/compiled.py)\n"
    return out


def type_globals(text: str, where: str, types: dict[str, str]) -> str:
    """`text` with each module-level `NAME = ...` of `types` written `NAME: "type" = ...`, line for
    line. A name the module does not assign at its top level stops the build."""
    lines = text.split("\n")
    done: set[str] = set()
    for node in ast.parse(text).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id in types):
            name = node.targets[0].id
            i = node.lineno - 1
            lines[i], n = re.subn(rf"^{re.escape(name)}\s*=", f'{name}: "{types[name]}" =', lines[i], count=1)
            if n == 1:
                done.add(name)
    if done != set(types):
        raise SystemExit(f"make compiled: {where} assigns no {', '.join(sorted(set(types) - done))} at its top level "
                         "(tools/compiled_types.py GLOBAL_TYPES)")
    return "\n".join(lines)


def final_lists(text: str, where: str, names: tuple[str, ...]) -> str:
    """`text` with the module-level tables `names` (assigned in a module-level if/else) renamed
    there to `_<NAME>_TABLE` and bound at the end as `NAME: "Final[List[int]]" = list(...)`: the
    same values, in a C static, indexed natively."""
    lines = text.split("\n")
    blocks = [n for n in ast.parse(text).body if isinstance(n, ast.If)]
    pattern = re.compile(rf"\b({'|'.join(map(re.escape, names))})\b")
    renamed: set[str] = set()
    for node in blocks:
        for i in range(node.lineno - 1, node.end_lineno):
            lines[i] = pattern.sub(lambda m: (renamed.add(m.group(1)), f"_{m.group(1)}_TABLE")[1], lines[i])
    if renamed != set(names):
        raise SystemExit(f"make compiled: {where} assigns no {', '.join(sorted(set(names) - renamed))} in an if block")
    out = "\n".join(lines).rstrip("\n") + "\nfrom typing import Final, List  # noqa: E402  (added by tools/compiled.py)\n"
    return out + "".join(f'{name}: "Final[List[int]]" = list(_{name}_TABLE)\n' for name in names)


#: The firmware's floor and pose buffers (`self.floor = zeros("H", 3)`, `self.pose`): in the
#: compiled copies a list of ints, which mypyc indexes natively (an `array` read there is a generic
#: subscript and a new int object, ~215 instructions; a list's ~25). The HALs write in-range ints
#: into them either way (floor 0..1023, pose within int16), so the values read are the same; the
#: board keeps its arrays. The neighbour distances (`Overlap.dist`, TR - 1 entries a robot) stay an
#: array: as a list, 8 bytes an entry instead of 2, a 4,000-robot swarm's buffers took 96 MB more.
#: So does the Q-table (its int16 range is part of what it does).
_LIST_BUFFER = re.compile(r'^(\s*self\.(?:floor|pose) = )zeros\("[Hh]", (.+)\)(\s*(?:#.*)?)$')


def list_buffers(text: str) -> str:
    """`text` with the floor and pose buffers' `zeros(code, n)` as `[0] * (n)`, line for line."""
    return "\n".join(_LIST_BUFFER.sub(r"\1[0] * (\2)\3", line) for line in text.split("\n"))


def stage_sources() -> list[Path]:
    """Copy firmware/*.py, HAL_MODULES and HOST_MODULES (marked) into SRC, with hal/*.py and the rest of
    simhost/*.py for the type checks; the paths of the copies to compile, relative to SRC."""
    shutil.rmtree(SRC, ignore_errors=True)
    compile_ = [Path("firmware") / p.name for p in sorted((ROOT / "firmware").glob("*.py"))]
    compile_ += [Path(m) for m in HAL_MODULES + HOST_MODULES]
    marked = set(compile_) | {Path(m) for m in TYPECHECK_MARKED}
    finals = {Path(m) for m in FINAL_CONSTANTS}  # (as Paths: a str never equals the Path `rel`)
    for pkg in ("firmware", "hal", "simhost"):
        (SRC / pkg).mkdir(parents=True)
        for p in sorted((ROOT / pkg).glob("*.py")):
            rel = Path(pkg) / p.name
            text = p.read_text(encoding="utf-8")
            if rel.as_posix() in SIGNATURES or pkg == "firmware":
                text = annotate(text, rel.as_posix(), SIGNATURES.get(rel.as_posix(), {}),
                                PARAMS_TYPE if pkg == "firmware" and rel.name != "params.py" else None)
            if pkg == "firmware":
                text = list_buffers(text)
            if rel.as_posix() in GLOBAL_TYPES:
                text = type_globals(text, rel.as_posix(), GLOBAL_TYPES[rel.as_posix()])
            if rel.as_posix() in TYPE_IMPORTS:
                text = text.rstrip("\n") + f"\n{TYPE_IMPORTS[rel.as_posix()]}  # noqa: E402  (added by tools/compiled.py)\n"
            if rel.as_posix() in FINAL_LISTS:
                text = final_lists(text, rel.as_posix(), FINAL_LISTS[rel.as_posix()])
            marked_text = text
            if rel in marked:
                marked_text = mark_for_mypyc(text, native_hal=pkg == "firmware", literal_finals=rel in finals,
                                             hal_other="AnyHal")
            elif rel in finals:
                marked_text = mark_for_mypyc(text, literal_finals=True)
            (SRC / rel).write_text(marked_text, encoding="utf-8")
    (SRC / f"{HAL_PROTOCOL_MODULE}.py").write_text(HAL_PROTOCOL, encoding="utf-8")
    return compile_


def missing_tools() -> str | None:
    """Why this machine cannot compile (no mypy, no C compiler, no Python headers), or None."""
    try:
        import mypyc  # noqa: F401
    except ImportError:
        return "mypy (mypyc) is not installed: run make install-dev"
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc}) on PATH"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        return f"no Python headers ({sysconfig.get_paths()['include']}/Python.h)"
    return None


def build() -> None:
    """Compile the staged copies into BUILD and write BUILD/BUILD.json (hash of today's sources)."""
    from importlib import metadata

    digest = sources_sha256()  # before staging: a source edited during the build makes it stale
    modules = stage_sources()
    shutil.rmtree(BUILD, ignore_errors=True)
    BUILD.mkdir(parents=True)
    # setup.py in a child process: setuptools' build_ext and mypyc print a lot, and only the
    # errors matter here. SRC (the copies, hal/ and simhost/ included) is MYPYPATH for the type
    # checks, so that mypy sees the marked hal/base.py, not the checkout's.
    setup = (
        "from setuptools import setup\n"
        "from mypyc.build import mypycify\n"
        f"mods = mypycify({list(MYPY_FLAGS)!r} + {[m.as_posix() for m in modules]!r}, opt_level='3', target_dir='c')\n"
        f"setup(name='lcn-firmware-compiled', ext_modules=mods, script_args=['build_ext', '--build-lib', {str(BUILD)!r},"
        " '--build-temp', 'obj'])\n"
    )
    with tempfile.TemporaryDirectory(prefix="lcn-compiled-") as tmp:
        (Path(tmp) / "setup.py").write_text(setup, encoding="utf-8")
        env = {**os.environ, "MYPYPATH": str(SRC),
               "CFLAGS": (os.environ.get("CFLAGS", "") + " -ffp-contract=off").strip()}
        res = subprocess.run([sys.executable, str(Path(tmp) / "setup.py")], cwd=SRC, env=env,
                             capture_output=True, text=True)
        shutil.rmtree(SRC / "c", ignore_errors=True)
        shutil.rmtree(SRC / "obj", ignore_errors=True)
    if res.returncode != 0:
        errors = [ln for ln in (res.stdout + res.stderr).splitlines() if "error" in ln.lower()]
        shutil.rmtree(BUILD, ignore_errors=True)
        raise SystemExit("make compiled: mypyc failed: " + ("; ".join(errors[:5]) or res.stderr.strip()[-400:]))
    (BUILD / MANIFEST).write_text(json.dumps({
        "sources_sha256": digest,
        "modules": [m.as_posix() for m in modules],
        "ext_suffix": sysconfig.get_config_var("EXT_SUFFIX"),
        "python": sys.version.split()[0],
        "mypy": metadata.version("mypy"),
        "mypy_flags": list(MYPY_FLAGS),
    }, indent=2) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.compiled", description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="only say whether build/compiled/ is current")
    args = p.parse_args(argv)
    problem = build_problem()
    if args.check:
        if problem:
            print(f"make compiled: the compiled firmware in {BUILD} {problem}", file=sys.stderr)
        return 1 if problem else 0
    if problem is None:
        print(f"make compiled: {BUILD} is current")
        return 0
    why = missing_tools()
    if why is not None:
        print(f"make compiled: {why}; the firmware runs interpreted (slower, the same results)", file=sys.stderr)
        return NO_COMPILER
    build()
    print(f"make compiled: built {BUILD} (mypyc)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
