"""The committed obstacle layouts (scenarios/obstacles/): each loads, fits its robots, says what it
tests, and lies on or off the HRSF orbit as its name says, computed from the field and the shapes.

The orbit is the contour an HRSF robot follows: where the cone field's reading crosses tau_floor
(`Field.wall_band_max(r_c)`, as simhost.sim sets it). A layout named `*-on-orbit` must have an
obstacle that a robot on that contour would touch (an outline closer than one robot radius); a
layout named `*-off-orbit` must keep every obstacle more than a robot's diameter away.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from simhost.metrics import GOOD_OVERLAP
from simhost.placement import place_robots
from simhost.scenario import Scenario, load_scenario
from simhost.sim import Simulation, build_field
from tools import obstacle_table
from tools.experiment import load_experiment

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "scenarios" / "obstacles"
LAYOUTS = sorted(FOLDER.glob("*.toml"))
IDS = [p.stem for p in LAYOUTS]


def orbit_clearance(sc: Scenario) -> list[float]:
    """Per obstacle: the smallest distance (mm) from the HRSF orbit's contour to its outline."""
    hrsf = sc.with_overrides(controller="hrsf-hardcoded")
    field = build_field(hrsf)
    tau = field.wall_band_max(float(hrsf.coverage_radius_mm))
    step = 1.0
    xs = np.arange(0.0, hrsf.arena_width_mm + step / 2, step)
    ys = np.arange(0.0, hrsf.arena_height_mm + step / 2, step)
    gx, gy = np.meshgrid(xs, ys)
    inside = field.reading(gx, gy) >= tau
    # Contour points: a grid point whose right or lower neighbour is on the other side of tau.
    edge = np.zeros_like(inside)
    edge[:, :-1] |= inside[:, :-1] != inside[:, 1:]
    edge[:-1, :] |= inside[:-1, :] != inside[1:, :]
    px, py = gx[edge], gy[edge]
    assert px.size > 100, "the cone field has no orbit contour"
    return [float(ob.distance(px, py).min()) for ob in hrsf.obstacles]


def test_at_least_five_layouts_each_with_an_experiment() -> None:
    assert len(LAYOUTS) >= 5
    assert not load_experiment(FOLDER / "experiments" / "no-obstacles.toml").base.obstacles
    for p in LAYOUTS:
        exp = load_experiment(FOLDER / "experiments" / p.name)
        assert {r.controller for r in exp.rows} == {"hrsf-hardcoded", "lrsf-hardcoded"}
        assert exp.trials == 10 and exp.ticks == 10_000
        assert exp.base.obstacles == load_scenario(p).obstacles, f"{p.name}: its experiment runs another layout"
    for p in [*LAYOUTS, FOLDER / "no-obstacles.toml"]:
        exp = load_experiment(FOLDER / "experiments" / p.name)
        got = set()
        for r in exp.rows:
            sc = exp.scenario(r, 0)
            got.add((r.controller, dict(sc.params).get("tracker", 1), sc.radio_loss))
        # issue 15's grid: each controller with the tracker, and from messages only at 0, 10% and 30% loss
        assert got == {(c, t, loss) for c in ("hrsf-hardcoded", "lrsf-hardcoded")
                       for t, loss in ((1, 0.0), (0, 0.0), (0, 0.1), (0, 0.3))}, p.name


@pytest.mark.parametrize("path", LAYOUTS, ids=IDS)
def test_layout_loads_fits_and_says_what_it_tests(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# ") and "Tests:" in text, f"{path.name}: the opening comment says what it tests"
    sc = load_scenario(path)
    assert sc.obstacles, f"{path.name} has no obstacles"
    assert {type(ob).__name__ for ob in sc.obstacles} <= {"CircleObstacle", "BoxObstacle"}
    r = float(sc.robot_radius_mm)
    for seed in range(10):
        xy, _ = place_robots(sc.robots, sc.arena_width_mm, sc.arena_height_mm, r, seed, sc.obstacles)
        for ob in sc.obstacles:
            assert (ob.distance(xy[:, 0], xy[:, 1]) >= r).all(), f"{path.name} seed {seed}: a robot inside an obstacle"
    for ctrl in ("hrsf-hardcoded", "lrsf-hardcoded"):
        Simulation(sc.with_overrides(controller=ctrl, seed=0))  # builds: field, placement, world


@pytest.mark.parametrize("path", LAYOUTS, ids=IDS)
def test_layout_is_on_or_off_the_hrsf_orbit_as_named(path: Path) -> None:
    sc = load_scenario(path)
    clearance = orbit_clearance(sc)
    r = float(sc.robot_radius_mm)
    if path.stem.endswith("-on-orbit"):
        assert min(clearance) < r, f"{path.name}: no obstacle reaches the orbit (clearances {clearance})"
    elif path.stem.endswith("-off-orbit"):
        assert min(clearance) > 2 * r, f"{path.name}: an obstacle is near the orbit (clearances {clearance})"
    else:
        pytest.fail(f"{path.name}: name it *-on-orbit.toml or *-off-orbit.toml")


def test_orbit_clearance_sees_an_obstacle_on_and_off_the_orbit() -> None:
    """The check itself can fail: a disc on the contour is on it, one at the centre is not."""
    on = load_scenario(FOLDER / "large-circle-on-orbit.toml")
    off = on.with_overrides(obstacles=(type(on.obstacles[0])(450.0, 450.0, 50.0),))
    assert orbit_clearance(on)[0] < 0  # the contour runs through the disc
    assert orbit_clearance(off)[0] > 300


def _trial(d: Path, clusters: int, overlap: float, stable: int | None) -> None:
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps({"final": {"clusters": clusters, "max_overlap": overlap},
                                                "time_to_stable_cluster": stable}))


