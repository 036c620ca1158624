"""firmware/geometry.py and its generated tables, against float math.

Besides accuracy, this checks the integer widths the firmware promises: every arithmetic
intermediate of the geometry functions stays within -2**30..2**30-1 (MicroPython's small ints on
a 32-bit board) for the documented input ranges. It does so with a tracer: the module's own
source is parsed, every arithmetic expression is wrapped in a recording call, and the
instrumented copy is run over the extreme inputs. Nothing is reimplemented here.
"""

from __future__ import annotations

import ast
import math
import random
import struct
from typing import Any

import pytest

from firmware import _tables, geometry
from firmware.geometry import (
    EXP_ONE,
    FRAC_ONE,
    GOOD_FRAC,
    HEADING_MRAD,
    atan2_mrad,
    exp_q10,
    lens_frac,
    wrap_mrad,
)
from tools import gen_tables

SMALL_INT_MIN = -(2**30)
SMALL_INT_MAX = 2**30 - 1
TURN = 2000.0 * math.pi  # one true turn in mrad


# -- the generated tables ---------------------------------------------------------------------


def test_tables_file_is_current() -> None:
    committed = gen_tables.OUTPUT.read_text(encoding="utf-8")  # the source (the module may be compiled)
    assert committed == gen_tables.render(), (
        "firmware/_tables.py is stale or hand-edited: regenerate it with `python -m tools.gen_tables`"
    )


def test_table_lengths_and_endpoints() -> None:
    assert FRAC_ONE == 16384 and EXP_ONE == 1024
    assert len(_tables.LENS) == 2 * gen_tables.LENS_STEPS + 1 == 257
    assert _tables.LENS[0] == FRAC_ONE and _tables.LENS[-1] == 0
    assert all(a >= b for a, b in zip(_tables.LENS, _tables.LENS[1:]))
    assert len(_tables.EXP) == gen_tables.EXP_STEPS + 1 == 257
    assert _tables.EXP[0] == 1024 and _tables.EXP[-1] == round(math.e * 1024) == 2784
    assert len(_tables.ATAN) == gen_tables.ATAN_STEPS + 1 == 257
    assert _tables.ATAN[0] == 0 and _tables.ATAN[-1] == round(250 * math.pi) == 785
    for raw, table in zip(_tables._RAW, (_tables.LENS, _tables.EXP, _tables.ATAN)):
        # An array('H') interpreted; compiled, a list of the same ints (tools/compiled_types.FINAL_LISTS).
        assert getattr(table, "typecode", "H") == "H"
        assert list(table) == list(struct.unpack(f"<{len(raw) // 2}H", raw))


# -- lens_frac --------------------------------------------------------------------------------

# Bound checked: |lens_frac / 16384 - f(d / r)| <= 0.0002. Table rounding (0.5 / 16384), the
# interpolation's rounding (0.5 / 16384), the Q15 ratio's floor (< 0.32 / 16384) and the chord
# error (largest next to d = 2r) add up to < 1.4 / 16384 = 0.000085; measured 1.26 / 16384.
LENS_TOL = 0.0002


@pytest.mark.parametrize("r", [10, 75, 100, 500, 8000])
def test_lens_frac_against_float(r: int) -> None:
    prev = FRAC_ONE + 1
    for d in range(0, 2 * r + 1):
        got = lens_frac(d, r)
        want = gen_tables.lens_fraction(d / r)
        assert abs(got / FRAC_ONE - want) <= LENS_TOL, (d, r, got, want * FRAC_ONE)
        assert got <= prev, f"not monotone at d={d}, r={r}"
        prev = got
    assert lens_frac(0, r) == FRAC_ONE
    for d in (2 * r, 2 * r + 1, 3 * r, 65535):
        assert lens_frac(d, r) == 0, d


def test_lens_frac_monotone_everywhere_for_small_and_large_r() -> None:
    for r in (1, 2, 3, 7, 16384):
        values = [lens_frac(d, r) for d in range(0, 2 * r + 2)]
        assert all(a >= b for a, b in zip(values, values[1:])), r
        assert values[0] == FRAC_ONE and values[-1] == 0


