"""Name the line behind a MemoryError under heap_lock(): MicroPython records no traceback there.

MicroPython tells which controller and tick allocated; this scan of the controller's own source
names the constructs in its methods that allocate on MicroPython: float literals and true
division (boxed floats), list/dict/set/tuple displays and comprehensions, f-strings and string
formatting, lambdas and nested functions (closures), calls of float/list/dict/set/tuple/str/bytes/
bytearray/array. It reads files only.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import ast
from pathlib import Path

ALLOCATING_CALLS = {"float", "list", "dict", "set", "tuple", "str", "bytes", "bytearray", "array", "sorted"}


def allocating_constructs(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[str] = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or fn.name == "__init__":
            continue
        for node in ast.walk(fn):
            what = None
            if isinstance(node, ast.Constant) and isinstance(node.value, float):
                what = f"float literal {node.value!r}"
            elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
                what = "true division '/' (a float)"
            elif isinstance(node, ast.List):
                what = "list display [...]"
            elif isinstance(node, (ast.Dict, ast.Set)):
                what = f"{type(node).__name__.lower()} display"
            elif isinstance(node, ast.Tuple) and isinstance(node.ctx, ast.Load) and node.elts:
                what = "tuple display (...)"
            elif isinstance(node, (ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp)):
                what = "comprehension"
            elif isinstance(node, ast.JoinedStr):
                what = "f-string"
            elif isinstance(node, ast.Lambda) or (isinstance(node, ast.FunctionDef) and node is not fn):
                what = "closure"
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ALLOCATING_CALLS:
                what = f"call of {node.func.id}()"
            if what:
                found.append(f"{path.name}:{node.lineno}: {what} in {fn.name}()")
    return found
