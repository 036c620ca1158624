"""lcn sweep's results: sweep.csv, sweep.md and one figure per swept parameter, from the trial folders.

Per grid point (its trials' summary.json, as `lcn run` wrote them): n trials, how many ended as
one cluster, final clusters, final union of the largest cluster (mm², and over its bound
N pi r_c^2), final max overlap, time to a stable cluster (over the trials that got there), each
as a mean with the 90% half-width that tools.report gives an experiment's rows (`_stat`:
Student t over trials, none below tools.stats.MIN_INTERVAL_N values). "Ended as one cluster" is
a count k/n and has no interval (a t interval of 0/1 values would be the wrong tool).

figures/sweep-<key>.png, per swept key: four panels (ended as one cluster, union / bound, max
overlap, time to stable) against the key's values, mean and 90% band clipped to what the metric
can be. In a full product the other keys' combinations are separate lines while there are at most
MAX_LINES of them, and are pooled (every trial at that value, whatever the others) beyond that;
the figure's subtitle says which. In an "axes" sweep a key's line holds its own axis (the
others at the base). A controller key is drawn as categories.

Every number comes from the trial files; none is typed in. Reads the sweep through what
tools.sweep.Sweep offers (name, grid, axes, base, exp, points): must not import tools.sweep,
which calls it. Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from tools.figures import PALETTE, save
from tools.provenance import markdown_lines
from tools.report import _fmt, _shared_toml, _stat, _table_sha
from tools.stats import LEVEL, MIN_INTERVAL_N

#: The per-trial values summarised: name, what it is (figure axis and table header).
METRICS = (("clusters", "final clusters"),
           ("union_largest", "final union, largest cluster (mm²)"),
           ("union_over_bound", "final union / N π r_c²"),
           ("max_overlap", "final max overlap (fraction of a disc)"),
           ("time_to_stable", "time to a stable cluster (ticks)"))
#: The figure's panels: metric (or "ended_one_cluster"), axis label.
PANELS = (("ended_one_cluster", "ended as one cluster (fraction of trials)"),
          ("union_over_bound", "final union, largest cluster / N π r_c²"),
          ("max_overlap", "final max overlap (fraction of a disc)"),
          ("time_to_stable", "time to a stable cluster (ticks; trials that got there)"))
#: More combinations of the other keys than this: one pooled line instead of a line each.
MAX_LINES = len(PALETTE)
CSV_NAME, MD_NAME = "sweep.csv", "sweep.md"


def trial_values(s: dict) -> dict[str, float]:
    """One trial's summary.json as the numbers the sweep summarises (NaN: not reached)."""
    f = s["final"]
    t = s["time_to_stable_cluster"]
    return {"ended_one_cluster": 1.0 if f["clusters"] == 1 else 0.0, "clusters": float(f["clusters"]),
            "union_largest": float(f["union_largest"]), "union_over_bound": f["union_largest"] / s["best_union_mm2"],
            "max_overlap": float(f["max_overlap"]), "time_to_stable": float("nan") if t is None else float(t)}


def load_points(sw, out: Path) -> dict[str, list[dict[str, float]]]:
    """Each point's trials (by folder), in seed order."""
    exp = sw.exp
    return {pt.slug: [trial_values(json.loads((exp.trial_dir(out, pt, seed) / "summary.json").read_text()))
                      for seed in exp.seeds()] for pt in sw.points}


def summarise(trials: list[dict[str, float]]) -> dict[str, Any]:
    """n, ended as one cluster (count) and each METRIC's _stat over `trials`."""
    out: dict[str, Any] = {"n": len(trials), "ended_one_cluster": int(sum(t["ended_one_cluster"] for t in trials))}
    for m, _ in METRICS:
        out[m] = _stat([t[m] for t in trials])
    return out


def _cell(x: float) -> str:
    return "" if math.isnan(x) else f"{x:.6g}"


def write_csv(sw, out: Path, stats: dict[str, dict]) -> Path:
    keys = [k for k, _ in sw.axes]
    path = out / CSV_NAME
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["point"] + keys + ["n", "ended_one_cluster", "ended_one_cluster_fraction"]
                   + [f"{m}_{k}" for m, _ in METRICS for k in ("mean", "ci90")] + ["time_to_stable_n", "folder"])
        for pt in sw.points:
            s = stats[pt.slug]
            values = dict(pt.values)
            w.writerow([pt.label] + [values[k] for k in keys] + [s["n"], s["ended_one_cluster"],
                       _cell(s["ended_one_cluster"] / s["n"])]
                       + [_cell(s[m][k]) for m, _ in METRICS for k in ("mean", "ci90")]
                       + [s["time_to_stable"]["n"], pt.slug])
    return path