def test_good_frac_boundary() -> None:
    # 327 / 16384 = 1.996%: "f <= GOOD_FRAC" means "at most 2%".
    assert GOOD_FRAC == 327 and GOOD_FRAC / FRAC_ONE <= 0.02 < (GOOD_FRAC + 1) / FRAC_ONE
    # The float 2% point of equal discs, by bisection: d = 1.8687 r = 140.15 mm for r = 75 mm.
    lo, hi = 1.0, 2.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if gen_tables.lens_fraction(mid) > 0.02 else (lo, mid)
    assert abs(lo - 1.8687) < 1e-4
    d2 = next(d for d in range(0, 200) if lens_frac(d, 75) <= GOOD_FRAC)
    assert d2 in (140, 141) and abs(d2 - lo * 75) < 1


# -- exp_q10 ----------------------------------------------------------------------------------


def test_exp_q10_against_float() -> None:
    for f in range(0, FRAC_ONE + 1):
        assert abs(exp_q10(f) - math.exp(f / FRAC_ONE) * 1024) <= 2, f
    assert exp_q10(0) == 1024 and exp_q10(FRAC_ONE) == 2784
    assert exp_q10(-5) == 1024 and exp_q10(-(2**30)) == 1024
    assert exp_q10(FRAC_ONE + 1) == 2784 and exp_q10(2**30 - 1) == 2784


# -- atan2_mrad, wrap_mrad --------------------------------------------------------------------


def _atan2_error(dy: int, dx: int) -> float:
    got = atan2_mrad(dy, dx)
    assert 0 <= got < HEADING_MRAD, (dy, dx, got)
    want = math.atan2(dy, dx) * 1000.0
    return abs((got - want + TURN / 2) % TURN - TURN / 2)  # distance on the circle


def test_atan2_axes_and_diagonals() -> None:
    assert atan2_mrad(0, 0) == 0
    for m in (1, 7, 32767):
        assert atan2_mrad(0, m) == 0
        assert atan2_mrad(m, 0) == 1571
        assert atan2_mrad(0, -m) == 3142
        assert atan2_mrad(-m, 0) == 4712
        # Diagonals: the axis angles and ATAN[256] are each rounded, so 3142 - 785 = 2357
        # stands for 2356.19; within the 2 mrad bound.
        for dy, dx, want in ((m, m, 785), (m, -m, 2357), (-m, -m, 3927), (-m, m, 5498)):
            assert atan2_mrad(dy, dx) == want, (dy, dx)
            assert _atan2_error(dy, dx) <= 1.0
    assert atan2_mrad(-32768, 0) == 4712 and atan2_mrad(0, -32768) == 3142


def test_atan2_grid_all_octants() -> None:
    worst = 0.0
    for dx in range(-100, 101):
        for dy in range(-100, 101):
            if dx or dy:
                worst = max(worst, _atan2_error(dy, dx))
    big = (-32768, -32767, -20000, -1000, -3, 3, 1000, 20000, 32767)
    for dx in big:
        for dy in big + (-1, 0, 1):
            worst = max(worst, _atan2_error(dy, dx), _atan2_error(dx, dy))
    rng = random.Random(99)
    for _ in range(20_000):
        dx, dy = rng.randint(-32768, 32767), rng.randint(-32768, 32767)
        if dx or dy:
            worst = max(worst, _atan2_error(dy, dx))
    assert worst <= 2.0, worst


def test_wrap_mrad() -> None:
    assert wrap_mrad(0) == 0
    assert wrap_mrad(3141) == 3141 and wrap_mrad(3142) == -3141
    assert wrap_mrad(-3141) == -3141 and wrap_mrad(-3142) == 3141
    assert wrap_mrad(HEADING_MRAD) == 0 and wrap_mrad(-HEADING_MRAD) == 0
    for a in list(range(-20000, 20000, 7)) + [2**30 - 1, -(2**30)]:
        w = wrap_mrad(a)
        assert -3141 <= w <= 3141 and (w - a) % HEADING_MRAD == 0, a
    # The difference of two headings 0..6282 wraps to the shorter turn.
    assert wrap_mrad(100 - 6200) == 183 and wrap_mrad(6200 - 100) == -183


