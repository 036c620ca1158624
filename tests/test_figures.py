"""The figures, as a reader sees them: checked on the artists matplotlib renders (tools.figures,
tools.plot, tools.report's groups), from synthetic trials (no simulation) and one short run.

What is checked: end labels' rendered extents do not overlap one another, stay inside the figure
and are in their row's colour; bands stay within what a metric can be; the x axis spans the data
exactly; a second axis gives seconds; titles (paper figures vs a custom grid's); legends; the
snapshot strip's first panel is the tick asked; final.png's field is drawn crisp for quadrants
with a colour bar and an LED legend; plotting selects no backend and report imports no experiment.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection

from firmware import CONTROLLERS
from simhost.scenario import Scenario
from simhost.sim import Simulation, build_field
from tools.experiment import Experiment, Row, paper_experiment
from tools.figures import END_LABEL, Curve, moving_average, nearest_frames, over_time, row_colour, snapshots, spread
from tools.plot import LED_MEANINGS, save_final_png
from tools.report import _bounds, figure_groups

ROOT = Path(__file__).resolve().parents[1]


def _curves(n_rows: int, trials: int = 5, ticks: int = 10_000, step: int = 10, same_end: bool = True) -> list[Curve]:
    """Noisy synthetic rows: clusters near 1 at the end (labels would collide), areas near 0 at the start."""
    rng = np.random.default_rng(7)
    t = np.arange(0, ticks + 1, step)
    sc = Scenario()
    out = []
    for k in range(n_rows):
        clusters = np.clip(np.round(6 * np.exp(-t / 2000.0) + rng.normal(0, 1.5, (trials, t.size))), 1, 8)
        if same_end:
            clusters[:, -50:] = 1.0
        aabb = np.clip(2e5 + 1e4 * k + rng.normal(0, 8e4, (trials, t.size)), 0, None) * np.minimum(1, t / 3000.0)
        colour, style = row_colour(k, from_table=k % 3 == 2)
        out.append(Curve(f"row {k} with a long label epsilon=0.{k}", colour, style, t,
                         {"clusters": clusters, "aabb_largest": aabb}, _bounds(sc)))
    return out


def _drawn(fig):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


@pytest.mark.parametrize("rows", [2, 4, 6])
def test_end_labels_do_not_overlap_and_stay_in_the_figure(rows):
    curves = _curves(rows)
    fig = over_time("test", curves, trials=5)
    r = _drawn(fig)
    whole = fig.bbox
    for ax in fig.axes[:2]:
        labels = [t for t in ax.texts if t.get_gid() == END_LABEL]
        assert [t.get_text() for t in labels] == [c.label for c in curves]
        assert [t.get_color() for t in labels] == [c.colour for c in curves]
        boxes = [t.get_window_extent(r) for t in labels]
        for i, a in enumerate(boxes):
            assert whole.x0 <= a.x0 and a.x1 <= whole.x1 and whole.y0 <= a.y0 and a.y1 <= whole.y1, labels[i]
            assert a.x0 >= ax.get_window_extent(r).x1  # in the margin, right of the data
            for b in boxes[i + 1:]:
                assert not a.overlaps(b), (a, b)


def test_bands_stay_within_what_is_possible():
    curves = _curves(3)
    fig = over_time("test", curves, trials=5)
    _drawn(fig)
    for ax, metric in zip(fig.axes[:2], ("clusters", "aabb_largest")):
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(bands) == len(curves)
        for band, c in zip(bands, curves):
            lo, hi = c.bounds[metric]
            ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
            assert ys.min() >= lo - 1e-9 and ys.max() <= hi + 1e-9, (metric, ys.min(), ys.max())
    # and without clipping they would have left the range: the check above could fail
    s = moving_average(curves[0].values["clusters"], 10)
    assert (s.mean(axis=0) - 2.13 * s.std(axis=0, ddof=1) / np.sqrt(5)).min() < 1.0


def test_x_axis_is_the_data_range_with_seconds_on_top():
    curves = _curves(2, ticks=7_000)
    fig = over_time("test", curves, trials=5)
    _drawn(fig)
    for ax in fig.axes[:2]:
        assert ax.get_xlim() == (0.0, 7_000.0)
    sec = [a for a in fig.axes[0].child_axes if "ticks = 1 s" in a.get_xlabel()]
    assert sec and sec[0].get_xlim() == pytest.approx((0.0, 7_000.0 / 30.0))


def test_no_band_below_three_trials_and_the_subtitle_says_so():
    fig = over_time("test", _curves(2, trials=2), trials=2)
    _drawn(fig)
    assert not [c for ax in fig.axes for c in ax.collections if isinstance(c, PolyCollection)]
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "none below 3 trials" in texts and "moving average over 200 ticks" in texts


def test_legend_has_every_row_with_its_colour_and_style():
    curves = _curves(4)
    fig = over_time("test", curves, trials=5)
    (legend,) = fig.legends
    lines = legend.get_lines()
    assert [t.get_text() for t in legend.get_texts()][:4] == [c.label for c in curves]
    assert [ln.get_color() for ln in lines[:4]] == [c.colour for c in curves]
    assert lines[2].get_linestyle() == "--"  # from a table: dashed as well as its own colour
    assert len({c.colour for c in curves}) == 4


def test_spread_keeps_the_gap_and_the_range():
    ys = spread(np.array([1.0, 1.0, 1.0, 5.0, 1.1]), 0.5, 0.8, 5.2)
    s = np.sort(ys)
    assert np.all(np.diff(s) >= 0.5 - 1e-12) and s[0] >= 0.8 and s[-1] <= 5.2
    assert ys[3] == pytest.approx(5.0)  # a label with room stays where its line ends
    assert list(np.argsort(ys, kind="stable")) == [0, 1, 2, 4, 3]  # order kept: leader lines do not cross


def test_paper_titles_and_custom_titles():
    paper = figure_groups(paper_experiment(trials=2))
    assert [g[0] for g in paper] == ["fig6_lrsf.png", "fig9_hrsf.png", "fig10_all.png"]
    assert "Fig. 6" in paper[0][1] and len(paper[2][2]) == 6
    rows = [Row(f"lrsf-rl decision_ticks={d}", "lrsf-rl", "", (("decision_ticks", d),)) for d in (30, 60, 90)]
    rows += [Row("hrsf-hardcoded", "hrsf-hardcoded"), Row("hrsf-rl", "hrsf-rl"), Row("lrsf-hardcoded", "lrsf-hardcoded")]
    custom = figure_groups(Experiment("decision-period", rows, trials=2))
    assert [g[0] for g in custom] == ["lrsf.png", "hrsf.png", "all.png"]
    for _, title, _ in custom:
        assert "Fig." not in title and "paper" not in title and title.startswith("decision-period")
    only = figure_groups(Experiment("lr", rows[:3], trials=2))
    assert [g[0] for g in only] == ["lrsf.png"]  # "all" would repeat it


def test_nearest_frames_says_the_tick_asked():
    rec = np.array([0, 10, 20, 30])
    assert nearest_frames(rec, [0, 20]) == [(0, 0), (2, 20)]
    assert nearest_frames(rec, [1, 14, 16, 99]) == [(0, 1), (1, 14), (2, 16), (3, 99)]
    assert nearest_frames(rec, [30, 99]) == [(3, 30)]  # the exact one wins the frame


@pytest.fixture(scope="module")
def short_run():
    sc = Scenario().with_overrides(controller="lrsf-hardcoded", ticks=60, seed=1)
    sim = Simulation(sc)
    return sc, sim, sim.run(record_every=10)


def test_snapshot_first_panel_is_the_tick_asked_with_legend_and_colour_bar(short_run):
    sc, sim, res = short_run
    trace = {"tick": res.tick, "x": res.x, "y": res.y, "heading": res.heading, "led": res.led}
    fig = snapshots(trace, sc, build_field(sc), "lrsf-hardcoded", 1, [0, 30, 60])
    r = _drawn(fig)
    panels = [a for a in fig.axes if a.get_title()]
    assert [a.get_title().split(" (")[0] for a in panels] == ["t = 0", "t = 30", "t = 60"]
    assert fig.legends and "stopped" in " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert any("field value" in a.get_ylabel() for a in fig.axes)  # the colour bar
    for a in panels:  # x label inside the figure (it was clipped)
        box = a.xaxis.label.get_window_extent(r)
        assert box.y0 >= fig.bbox.y0 and box.y1 <= fig.bbox.y1
    asked = snapshots(trace, sc, build_field(sc), "x", 1, [1])
    assert "nearest recorded to 1" in [a for a in asked.axes if a.get_title()][0].get_title()


def test_final_png_has_crisp_quadrants_a_colour_bar_and_an_led_legend(short_run, tmp_path, monkeypatch):
    sc, sim, res = short_run
    seen = {}
    from matplotlib.figure import Figure

    real = Figure.savefig

    def keep(self, *a, **k):
        seen["fig"] = self
        return real(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", keep)
    path = save_final_png(tmp_path / "final.png", sim.field, res, "title")
    assert path.stat().st_size > 0
    fig = seen["fig"]
    (im,) = fig.axes[0].images
    assert im.get_interpolation() == "nearest"  # quadrant borders are sharp
    assert any("field value" in a.get_ylabel() for a in fig.axes)
    legend_text = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert "heading for Q1" in legend_text and "backing off" in legend_text


def test_every_controller_has_led_meanings():
    assert set(LED_MEANINGS) == set(CONTROLLERS)


def _imports(path: Path) -> tuple[set[str], list[str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    mods, calls = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "use" \
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "matplotlib":
            calls.append(path.name)
    return mods, calls


def test_no_backend_chosen_no_pyplot_and_no_import_circle():
    for p in sorted((ROOT / "tools").glob("*.py")):
        mods, calls = _imports(p)
        assert not calls, f"{p.name} calls matplotlib.use"
        assert "matplotlib.pyplot" not in mods, f"{p.name} imports pyplot"
    for name in ("report.py", "figures.py", "plot.py"):
        assert "tools.experiment" not in _imports(ROOT / "tools" / name)[0], name
