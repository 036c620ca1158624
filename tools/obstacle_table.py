"""The obstacle layouts' table: per layout and row, trials that ended as one cluster with every
overlap <= 2%, and the time to a stable cluster, from the trials `lcn experiment` wrote.

    for f in scenarios/obstacles/experiments/*.toml; do
        lcn experiment "$f" --out runs/obstacles/$(basename "$f" .toml); done
    python -m tools.obstacle_table runs/obstacles

Reads only <dir>/<layout>/<row>/trial-<seed>/summary.json (the per-trial finals, which the
experiment's report.md gives as separate means: here both conditions must hold in the same
trial). Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from simhost.metrics import GOOD_OVERLAP


def trial_summaries(row_dir: Path) -> list[dict]:
    """Every complete trial's summary.json in a row's folder, in seed order."""
    out = []
    for d in sorted(row_dir.glob("trial-*"), key=lambda p: int(p.name.split("-")[1])):
        try:
            out.append(json.loads((d / "summary.json").read_text()))
        except (OSError, ValueError):
            continue  # half-written: the experiment redoes it on its next run
    return out


def table(root: Path) -> list[str]:
    lines = ["| layout | row | one cluster, overlaps <= 2% | stable | time to stable (mean, min..max) |",
             "|---|---|---|---|---|"]
    for layout in sorted(p for p in root.iterdir() if p.is_dir()):
        for row in sorted(p for p in layout.iterdir() if p.is_dir() and p.name != "figures"):
            s = trial_summaries(row)
            if not s:
                continue
            good = sum(1 for x in s if x["final"]["clusters"] == 1 and x["final"]["max_overlap"] <= GOOD_OVERLAP)
            t = [x["time_to_stable_cluster"] for x in s if x["time_to_stable_cluster"] is not None]
            when = f"{sum(t) / len(t):,.0f} ({min(t):,}..{max(t):,})" if t else "-"
            lines.append(f"| {layout.name} | {row.name} | {good}/{len(s)} | {len(t)}/{len(s)} | {when} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.obstacle_table", description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path, help="the folder holding one lcn experiment --out per layout")
    args = p.parse_args(argv)
    if not args.root.is_dir():
        print(f"obstacle_table: error: {str(args.root)!r} is not a folder; run the experiments first "
              "(see the module docstring)", file=sys.stderr)
        return 2
    print("\n".join(table(args.root)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