# -- figures -------------------------------------------------------------------------------


def lines_for(sw, key: str) -> tuple[list[tuple[str, dict[Any, list[str]]]], str]:
    """The lines of key's figure: (label, value -> point folders), and how the other keys are shown."""
    others = [k for k, _ in sw.axes if k != key]
    groups: dict[tuple, dict[Any, list[str]]] = {}
    for pt in sw.points:
        v = dict(pt.values)
        rest = tuple((k, v[k]) for k in others)
        if sw.grid == "axes" and any(v[k] != sw.base[k] for k in others):
            continue  # another key's axis
        groups.setdefault(rest, {}).setdefault(v[key], []).append(pt.slug)
    if sw.grid == "axes":
        at = ", ".join(f"{k}={sw.base[k]}" for k in others)
        return [(f"others at the base ({at})" if at else key, g) for g in groups.values()], (
            f"one key at a time: the others at the base value ({at})" if at else "")
    if len(groups) <= MAX_LINES:
        how = f"one line per combination of {', '.join(others)}" if others else ""
        return [(", ".join(f"{k}={v}" for k, v in rest) or key, g) for rest, g in groups.items()], how
    pooled: dict[Any, list[str]] = {}
    for g in groups.values():
        for value, slugs in g.items():
            pooled.setdefault(value, []).extend(slugs)
    return [(f"pooled over {len(groups)} combinations of {', '.join(others)}", pooled)], (
        f"{len(groups)} combinations of {', '.join(others)}, more than {MAX_LINES}: every trial at a value pooled")


def _bounds(metric: str, ticks: int) -> tuple[float, float]:
    return (0.0, float(ticks)) if metric == "time_to_stable" else (0.0, 1.0)


