"""An experiment's figures: metrics over time (one line and band per row) and snapshot strips.

`over_time` builds the analogue of the paper's Figs. 6, 9 and 10 for any set of rows: the number
of clusters (top) and the AABB coverage of the largest cluster (bottom) over ticks, with seconds
(TICK_HZ ticks = 1 s) on a second axis. Each row has its own colour (rows that boot from a table
are also dashed); the thick line is the mean over trials, the shaded band its 90% confidence
interval (tools.stats, none below MIN_INTERVAL_N trials) clipped to what the metric can be
(`Curve.bounds`: at least one cluster and at most one per robot, areas from 0 to the arena's).
The x axis ends where the data ends. Every line is labelled at its end, in the right margin:
the labels are spread apart (`spread`) so that none overprints another, with a leader line to
the end they name. Every trial's series is first smoothed by a centred moving average over
SMOOTH_FRACTION of the run (`smoothing`), so that an RL row's mean, which jumps by a cluster every
few ticks, stays readable; the figure's subtitle says so. The report's final values are not smoothed.

`outcome_bars` builds a grouped bar chart of how many trials met a goal, per group (an obstacle
layout) and row (a controller and its options), with target lines: the obstacle table's figure.

`snapshots` builds a strip of one trial at the asked ticks: each panel shows the recorded frame
nearest the tick asked and says which tick it is (and the tick asked, when no frame was recorded
there), with the field's colour bar and the LED legend of the row's controller.

Both return a `matplotlib.figure.Figure` (object API, no pyplot, no backend chosen at import);
`save` writes one. Tests read the figures' artists (tests/test_figures.py).

Host code; must not import tools.experiment or tools.report; must not be imported by simhost,
firmware or hal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import StrMethodFormatter

from hal.contract import TICK_HZ
from simhost.field import Field
from simhost.scenario import Scenario
from tools.plot import draw_arena, field_colorbar, led_handles
from tools.stats import LEVEL, MIN_INTERVAL_N, mean_ci, shown_half

#: Okabe-Ito's colour-blind safe palette (its yellow left out: unreadable on white), one per row.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#000000", "#56B4E9")
#: The panels of `over_time`: metric, axis label.
PANELS = (("clusters", "number of clusters"), ("aabb_largest", "AABB of the largest cluster (mm²)"))
#: Smoothing window, as a fraction of the run (centred; 200 ticks of a 10,000-tick run).
SMOOTH_FRACTION = 0.02
LABEL_FONT = 8.0
#: Gid of the end labels, so that tests (and callers) can find them among a figure's texts.
END_LABEL = "end-label"


@dataclass(frozen=True)
class Curve:
    """One row's series: metric -> [trials, T] over `tick`, with the range each metric can take."""

    label: str
    colour: str
    #: matplotlib line style: "--" for a row that boots from a table, else its place's (row_colour).
    style: str
    tick: np.ndarray
    values: dict[str, np.ndarray]
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)


