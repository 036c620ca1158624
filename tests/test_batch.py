"""Trials stepped together (simhost.batch) give each trial exactly what it gives alone: the
frames, the trace hash, the metrics, the recordings, the faults and the radio totals; a trial
that breaks an invariant leaves the batch and the others go on; an experiment's outputs do not
depend on --batch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware import CONTROLLERS
from hal.errors import InitError
import simhost.batch
from simhost.batch import BatchSimulation, batch_key
from simhost.batch_sensors import BATCH_FRAME_MIN, BatchSensors
from simhost.invariants import InvariantError
from simhost.scenario import Scenario, load_scenario
from simhost.sensors import pose_key
from simhost.sim import Simulation
from tools.cli import main as lcn
from tools.experiment import plan_batches

ROOT = Path(__file__).resolve().parents[1]
BASE = Scenario()


class Faulty(CONTROLLERS["lrsf-hardcoded"]):
    """lrsf-hardcoded whose robot 3 raises at tick 40 (a firmware bug in one robot)."""

    def __init__(self, hal, params):
        super().__init__(hal, params)
        self._h = hal

    def step(self):
        if self._h.index == 3 and self._h.ticks() == 40:
            raise ZeroDivisionError("robot 3's bug")
        super().step()


def same_result(a, b) -> None:
    assert a.trace_sha256 == b.trace_sha256
    assert a.metrics == b.metrics
    for name in ("tick", "x", "y", "heading", "led", "state"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert [f.__dict__ for f in a.faults] == [f.__dict__ for f in b.faults]
    assert a.radio == b.radio


def frame_fields(f) -> dict:
    out = {k: getattr(f, k) for k in ("floor", "obstacle", "nb_dist", "nb_start", "nb_count", "cluster_size", "pose")}
    out["labels"] = f.labels.tolist()
    out["pairs"] = [a.tolist() for a in f.pairs]
    out["coverage"] = [f.coverage(k) for k in range(len(f.obstacle))]
    out["metrics"] = f.metrics(f._model.r_c)
    return out


def batch_vs_alone(specs, ticks=120, record_every=10):
    """[(scenario, controller_cls)] run alone and as one batch: both results, trial by trial."""
    alone = [Simulation(sc, controller_cls=cls).run(record_every=record_every) for sc, cls in specs]
    together = BatchSimulation([Simulation(sc, controller_cls=cls) for sc, cls in specs]).run(record_every=record_every)
    return alone, together


def test_a_mixed_batch_gives_every_trial_its_own_run():
    # Different controllers and seeds, the tracker off (messages instead), radio loss and
    # latency, a robot whose firmware faults: all LRSF (one field), so one batch.
    specs = [
        (BASE.with_overrides(controller="lrsf-hardcoded", ticks=120, seed=0), None),
        (BASE.with_overrides(controller="lrsf-rl", ticks=120, seed=1), None),
        (BASE.with_overrides(controller="lrsf-rl", ticks=120, seed=2, params=(("tracker", 0),), radio_loss=0.3), None),
        (BASE.with_overrides(controller="lrsf-hardcoded", ticks=120, seed=3, params=(("tracker", 0),),
                             radio_latency_ticks=2), None),
        (BASE.with_overrides(controller="lrsf-hardcoded", ticks=120, seed=4), Faulty),
    ]
    alone, together = batch_vs_alone(specs, record_every=7)
    for a, b in zip(alone, together):
        same_result(a, b)
    assert alone[2].radio and alone[2].radio["lost"] > 0 and alone[3].radio  # the radio did carry messages
    assert [f.robot for f in alone[4].faults] == [3] and alone[4].faults[0].tick == 40
    assert len({r.trace_sha256 for r in alone}) == len(alone)


def test_an_obstacle_layout_batch_gives_every_trial_its_own_run():
    layout = load_scenario(ROOT / "scenarios" / "obstacles" / "boxes-on-orbit.toml")
    specs = [(layout.with_overrides(controller=c, ticks=150, seed=s), None)
             for c, s in (("hrsf-hardcoded", 0), ("hrsf-rl", 1), ("hrsf-hardcoded", 2))]
    alone, together = batch_vs_alone(specs, ticks=150)
    for a, b in zip(alone, together):
        same_result(a, b)


@pytest.mark.parametrize("robots, python_max, r_c", [(8, 20, 75), (8, 0, 75), (30, 20, 75), (120, 20, 75),
                                                     (20, 20, 11)])
def test_batched_frames_equal_each_arena_s_own_frame(robots, python_max, r_c):
    # Crowded arenas (many pairs and contacts), plain-Python and numpy frame styles, a swarm past
    # the direct pair search, coverage discs smaller than the contact reach (its own search).
    side = 400.0 if robots <= 30 else 1200.0
    scs = [BASE.with_overrides(controller=c, robots=robots, seed=s, arena_width_mm=side, arena_height_mm=side,
                               coverage_radius_mm=r_c)
           for c, s in (("hrsf-hardcoded", 0), ("hrsf-rl", 5), ("hrsf-hardcoded", 9))]
    sims = [Simulation(sc) for sc in scs]
    for s in sims:
        s.sensors.python_max = python_max
    for _ in range(30):
        for s in sims:
            s.step()
    xy = np.concatenate([s.world.xy for s in sims])
    heading = np.concatenate([s.world.heading for s in sims])
    frames = BatchSensors([s.sensors for s in sims], robots).frames(xy, heading)
    for s, f in zip(sims, frames):
        s.sensors._last_py = None  # (the batch kept its frame there: the arena's own is built anew)
        own = s.sensors.frame(s.world.xy, s.world.heading)
        assert own is not f
        assert frame_fields(f) == frame_fields(own)
        assert (f._xy_lists is None) == (own._xy_lists is None)  # the same style as alone
    if r_c > 20:
        assert any(n > 1 for f in frames for n in f.cluster_size)  # the check saw neighbours
    else:
        assert any(b for f in frames for b in f.obstacle)  # ... or contacts, from the arenas' own searches


class Halting(CONTROLLERS["hrsf-hardcoded"]):
    """hrsf-hardcoded whose robots all stop dead at tick HALT (a swarm standing still)."""

    HALT = 60

    def __init__(self, hal, params):
        super().__init__(hal, params)
        self._h = hal

    def step(self):
        if self._h.ticks() >= self.HALT:
            self._h.drive(0, 0)
        else:
            super().step()


class LateHalting(Halting):
    HALT = 90


def test_arenas_standing_still_get_their_last_frame_again_and_each_trial_its_own_run(monkeypatch):
    # Trials 0 and 4 stand still from tick 60, trial 3 from 90, trials 1 and 2 never: the arenas
    # that moved are computed together (all five, then 1, 2 and 3), then each alone (1 and 2:
    # fewer than BATCH_FRAME_MIN).
    specs = [(BASE.with_overrides(controller="hrsf-hardcoded", ticks=150, seed=s), cls)
             for s, cls in ((0, Halting), (1, None), (2, None), (3, LateHalting), (4, Halting))]
    built = []

    class Counting(BatchSensors):  # a subclass, not a patched method: compiled, _build is a native call
        def _build(self, models, xy, heading):
            built.append(len(models))
            return super()._build(models, xy, heading)

    monkeypatch.setattr(simhost.batch, "BatchSensors", Counting)
    alone, together = batch_vs_alone(specs, ticks=150)
    for a, b in zip(alone, together):
        same_result(a, b)
    assert BATCH_FRAME_MIN == 3
    assert built[:61] == [5] * 61 and set(built[62:]) == {3} and 25 < len(built) - 61 <= 31


def test_a_batch_s_pose_keys_are_each_arena_s_own():
    sims = [Simulation(BASE.with_overrides(controller="hrsf-hardcoded", seed=s)) for s in range(3)]
    for _ in range(5):
        for s in sims:
            s.step()
    xy = np.concatenate([s.world.xy for s in sims])
    heading = np.concatenate([s.world.heading for s in sims])
    bs = BatchSensors([s.sensors for s in sims], 8)
    frames = bs.frames(xy, heading)
    for s, f in zip(sims, frames):
        assert s.sensors.still_frame(pose_key(s.world.xy, s.world.heading)) is f
    heading[9] = np.nextafter(heading[9], 10.0)  # one bit of one heading in arena 1
    again = bs.frames(xy, heading)
    assert again[0] is frames[0] and again[2] is frames[2] and again[1] is not frames[1]


def test_a_trial_that_breaks_an_invariant_leaves_the_batch_and_the_others_go_on():
    specs = [BASE.with_overrides(controller="hrsf-hardcoded", ticks=100, seed=s) for s in range(3)]
    alone = [Simulation(sc).run() for sc in specs]
    sims = [Simulation(sc) for sc in specs]
    leaky = sims[1].world
    real = leaky.advance

    def advance(refresh=True):  # robot 2 of trial 1 tunnels out through the east wall at tick 40
        if sims[1].tick >= 39:
            body = leaky.bodies[2]
            body.position = (950.0, body.position.y)
        return real(refresh)

    leaky.advance = advance
    out = BatchSimulation(sims).run()
    assert isinstance(out[1], InvariantError) and "robot 2" in str(out[1]) and "tick 40" in str(out[1])
    assert not hasattr(out[1], "partial")  # a broken invariant keeps nothing
    same_result(alone[0], out[0])
    same_result(alone[2], out[2])


def test_only_compatible_new_trials_are_batched():
    a = Simulation(BASE.with_overrides(controller="lrsf-hardcoded", ticks=50))
    b = Simulation(BASE.with_overrides(controller="hrsf-hardcoded", ticks=50))  # another field
    assert batch_key(a.scenario) != batch_key(b.scenario)
    with pytest.raises(InitError, match="batch_key"):
        BatchSimulation([a, b])
    c = Simulation(BASE.with_overrides(controller="lrsf-rl", ticks=50, seed=3))
    c.step()
    with pytest.raises(InitError, match="tick 0"):
        BatchSimulation([a, c])


def test_batches_group_compatible_trials_and_cover_every_worker():
    def job(controller, seed, ticks=100):
        return (BASE.with_overrides(controller=controller, seed=seed, ticks=ticks), None, "o", f"d{controller}{seed}", 10, {})

    todo = [job("lrsf-rl", s) for s in range(5)] + [job("hrsf-rl", s) for s in range(5)] + [job("lrsf-rl", 9, 50)]
    batches = plan_batches(todo, 16, jobs=1)
    assert [[j[3] for j in b] for b in batches] == [[f"dlrsf-rl{s}" for s in range(5)],
                                                     [f"dhrsf-rl{s}" for s in range(5)], ["dlrsf-rl9"]]
    assert [len(b) for b in plan_batches(todo, 2, jobs=1)] == [2, 2, 1, 2, 2, 1, 1]
    assert sorted(len(b) for b in plan_batches(todo[:5], 16, jobs=2)) == [2, 3]  # both workers busy
    assert sum(len(b) for b in plan_batches(todo, 16, jobs=8)) == len(todo)
    # A group of two rows is dealt out: each batch holds half of each row (the same work).
    mixed = [job("lrsf-hardcoded", s) for s in range(6)] + [job("lrsf-rl", s) for s in range(6)]
    halves = plan_batches(mixed, 6, jobs=1)
    assert [[j[3] for j in b] for b in halves] == [
        [f"dlrsf-hardcoded{s}" for s in (0, 2, 4)] + [f"dlrsf-rl{s}" for s in (0, 2, 4)],
        [f"dlrsf-hardcoded{s}" for s in (1, 3, 5)] + [f"dlrsf-rl{s}" for s in (1, 3, 5)]]
    assert [len(b) for b in plan_batches(mixed[:10], 4, jobs=1)] == [4, 3, 3]


@pytest.mark.slow
def test_an_experiment_s_outputs_do_not_depend_on_batching(tmp_path):
    spec = tmp_path / "exp.toml"
    spec.write_text('name = "b"\ntrials = 3\nticks = 200\n'
                    '[[rows]]\ncontroller = "lrsf-hardcoded"\n'
                    '[[rows]]\ncontroller = "lrsf-rl"\n[rows.params]\ntracker = 0\n'
                    '[[rows]]\ncontroller = "hrsf-rl"\n')
    outs = {}
    for batch, jobs in ((1, 1), (16, 1), (2, 2)):
        out = tmp_path / f"b{batch}-j{jobs}"
        assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", str(jobs), "--batch", str(batch),
                    "--quiet"]) == 0
        outs[batch, jobs] = out
    ref = outs[1, 1]
    report = (ref / "report.md").read_text()
    for out in outs.values():
        for row in ("lrsf-hardcoded", "lrsf-rl", "hrsf-rl"):
            assert (out / row / "aggregate.csv").read_bytes() == (ref / row / "aggregate.csv").read_bytes()
            for s in range(3):
                d, r = out / row / f"trial-{s}", ref / row / f"trial-{s}"
                for name in ("metrics.csv", "trace.npz", "scenario.toml", "trial.json"):
                    assert (d / name).read_bytes() == (r / name).read_bytes(), (row, s, name)
                a, b = json.loads((d / "summary.json").read_text()), json.loads((r / "summary.json").read_text())
                for noisy in ("wall_s", "robot_steps_per_s", "provenance"):
                    a.pop(noisy), b.pop(noisy)
                assert a == b
        # The report's text differs only in the wall time and job counts it quotes.
        mask = [line for line in (out / "report.md").read_text().splitlines() if " s " not in line and "job" not in line]
        assert mask == [line for line in report.splitlines() if " s " not in line and "job" not in line]


@pytest.mark.parametrize("shared", [True, False])
def test_learning_rates_trained_together_learn_what_each_learns_alone(shared):
    from simhost.training import train, train_rates

    sc = BASE.with_overrides(controller="hrsf-rl", ticks=120, seed=7, decision_ticks=10)
    together = train_rates(sc, 2, [0.1, 0.5], shared=shared)
    for lr, got in zip((0.1, 0.5), together):
        alone = train(sc, 2, lr, shared=shared)
        assert got.learning_rate == lr and got.rows == alone.rows and got.table == alone.table
    assert together[0].table != together[1].table  # two rates, two tables: the check can tell them apart


def test_an_experiment_whose_batched_trial_breaks_an_invariant_writes_the_others_and_exits_3(tmp_path, monkeypatch,
                                                                                             capsys):
    import tools.experiment as experiment

    class OneBreaks(BatchSimulation):
        def run(self, record_every=10, progress=None):
            out = super().run(record_every, progress)
            out[1] = InvariantError("physics invariant broken at tick 40, robot 2: made up by the test")
            return out

    monkeypatch.setattr(experiment, "BatchSimulation", OneBreaks)
    spec = tmp_path / "exp.toml"
    spec.write_text('name = "b"\ntrials = 3\nticks = 30\n[[rows]]\ncontroller = "hrsf-hardcoded"\n')
    out = tmp_path / "out"
    assert lcn(["experiment", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "made up by the test" in err[0]
    done = sorted(p.name for p in (out / "hrsf-hardcoded").iterdir())
    assert done == ["trial-0", "trial-2"]  # the trials batched with it are kept; it is not


def test_an_experiment_s_progress_bar_moves_with_the_ticks_of_a_batch(tmp_path, monkeypatch):
    import tools.experiment as te

    seen = []

    class Bar:
        enabled = True

        def __init__(self, total, *a, **k):
            self.total = total

        def update(self, done):
            seen.append(done)

        def close(self):
            pass

    monkeypatch.setattr(te, "ProgressBar", Bar)
    spec = tmp_path / "e.toml"
    spec.write_text('name = "p"\ntrials = 4\nticks = 400\n[[rows]]\ncontroller = "lrsf-hardcoded"\n')
    g = te.run_trials(te.load_experiment(spec), tmp_path / "out", 1, quiet=False, batch=16)
    assert g.ran == 4
    # One batch of four trials: the bar passed through 1, 2 and 3 trials' worth of ticks on the way.
    assert {1, 2, 3} <= set(seen) and seen[-1] == 4 and seen == sorted(seen)
