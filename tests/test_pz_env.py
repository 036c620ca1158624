"""simhost.pz_env: PettingZoo's own API test, the observations against the HAL, determinism, and
tabular Q-learning through the environment giving `lcn train`'s table byte for byte."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from hal.errors import InitError  # noqa: E402
from simhost.pz_env import LEARNERS, SwarmParallelEnv  # noqa: E402
from simhost.pz_tabular import TabularQ, run_episode  # noqa: E402
from simhost.scenario import Scenario  # noqa: E402
from simhost.sim import Simulation  # noqa: E402
from simhost.training import train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def closing():
    envs: list[SwarmParallelEnv] = []
    yield envs.append
    for env in envs:
        env.close()


@pytest.mark.parametrize("learner", ["hrsf-rl", "lrsf-rl"])
def test_parallel_api_test_passes(learner, closing):
    env = SwarmParallelEnv(learner, robots=4, ticks=120)
    closing(env)
    parallel_api_test(env, num_cycles=1000)


def test_learners_by_name_and_bad_names():
    assert set(LEARNERS) >= {"hrsf-rl", "lrsf-rl"}
    assert "hrsf-hardcoded" not in LEARNERS
    with pytest.raises(InitError, match="not a learning controller; choose one of"):
        SwarmParallelEnv("hrsf-hardcoded")
    with pytest.raises(InitError, match="reward 'spacing'"):
        SwarmParallelEnv("hrsf-rl", reward="spacing")


def test_observation_is_the_hal_readings(closing):
    env = SwarmParallelEnv("hrsf-rl", robots=5, ticks=200)
    closing(env)
    obs, infos = env.reset(seed=7)
    f = env.OBS_FIELDS
    assert env.observation_space("robot_1").shape == (len(f),)
    assert env.action_space("robot_3").n == 3 and env.rl_actions == ("keep", "speed-up", "stop")
    assert all(infos[a]["decide"] for a in env.agents)  # tick 0: every robot's first decision
    for _ in range(5):
        obs, rewards, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    sim = env.sim
    frame = sim.frame
    for k, agent in enumerate(env.possible_agents):
        o = obs[agent]
        assert env.observation_space(agent).contains(o)
        row = dict(zip(f, o.tolist()))
        assert row["state"] == sim.controllers[k].learner.s
        assert (row["floor_a"], row["floor_b"], row["floor_c"]) == tuple(frame.floor[k])
        assert (row["x"], row["y"], row["heading"]) == tuple(frame.pose[k])
        assert row["cluster_size"] == frame.cluster_size[k]
        assert row["neighbors"] == frame.nb_count[k]
        s = frame.nb_start[k]
        n = row["neighbors"]
        dist = [row[f"dist_{m + 1}"] for m in range(4)]
        assert dist[:n] == list(frame.nb_dist[s:s + n]) and dist[n:] == [2 * sim.scenario.coverage_radius_mm] * (4 - n)
        if infos[agent]["decide"]:
            assert rewards[agent] == infos[agent]["reward_q10"] / 1024
        else:
            assert rewards[agent] == 0.0


def _actions_run(env: SwarmParallelEnv, seed: int) -> tuple[str, list]:
    """Run an episode with actions drawn from a fixed numpy stream; the trace hash and observations."""
    rng = np.random.default_rng(5)
    obs, infos = env.reset(seed=seed)
    seen = [obs]
    while env.agents:
        obs, _, _, _, infos = env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
        seen.append(obs)
    return env.sim._hash.hexdigest(), seen


def test_seeded_and_deterministic(closing):
    env = SwarmParallelEnv("lrsf-rl", robots=4, ticks=150)
    closing(env)
    h1, o1 = _actions_run(env, 3)
    h2, o2 = _actions_run(env, 3)
    h3, _ = _actions_run(env, 4)
    assert h1 == h2 and h1 != h3
    assert len(o1) == len(o2) and all(
        a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a) for a, b in zip(o1, o2))
    env.reset()  # no seed: the next one
    assert env.sim.scenario.seed == 5


def test_a_decider_without_an_action_is_refused(closing):
    env = SwarmParallelEnv("hrsf-rl", robots=3, ticks=50)
    closing(env)
    env.reset(seed=0)
    with pytest.raises(InitError, match="robot_1 decides at tick 0 and was given no action"):
        env.step({})
    env.reset(seed=0)
    with pytest.raises(InitError, match="action 9 is not in 0..2"):
        env.step({a: 9 for a in env.agents})


@pytest.mark.parametrize("learner", ["hrsf-rl", "lrsf-rl"])
def test_tabular_q_through_the_env_is_lcn_train(learner, closing):
    # Exploration high enough that both the greedy and the random branch of choose() are taken.
    sc = Scenario().with_overrides(controller=learner, ticks=300, seed=1000, epsilon=0.3)
    outcome = train(sc, 2, 0.1)
    env = SwarmParallelEnv(learner, sc.with_overrides(learning_rate=0.1))
    closing(env)
    agent = TabularQ(env)
    run_episode(env, agent, seed=1000)
    # Episode 0's trajectory is the simulator's, bit for bit (the env's decisions are the firmware's).
    ref = Simulation(sc.with_overrides(learning_rate=0.1), shared_table=True).run()
    assert env.sim._hash.hexdigest() == ref.trace_sha256
    run_episode(env, agent)  # seed 1001, the table carried over
    table = agent.table()
    assert sum(1 for v in table.values if v) >= 4  # it learned something
    assert table.blob() == outcome.table.blob()


def test_readme_training_loop_runs():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### Training through PettingZoo", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # the README's own block, as printed there
    table = scope["agent"].table()
    sc = Scenario().with_overrides(controller="hrsf-rl", ticks=300, seed=1000)
    assert table.blob() == train(sc, 3, sc.learning_rate).table.blob()  # "the same table as lcn train"


def test_only_the_env_modules_import_the_rl_extra():
    """`lcn run` must not need pettingzoo or gymnasium: only simhost/pz_*.py import them."""
    importers = []
    for path in sorted([*ROOT.glob("simhost/*.py"), *ROOT.glob("tools/*.py"), *ROOT.glob("firmware/*.py"),
                        *ROOT.glob("hal/*.py")]):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ("pettingzoo", "gymnasium") for n in names):
                importers.append(path.name)
    assert sorted(set(importers)) == ["pz_env.py"]
