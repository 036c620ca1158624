"""The obstacle layouts' table and figure: per row (down) and layout (across), trials that ended as
one cluster with every overlap <= 2%, and the mean time to a stable cluster, from the trials
`lcn experiment` wrote.

    for f in scenarios/obstacles/experiments/*.toml; do
        lcn experiment "$f" --out runs/obstacles/$(basename "$f" .toml); done
    python -m tools.obstacle_table runs/obstacles --png runs/obstacles/outcomes.png

Each layout's experiment has the same rows (hrsf-hardcoded and lrsf-hardcoded, each with the arena
tracker and from messages only at radio loss 0, 10% and 30%), so one table puts them side by side;
a row a layout lacks is "-". Reads only <dir>/<layout>/<row>/trial-<seed>/summary.json (the
per-trial finals: both conditions must hold in the same trial, which the experiment's report.md,
giving separate means, cannot show). Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simhost.metrics import GOOD_OVERLAP

#: The issue's targets, as fractions of trials: drawn on the figure.
TARGETS = {"target 9/10": 0.9, "10% loss: 8/10": 0.8}
#: A colour family per controller (tools.figures.PALETTE's blue and orange), shaded by condition.
FAMILIES = {"hrsf": "#0072B2", "lrsf": "#D55E00"}


def row_name(slug: str) -> str:
    """A row folder's name as the table shows it: "hrsf-hardcoded_messages_radio_loss_0.1" ->
    "hrsf-hardcoded, messages, loss 0.1"; a row without messages uses the tracker."""
    if "_messages" in slug:
        head, _, tail = slug.partition("_messages")
        loss = tail.removeprefix("_radio_loss_")
        return f"{head}, messages" + (f", loss {loss}" if loss and loss != tail else "")
    return f"{slug}, tracker"


def trial_summaries(row_dir: Path) -> list[dict]:
    """Every complete trial's summary.json in a row's folder, in seed order."""
    out = []
    for d in sorted(row_dir.glob("trial-*"), key=lambda p: int(p.name.split("-")[1])):
        try:
            out.append(json.loads((d / "summary.json").read_text()))
        except (OSError, ValueError):
            continue  # half-written: the experiment redoes it on its next run
    return out


@dataclass(frozen=True)
class Cell:
    """One (layout, row): trials, those ended as one cluster with good overlaps, times to stable."""

    trials: int
    good: int
    stable: tuple[int, ...]

    def text(self) -> str:
        if not self.trials:
            return "-"
        when = f"{sum(self.stable) / len(self.stable):,.0f}" if self.stable else "-"
        return f"{self.good}/{self.trials} · {when}"


def cells(root: Path) -> tuple[list[str], list[str], dict[tuple[str, str], Cell]]:
    """Layouts (folders of root), rows (their sub-folders, in name order) and each pair's cell."""
    layouts = sorted(p.name for p in root.iterdir() if p.is_dir())
    out: dict[tuple[str, str], Cell] = {}
    for layout in layouts:
        for row in sorted(p for p in (root / layout).iterdir() if p.is_dir() and p.name != "figures"):
            s = trial_summaries(row)
            if s:
                good = sum(1 for x in s if x["final"]["clusters"] == 1 and x["final"]["max_overlap"] <= GOOD_OVERLAP)
                t = tuple(x["time_to_stable_cluster"] for x in s if x["time_to_stable_cluster"] is not None)
                out[layout, row.name] = Cell(len(s), good, t)
    rows = sorted({r for _, r in out})
    layouts = [g for g in layouts if any((g, r) in out for r in rows)]
    return layouts, rows, out


def table(root: Path) -> list[str]:
    """The markdown table, a row per experiment row and a column per layout (the shorter names);
    a cell is "good/trials · mean time to stable" ("-": no trial, or none got there)."""
    layouts, rows, got = cells(root)
    lines = ["| row | " + " | ".join(layouts) + " |", "|---" * (len(layouts) + 1) + "|"]
    for r in rows:
        lines.append(f"| {row_name(r)} | " + " | ".join(got.get((g, r), Cell(0, 0, ())).text() for g in layouts) + " |")
    return lines


def figure(root: Path, path: Path) -> Path:
    from tools.figures import PALETTE, outcome_bars, save, shades

    layouts, rows, got = cells(root)
    good = np.array([[got[g, r].good if (g, r) in got else 0 for r in rows] for g in layouts], dtype=float)
    trials = np.array([[got[g, r].trials if (g, r) in got else 0 for r in rows] for g in layouts], dtype=float)
    colours: list[str] = []
    for r in rows:  # each family's rows in table order, darkest first; other rows take the palette's
        family = [x for x in rows if x.startswith(r[:4])]
        base = FAMILIES.get(r[:4])
        colours.append(shades(base, len(family))[family.index(r)] if base else PALETTE[len(colours) % len(PALETTE)])
    fig = outcome_bars(f"ended as one cluster with every overlap <= 2% ({int(trials.max())} trials a bar)",
                       layouts, [row_name(r) for r in rows], good, trials, TARGETS, colours)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.obstacle_table", description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path, help="the folder holding one lcn experiment --out per layout")
    p.add_argument("--png", type=Path, default=None, help="also draw the table as bars into this PNG")
    args = p.parse_args(argv)
    if not args.root.is_dir():
        print(f"obstacle_table: error: {str(args.root)!r} is not a folder; run the experiments first "
              "(see the module docstring)", file=sys.stderr)
        return 2
    lines = table(args.root)
    if len(lines) == 2:
        print(f"obstacle_table: error: {str(args.root)!r} holds no complete trial; run the experiments first "
              "(see the module docstring)", file=sys.stderr)
        return 2
    print("\n".join(lines))
    if args.png:
        print(f"wrote {figure(args.root, args.png)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