# -- integer widths: a tracer over the module's own source ------------------------------------


class _Widths(ast.NodeTransformer):
    """Wrap every arithmetic result (BinOp, UnaryOp, AugAssign) in `__chk__(...)`."""

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        return ast.Call(ast.Name("__chk__", ast.Load()), [node], [])

    def visit_UnaryOp(self, node: ast.UnaryOp) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.op, ast.Not):
            return node
        return ast.Call(ast.Name("__chk__", ast.Load()), [node], [])

    def visit_AugAssign(self, node: ast.AugAssign) -> ast.AST:
        self.generic_visit(node)
        assert isinstance(node.target, ast.Name), "only plain names are augmented in geometry"
        value = ast.BinOp(ast.Name(node.target.id, ast.Load()), node.op, node.value)
        call = ast.Call(ast.Name("__chk__", ast.Load()), [value], [])
        return ast.Assign([ast.Name(node.target.id, ast.Store())], call)


class _Recorder:
    def __init__(self) -> None:
        self.lo = 0
        self.hi = 0
        self.count = 0

    def __call__(self, value: Any) -> Any:
        if isinstance(value, int):
            self.lo = min(self.lo, value)
            self.hi = max(self.hi, value)
            self.count += 1
        return value


def _instrumented() -> tuple[dict[str, Any], _Recorder]:
    path = gen_tables.OUTPUT.with_name("geometry.py")  # the source (the module may be compiled)
    source = path.read_text(encoding="utf-8")
    tree = ast.fix_missing_locations(_Widths().visit(ast.parse(source)))
    rec = _Recorder()
    namespace: dict[str, Any] = {"__name__": "geometry_traced", "__chk__": rec}
    exec(compile(tree, str(path), "exec"), namespace)
    return namespace, rec


def test_intermediates_fit_in_31_bit_small_ints() -> None:
    # Worst cases by hand: lens_frac shifts d < 2r <= 32768 by 15 (< 2**30); its product is
    # (LENS[k] - LENS[k+1]) * t <= 82 * 255. _atan_ratio shifts |v| <= 32768 by 14 (2**29).
    # exp_q10 multiplies <= 11 by <= 63.
    # wrap_mrad only reduces. The tracer below confirms it on the extreme inputs.
    ns, rec = _instrumented()
    rng = random.Random(7)

    def same(name: str, *args: int) -> None:
        assert ns[name](*args) == getattr(geometry, name)(*args), (name, args)

    for r in (1, 2, 3, 8000, 16383, 16384):
        for d in {0, 1, r - 1, r, 2 * r - 2, 2 * r - 1, 2 * r, 2 * r + 1, 32767, 65535}:
            if d >= 0:
                same("lens_frac", d, r)
    for d in range(0, 32769, 3):
        same("lens_frac", d, 16384)
    for f in (-(2**30), -1, 0, 1, 63, 64, 16383, 16384, 16385, 2**30 - 1):
        same("exp_q10", f)
    for f in range(0, 16385, 5):
        same("exp_q10", f)
    ends = (-32768, -32767, -1, 0, 1, 32766, 32767)
    for dx in ends:
        for dy in ends:
            same("atan2_mrad", dy, dx)
    for _ in range(2000):
        same("atan2_mrad", rng.randint(-32768, 32767), rng.randint(-32768, 32767))
    for a in (-(2**30), -6283, -3142, 0, 3142, 6283, 2**30 - 1):
        same("wrap_mrad", a)

    assert rec.count > 10_000, "the tracer saw nothing: did the instrumentation run?"
    assert SMALL_INT_MIN <= rec.lo and rec.hi <= SMALL_INT_MAX, (rec.lo, rec.hi)
