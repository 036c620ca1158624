"""Running firmware under real MicroPython from the host, and compiling it with mpy-cross.

`run_script(code, files)` runs `code` under the WebAssembly MicroPython of the npm package
@micropython/micropython-webassembly-pyscript (installed by `make test` from package-lock.json),
with the repository's hal/ and firmware/ (or their .mpy builds) in its file system.
`compile_mpy(out_dir)` builds every hal/ and firmware/ module with mpy-cross (PyPI, the same
MicroPython release as the npm package) and returns the .mpy sizes.

`compile_module`, `firmware_imports` and `module_closure` also serve `lcn export` (a controller's
modules, found statically from the imports).

A missing Node.js, npm package or mpy-cross is an error, never a skip: `make test` installs them.
Used by `lcn replay`, `lcn export` and by the tests (tests/mpy).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import ast
import tempfile
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from hal.errors import LcnError

ROOT = Path(__file__).resolve().parents[1]
RUNNER = Path(__file__).with_name("mp") / "run_micropython.mjs"
REPLAY_MAIN = Path(__file__).with_name("mp") / "replay_main.py"
PACKAGE = ROOT / "node_modules" / "@micropython" / "micropython-webassembly-pyscript"
FIRMWARE_PACKAGES = ("hal", "firmware")


class MicroPythonMissing(LcnError):
    """Node.js, the npm MicroPython or mpy-cross is not installed."""


@dataclass
class MpResult:
    returncode: int
    stdout: str
    stderr: str

    def lines(self, prefix: str) -> list[str]:
        return [ln for ln in self.stdout.splitlines() if ln.startswith(prefix)]


def node() -> str:
    exe = shutil.which("node")
    if exe is None:
        raise MicroPythonMissing("node is not on PATH: install Node.js 18+ (make test needs it)")
    if not PACKAGE.is_dir():
        raise MicroPythonMissing(f"{PACKAGE} is missing: run `make test` or `npm ci` in {ROOT}")
    return exe


def run_script(code: str, files: dict[str, Path] | None = None, modules: Path | None = None,
               timeout: float = 600.0, heap: int = 8 * 1024 * 1024) -> MpResult:
    """Run `code` under MicroPython; `files` maps MicroPython paths to host files to copy in."""
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as fh:
        fh.write(code)
        path = fh.name
    cmd = [node(), str(RUNNER), "--root", str(ROOT), "--script", path, "--heap", str(heap)]
    if modules is not None:
        cmd += ["--modules", str(modules)]
    for target, host in (files or {}).items():
        cmd += ["--file", f"{host}={target}"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    finally:
        Path(path).unlink(missing_ok=True)
    return MpResult(out.returncode, out.stdout, out.stderr)


def mpy_cross() -> list[str]:
    exe = Path(sys.executable).with_name("mpy-cross")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("mpy-cross")
    if found is None:
        raise MicroPythonMissing("mpy-cross is missing: `make install` installs it "
                                 "(pip install mpy-cross==1.27.0.post2)")
    return [found]


def compile_module(src: Path, dst: Path) -> int:
    """Compile one module with mpy-cross to dst; return its bytes.

    The source name stored in the .mpy (tracebacks show it) is a repository module's dotted name,
    e.g. hal.wire (hal for hal/__init__.py), never this machine's absolute path: on a board that
    name is already on the heap (the module's own), where a path was one more string per module
    (20 of them, ~300 B of an lcn export bundle's heap). Another file keeps its file name.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    name = src.name
    if src.is_relative_to(ROOT):
        parts = src.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    res = subprocess.run(mpy_cross() + ["-s", name, "-o", str(dst), str(src)], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"mpy-cross failed on {name}: {res.stderr.strip()}")
    return dst.stat().st_size


def mpy_cross_version() -> str:
    """What `mpy-cross --version` says, e.g. "MicroPython v1.27.0 on 2025-12-13; mpy-cross emitting mpy v6.3"."""
    res = subprocess.run(mpy_cross() + ["--version"], capture_output=True, text=True)
    return res.stdout.strip()


def compile_mpy(out_dir: Path) -> dict[str, int]:
    """Compile every hal/ and firmware/ module to out_dir/<pkg>/<mod>.mpy; {module: bytes}."""
    sizes: dict[str, int] = {}
    for pkg in FIRMWARE_PACKAGES:
        for src in sorted((ROOT / pkg).glob("*.py")):
            sizes[f"{pkg}.{src.stem}"] = compile_module(src, out_dir / pkg / (src.stem + ".mpy"))
    return sizes


def _module_level(tree: ast.Module) -> list[ast.AST]:
    """The statements that run when a module is imported (inside if/try at the top too), not in functions
    nor under `if TYPE_CHECKING:` (False when running: hal.contract's re-export of hal.base.Hal)."""
    out: list[ast.AST] = []
    todo: list[ast.stmt] = list(tree.body)
    while todo:
        stmt = todo.pop()
        out.append(stmt)
        if isinstance(stmt, ast.If) and isinstance(stmt.test, ast.Name) and stmt.test.id == "TYPE_CHECKING":
            todo += stmt.orelse
        elif isinstance(stmt, (ast.If, ast.Try)):
            todo += stmt.body + stmt.orelse + getattr(stmt, "finalbody", [])
            todo += [s for h in getattr(stmt, "handlers", []) for s in h.body]
    return out


def firmware_imports(path: Path, at_import: bool = False) -> list[str]:
    """The hal/firmware modules a source file imports by name (`from hal import wire` names hal.wire).

    at_import: only those its import runs (module level), not those a function imports when called
    (a controller imports its radio-only estimators in __init__, when params.tracker is 0)."""
    found = []
    tree = ast.parse(path.read_text())
    for node in (_module_level(tree) if at_import else ast.walk(tree)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in FIRMWARE_PACKAGES:
            found.append(node.module)
            pkg = ROOT / Path(*node.module.split("."))
            found += [f"{node.module}.{a.name}" for a in node.names if (pkg / f"{a.name}.py").is_file()]
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in FIRMWARE_PACKAGES]
    return found


def module_path(module: str) -> Path | None:
    """The source file of a hal/firmware module (a package's __init__.py), or None."""
    path = ROOT / Path(*module.split(".")).with_suffix(".py")
    if path.is_file():
        return path
    path = ROOT / Path(*module.split(".")) / "__init__.py"
    return path if path.is_file() else None


def module_closure(module: str) -> set[str]:
    """The hal/firmware modules `module` needs (itself included), from their imports."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        path = module_path(mod)
        if path is None:
            continue
        seen.add(mod)
        # A package's __init__ comes in only when something imports the package itself (`import hal`,
        # `from hal import wire`), never for its submodules: MicroPython imports a folder without one.
        todo += firmware_imports(path)
    return seen
