"""The MicroPython tests' report: the version they ran under and one row per controller."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mp_report(request):
    rows = getattr(request.config, "_mp_rows", None)
    if rows is None:
        rows = request.config._mp_rows = {"version": "", "rows": []}
    return rows


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    rep = getattr(config, "_mp_rows", None)
    if not rep or not rep["rows"]:
        return
    tr = terminalreporter
    tr.section("firmware under real MicroPython")
    tr.write_line(f"MicroPython: {rep['version']}")
    head = ("controller", "ticks replayed", "calls compared", ".mpy bytes", "heap bytes")
    rows = [head] + [tuple(str(v) for v in r) for r in rep["rows"]]
    widths = [max(len(r[k]) for r in rows) for k in range(len(head))]
    for r in rows:
        tr.write_line("  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(r, widths))))
    tr.write_line("ticks replayed = robots x ticks, every step() inside micropython.heap_lock(); .mpy bytes = "
                  "the controller's modules compiled by mpy-cross; heap bytes = gc.mem_alloc() growth from "
                  "constructing one controller")