def test_obstacle_table_needs_both_one_cluster_and_good_overlaps(tmp_path: Path) -> None:
    row = tmp_path / "layout-a" / "hrsf-hardcoded"
    _trial(row / "trial-0", 1, 0.01, 3000)
    _trial(row / "trial-1", 1, 0.03, 5000)  # one cluster, but an overlap over 2%
    _trial(row / "trial-2", 2, 0.0, None)
    (row / "trial-3").mkdir()  # half-written: no summary.json
    (tmp_path / "layout-a" / "figures").mkdir()
    other = tmp_path / "layout-b" / "lrsf-hardcoded"
    _trial(other / "trial-0", 1, 0.0, 100)
    lines = obstacle_table.table(tmp_path)
    assert lines[0] == "| row | layout-a | layout-b |"
    # 1 of 3 is good (one cluster AND overlaps <= 2%); the two stable ones' mean; a row a layout lacks is "-"
    assert lines[2:] == ["| hrsf-hardcoded, tracker | 1/3 · 4,000 | - |", "| lrsf-hardcoded, tracker | - | 1/1 · 100 |"]
    assert obstacle_table.row_name("hrsf-hardcoded_messages_radio_loss_0.1") == "hrsf-hardcoded, messages, loss 0.1"
    png = obstacle_table.figure(tmp_path, tmp_path / "bars.png")
    assert png.stat().st_size > 1000


def test_outcome_bars_are_the_fractions_of_good_trials() -> None:
    from tools.figures import outcome_bars

    good = np.array([[9.0, 0.0], [3.0, 2.0]])
    trials = np.array([[10.0, 0.0], [10.0, 4.0]])
    fig = outcome_bars("t", ["a", "b"], ["r1", "r2"], good, trials, {"target": 0.9})
    ax = fig.axes[0]
    heights = sorted(round(p.get_height(), 3) for p in ax.patches)
    assert heights == [0.3, 0.5, 0.9]  # no bar where a row has no trial
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b"]
    assert [ln.get_ydata()[0] for ln in ax.get_lines()] == [0.9]


def test_obstacle_table_refuses_a_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert obstacle_table.main([str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a folder" in err
    (tmp_path / "layout-a" / "row" / "trial-0").mkdir(parents=True)  # half-written only
    assert obstacle_table.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no complete trial" in err


@pytest.mark.slow
def test_lrsf_gets_round_the_walls_between_quadrants() -> None:
    """Seed 3 of walls-off-orbit ended in 5 clusters before the sidestep rule (robots pressed
    against the walls between quadrants); now it ends as one cluster with good overlaps."""
    sc = load_scenario(FOLDER / "walls-off-orbit.toml").with_overrides(controller="lrsf-hardcoded", seed=3)
    sim = Simulation(sc)
    final = sim.run(record_every=100).summary()["final"]
    assert sum(c.sidesteps for c in sim.controllers) > 0  # the rule fired
    assert final["clusters"] == 1 and final["max_overlap"] <= GOOD_OVERLAP, final


@pytest.mark.slow
def test_hrsf_detours_round_the_obstacles_on_its_orbit() -> None:
    """Seed 0 of measured-on-orbit (issue 15's layout) ended in 5 clusters before the detour rule
    (robots pushing against the obstacles on the orbit); now it ends as one cluster with good
    overlaps."""
    sc = load_scenario(FOLDER / "measured-on-orbit.toml").with_overrides(controller="hrsf-hardcoded", seed=0)
    sim = Simulation(sc)
    final = sim.run(record_every=100).summary()["final"]
    assert sum(c.detours for c in sim.controllers) > 0  # the rule fired
    assert final["clusters"] == 1 and final["max_overlap"] <= GOOD_OVERLAP, final