def row_colour(index: int, from_table: bool) -> tuple[str, str]:
    """(colour, line style) of an experiment's index-th row: a colour each (other styles past the
    palette's length); a row that boots from a table is dashed as well."""
    style = "--" if from_table else ("-", ":", "-.")[(index // len(PALETTE)) % 3]
    return PALETTE[index % len(PALETTE)], style


def smoothing(ticks: np.ndarray) -> int:
    """Half-width, in recorded points, of the moving average over SMOOTH_FRACTION of the run."""
    if len(ticks) < 3:
        return 0
    return int(round(SMOOTH_FRACTION * float(ticks[-1] - ticks[0]) / _step(ticks) / 2.0))


def moving_average(values: np.ndarray, half: int) -> np.ndarray:
    """Centred moving average over 2 * half + 1 points along the last axis; shorter at the ends
    (the mean of the points there are), so the first and last values are not pulled to zero."""
    v = np.asarray(values, dtype=np.float64)
    if half <= 0:
        return v
    pad = [(0, 0)] * (v.ndim - 1) + [(1, 0)]
    c = np.pad(np.cumsum(v, axis=-1), pad)
    n = v.shape[-1]
    i = np.arange(n)
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, n)
    return (c[..., hi] - c[..., lo]) / (hi - lo)


def spread(want: np.ndarray, gap: float, lo: float, hi: float) -> np.ndarray:
    """Positions as close to `want` as they can be with at least `gap` between any two, within
    [lo, hi] where there is room: neighbours that would collide are merged into a block centred
    on their wishes (isotonic regression, pool adjacent violators), blocks kept inside the range."""
    want = np.asarray(want, dtype=np.float64)
    order = np.argsort(want, kind="stable")
    blocks: list[list[int]] = []  # member indices into `order`, in order
    starts: list[float] = []

    def start_of(members: list[int]) -> float:
        s = float(np.mean([want[order[m]] - gap * j for j, m in enumerate(members)]))
        top = hi - gap * (len(members) - 1)
        return min(max(s, lo), top) if top >= lo else lo

    for k in range(len(order)):
        blocks.append([k])
        starts.append(start_of([k]))
        while len(blocks) > 1 and starts[-2] + gap * len(blocks[-2]) > starts[-1]:
            merged = blocks[-2] + blocks[-1]
            blocks[-2:] = [merged]
            starts[-2:] = [start_of(merged)]
    out = np.empty_like(want)
    for members, s in zip(blocks, starts):
        for j, m in enumerate(members):
            out[order[m]] = s + gap * j
    return out


def _text_width_px(fig: Figure, renderer, text: str, size: float) -> float:
    t = fig.text(0, 0, text, fontsize=size)
    w = t.get_window_extent(renderer).width
    t.remove()
    return w


def over_time(title: str, curves: list[Curve], trials: int) -> Figure:
    """Clusters and AABB coverage over time, one mean line and band per curve, labelled at its end."""
    dpi = 120
    fig = Figure(figsize=(9.0, 7.6), dpi=dpi)
    renderer = FigureCanvasAgg(fig).get_renderer()
    label_w = max(_text_width_px(fig, renderer, c.label, LABEL_FONT) for c in curves) / dpi
    legend_rows = math.ceil(len(curves) / 3) + 1
    w_in, h_in = fig.get_size_inches()
    fig.subplots_adjust(left=0.95 / w_in, right=1.0 - (label_w + 0.45) / w_in, top=1.0 - 1.35 / h_in,
                        bottom=(0.75 + 0.2 * legend_rows) / h_in, hspace=0.1)
    axes: list[Axes] = list(fig.subplots(2, 1, sharex=True))
    t0 = min(int(c.tick[0]) for c in curves)
    t1 = max(int(c.tick[-1]) for c in curves)
    half = smoothing(curves[0].tick)
    banded = False
    # Many rows: lighter bands and thinner lines, so that six overlapping bands do not hide the means.
    alpha, width = min(0.15, 0.5 / len(curves)), 2.2 if len(curves) <= 4 else 1.8
    for ax, (metric, ylabel) in zip(axes, PANELS):
        ends: list[tuple[float, float, Curve]] = []
        lows, highs = [], []
        for c in curves:
            series = moving_average(c.values[metric], smoothing(c.tick))
            mean, h, n = mean_ci(series)
            band = shown_half(h, n)
            lo, hi = c.bounds.get(metric, (-np.inf, np.inf))
            ax.plot(c.tick, mean, linestyle=c.style, color=c.colour, linewidth=width, label=c.label)
            shown = ~np.isnan(band)
            if shown.any():
                banded = True
                ax.fill_between(c.tick, np.maximum(mean - band, lo), np.minimum(mean + band, hi), where=shown,
                                color=c.colour, alpha=alpha, linewidth=0)
                lows.append(np.nanmin(np.maximum(mean - band, lo)))
                highs.append(np.nanmax(np.minimum(mean + band, hi)))
            lows.append(np.nanmin(mean))
            highs.append(np.nanmax(mean))
            ends.append((float(c.tick[-1]), float(mean[-1]), c))
        y0, y1 = float(np.nanmin(lows)), float(np.nanmax(highs))
        pad = 0.05 * (y1 - y0) if y1 > y0 else 1.0
        ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_xlim(t0, t1)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        _end_labels(fig, ax, ends)
    axes[0].yaxis.get_major_locator().set_params(integer=True)
    axes[1].yaxis.set_major_formatter(StrMethodFormatter("{x:,.0f}"))
    axes[-1].set_xlabel("tick")
    sec = axes[0].secondary_xaxis("top", functions=(lambda t: t / TICK_HZ, lambda s: s * TICK_HZ))
    sec.set_xlabel(f"time (s; {TICK_HZ} ticks = 1 s)")
    fig.suptitle(title, fontsize=12, y=1.0 - 0.12 / h_in, va="top")
    window = 2 * half * _step(curves[0].tick)
    smooth = (f"curves smoothed by a centred moving average over {window:,} ticks ({window / TICK_HZ:.1f} s)"
              if half else "curves not smoothed")
    fig.text(0.5, 1.0 - 0.45 / h_in, f"mean of {trials} trial(s) per row; shaded: {int(LEVEL * 100)}% confidence "
             f"band (Student t, clipped to possible values; none below {MIN_INTERVAL_N} trials);\n{smooth}",
             ha="center", va="top", fontsize=8.5, color="#333333")
    handles = [Line2D([], [], color=c.colour, linestyle=c.style, linewidth=width,
                      label=c.label) for c in curves]
    if banded:
        handles.append(Patch(facecolor="#888888", alpha=0.3, label=f"{int(LEVEL * 100)}% band"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.02))
    return fig


def _step(ticks: np.ndarray) -> int:
    """Ticks between two recorded points (record_every)."""
    return int(np.median(np.diff(ticks))) if len(ticks) > 1 else 1


def _end_labels(fig: Figure, ax: Axes, ends: list[tuple[float, float, Curve]]) -> None:
    """Each curve's label in the right margin, at its end's height or spread from its neighbours."""
    y0, y1 = ax.get_ylim()
    pos = ax.get_position()
    height_px = pos.height * fig.get_size_inches()[1] * fig.dpi
    gap = 1.5 * LABEL_FONT * fig.dpi / 72.0 / height_px * (y1 - y0)
    ys = spread(np.array([y for _, y, _ in ends]), gap, y0 + gap / 2, y1 - gap / 2)
    side = ax.get_yaxis_transform()  # x in axes fractions, y in data
    for (_, y, c), ly in zip(ends, ys):
        # Leader: level with the line's end, then to its label (the x axis ends where the data ends).
        ax.add_line(Line2D([1.0, 1.012, 1.032], [y, y, ly], transform=side, color=c.colour, linewidth=0.7,
                           clip_on=False))
        ax.text(1.04, ly, c.label, transform=side, color=c.colour, fontsize=LABEL_FONT, va="center", ha="left",
                clip_on=False, gid=END_LABEL)


def nearest_frames(recorded: np.ndarray, asked: list[int]) -> list[tuple[int, int]]:
    """(frame index, tick asked) per panel: the recorded frame nearest each asked tick (the earlier
    of two as near), one panel per frame, in tick order; an asked tick that was recorded wins."""
    recorded = np.asarray(recorded)
    picks: dict[int, int] = {}
    for t in asked:
        i = int(np.searchsorted(recorded, t))
        if i >= len(recorded) or (i > 0 and t - recorded[i - 1] <= recorded[i] - t):
            i -= 1
        i = max(i, 0)
        if i not in picks or abs(recorded[i] - t) < abs(recorded[i] - picks[i]):
            picks[i] = t
    return sorted(picks.items())


def snapshots(trace: Mapping[str, np.ndarray], sc: Scenario, fld: Field, label: str, seed: int,
              ticks: list[int]) -> Figure:
    """A strip of one trial (trace.npz's arrays) of scenario `sc` at the recorded frames nearest `ticks`."""
    rec = np.asarray(trace["tick"])
    picks = nearest_frames(rec, ticks)
    fig = Figure(figsize=(3.9 * len(picks) + 1.3, 5.3), dpi=100, layout="constrained")
    axes = fig.subplots(1, len(picks), squeeze=False)[0]
    im = None
    for k, (ax, (i, asked)) in enumerate(zip(axes, picks)):
        t = int(rec[i])
        title = f"t = {t:,} ({t / TICK_HZ:,.0f} s)" + ("" if t == asked else f"\nnearest recorded to {asked:,}")
        im = draw_arena(ax, fld, trace["x"][i], trace["y"][i], trace["heading"][i], trace["led"][i],
                        sc.coverage_radius_mm, sc.robot_radius_mm, sc.obstacles, title, sc.field_kind)
        if k:
            ax.set_ylabel("")
    field_colorbar(fig, im, list(axes))
    handles = led_handles(sc.controller, np.asarray(trace["led"])[[i for i, _ in picks]])
    fig.legend(handles=handles, loc="outside lower center", ncol=min(6, len(handles)), fontsize=8,
               title=f"LED ({sc.controller})", title_fontsize=8, frameon=False)
    fig.suptitle(f"{label}, trial seed {seed}: robots coloured by LED, discs of radius r_c = "
                 f"{sc.coverage_radius_mm} mm", fontsize=11)
    return fig


def shades(base: str, n: int) -> list[str]:
    """n colours from `base` (hex) towards white, darkest first: one family of rows."""
    rgb = np.array([int(base[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)
    out = []
    for k in range(n):
        c = rgb + (255 - rgb) * (0.62 * k / max(1, n - 1))
        out.append("#" + "".join(f"{int(round(v)):02x}" for v in c))
    return out


def outcome_bars(title: str, groups: list[str], rows: list[str], good: np.ndarray, trials: np.ndarray,
                 targets: Mapping[str, float] = {}, colours: list[str] | None = None) -> Figure:
    """Bars of good[g, r] / trials[g, r] (a fraction of trials; no bar where a row has no trial in a
    group), one cluster of bars per group, one colour per row (`colours`, default PALETTE), with each
    target (label -> fraction) as a line; the legend goes under the axes."""
    fig = Figure(figsize=(max(6.0, 0.16 * len(groups) * (len(rows) + 1) + 1.5), 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(rows))
    x = np.arange(len(groups), dtype=float)
    for r, label in enumerate(rows):
        have = trials[:, r] > 0
        frac = good[have, r] / trials[have, r]
        colour = colours[r] if colours else PALETTE[r % len(PALETTE)]
        hatch = "//" if colours is None and r >= len(PALETTE) else None
        ax.bar(x[have] + (r - (len(rows) - 1) / 2) * width, frac, width, label=label, color=colour,
               hatch=hatch, edgecolor="white", linewidth=0.5)
    for k, (label, value) in enumerate(targets.items()):
        ax.axhline(value, color="#555555", linestyle=(":", "--")[k % 2], linewidth=1.0)
        ax.annotate(label, (1.0, value), xycoords=("axes fraction", "data"), xytext=(3, 0),
                    textcoords="offset points", va="center", fontsize=LABEL_FONT)
    ax.set_xticks(x, groups, rotation=20, ha="right", fontsize=LABEL_FONT)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of trials")
    ax.set_title(title, fontsize=10)
    fig.legend(*ax.get_legend_handles_labels(), fontsize=LABEL_FONT, ncols=min(4, max(1, len(rows))),
               loc="outside lower center", frameon=False)
    return fig


def save(fig: Figure, path: Path) -> Path:
    fig.savefig(path)
    return path