def parameter_figure(sw, key: str, trials: dict[str, list[dict[str, float]]]) -> Figure:
    """Final metrics against `key`'s values: a line (mean) and 90% band per line of `lines_for`."""
    values = dict(sw.axes)[key]
    categorical = isinstance(values[0], str)
    order = list(values) if categorical else sorted(values)
    xpos = {v: (i if categorical else v) for i, v in enumerate(order)}
    lines, how = lines_for(sw, key)
    fig = Figure(figsize=(10.0, 7.6), dpi=110, layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for (metric, ylabel), ax in zip(PANELS, axes):
        lo, hi = _bounds(metric, sw.exp.ticks)
        drawn = False
        for i, (label, by_value) in enumerate(lines):
            xs = [v for v in order if v in by_value]
            pooled = [[t for slug in by_value[v] for t in trials[slug]] for v in xs]
            colour = PALETTE[i % len(PALETTE)]
            x = np.array([xpos[v] for v in xs], dtype=float)
            if metric == "ended_one_cluster":
                ax.plot(x, [sum(t[metric] for t in ts) / len(ts) for ts in pooled], marker="o", color=colour,
                        label=label)
                drawn = True
                continue
            st = [_stat([t[metric] for t in ts]) for ts in pooled]
            mean = np.array([s["mean"] for s in st])
            half = np.array([s["ci90"] for s in st])
            ax.plot(x, mean, marker="o", color=colour, label=label)
            drawn = drawn or bool(np.any(~np.isnan(mean)))
            shown = ~np.isnan(half) & ~np.isnan(mean)
            if shown.any():
                ax.fill_between(x, np.maximum(mean - half, lo), np.minimum(mean + half, hi), where=shown,
                                color=colour, alpha=0.18, linewidth=0)
        if metric == "ended_one_cluster":
            ax.set_ylim(-0.03, 1.03)
        if not drawn:
            ax.text(0.5, 0.5, "no trial got there", transform=ax.transAxes, ha="center", va="center", color="#666666")
            ax.set_yticks([])
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel(key)
        if categorical:
            ax.set_xticks(range(len(order)), order, rotation=15)
        elif len(order) <= 12:
            ax.set_xticks(order, [str(v) for v in order])
    n = sw.exp.trials
    note = (f"mean over {n} seed(s) per point; shaded: {int(LEVEL * 100)}% confidence band (Student t, clipped to "
            f"possible values; none below {MIN_INTERVAL_N} trials); ended as one cluster: fraction of trials, no band"
            + (f"\n{how}" if how else ""))
    fig.suptitle(f"sweep {sw.name}: final metrics against {key}", fontsize=12)
    fig.supxlabel(note, fontsize=8, color="#333333")
    if len(lines) > 1 or how:
        fig.legend(*axes[1].get_legend_handles_labels(), loc="outside right upper", fontsize=8,
                   frameon=False)
    return fig


# -- the report ----------------------------------------------------------------------------


def write_markdown(sw, out: Path, stats: dict[str, dict], figures: list[Path], wall_s: float, ran: int) -> Path:
    exp = sw.exp
    keys = [k for k, _ in sw.axes]
    first = sw.points[0]
    L = [f"# Sweep `{sw.name}`", "", sw.describe() + f" (seeds {exp.first_seed}..{exp.first_seed + exp.trials - 1}); "
         f"this invocation ran {ran:,} of {sw.trials:,} trials in {wall_s:.1f} s (the others were complete already). "
         f"Means are over a point's trials; ± is the half-width of the {int(LEVEL * 100)}% confidence interval "
         f"(Student t); fewer than {MIN_INTERVAL_N} values show the mean only (n<{MIN_INTERVAL_N}).", ""]
    L += ["## Grid", "", f"`grid = \"{sw.grid}\"`; the swept keys and their values:", ""]
    L += [f"- `{k}`: {', '.join(map(str, v))} (base: {sw.base[k]})" for k, v in sw.axes]
    fixed = ", ".join(f"{k} = {v}" for k, v in first.overrides if k not in keys) or "none"
    sha = _table_sha(exp.trial_dir(out, first, exp.first_seed))
    start = (f"`{Path(first.qtable).name}` (SHA-256 `{sha or '?'}`)" if first.qtable
             else "each controller's default table" if any(pt.learns for pt in sw.points) else "-")
    L += ["", "Controller: " + ("swept" if "controller" in keys else f"`{first.controller}`")
          + f"; Q-table every robot boots from: {start}; fixed options: {fixed}."]
    L += ["", f"Every point runs this scenario (point `{first.label}`'s, without its controller and field), with "
          "the swept keys set as in the table; each trial's own `scenario.toml` has every value:", "", "```toml",
          _shared_toml(exp.scenario(first, exp.first_seed), exp.first_seed), "```", ""]
    L += ["## Results", "", "| " + " | ".join(keys) + " | n | ended as one cluster | final union / bound | "
          "final max overlap | time to stable | stable |", "|" + "---|" * (len(keys) + 6)]
    for pt in sw.points:
        s, v = stats[pt.slug], dict(pt.values)
        ts = s["time_to_stable"]
        L.append("| " + " | ".join(str(v[k]) for k in keys) + f" | {s['n']} | {s['ended_one_cluster']}/{s['n']} | "
                 f"{_fmt(s['union_over_bound'], 3)} | {_fmt(s['max_overlap'], 1, 100, '%')} | {_fmt(ts)} | "
                 f"{ts['n']}/{s['n']} |")
    L += ["", f"Every column with its CI is in `{CSV_NAME}`; a point's trials are in `<folder>/trial-<seed>/` "
          "(the `folder` column), as `lcn experiment` writes them.", "", "## Figures", ""]
    L += [f"![{p.stem}](figures/{p.name})" for p in figures]
    L += ["", "## Environment", "", "This summary was written with:", ""] + markdown_lines() + [""]
    path = out / MD_NAME
    path.write_text("\n".join(L) + "\n", encoding="utf-8")
    return path


def write_sweep_report(sw, out: Path, wall_s: float = 0.0, ran: int = 0) -> list[Path]:
    """sweep.csv, one figure per swept key, sweep.md; returns their paths."""
    trials = load_points(sw, out)
    stats = {slug: summarise(ts) for slug, ts in trials.items()}
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    paths = [write_csv(sw, out, stats)]
    figures = [save(parameter_figure(sw, key, trials), figs / f"sweep-{key}.png") for key, _ in sw.axes]
    paths += figures
    paths.append(write_markdown(sw, out, stats, figures, wall_s, ran))
    return paths
