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


@pytest.mark.parametrize("learner", ["hrsf-rl", "lrsf-rl", "lrsf-gather-rl", "hrsf-pace"])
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
        assert (row["floor_a"], row["floor_b"], row["floor_c"]) == tuple(frame.floor[3 * k : 3 * k + 3])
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
    return env.trace_sha256(), seen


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


# hrsf-pace too: its discount per epoch length and its cluster-wide exploration (which overrides the
# chosen action) reach TabularQ through infos["gamma_256"] and infos["taken"].
@pytest.mark.parametrize("learner", ["hrsf-rl", "lrsf-rl", "lrsf-gather-rl", "hrsf-pace"])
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
    assert env.trace_sha256() == ref.trace_sha256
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
        text = path.read_text(encoding="utf-8")
        if "pettingzoo" not in text and "gymnasium" not in text:
            continue
        tree = ast.parse(text)
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ("pettingzoo", "gymnasium") for n in names):
                importers.append(path.name)
    assert sorted(set(importers)) == ["pz_env.py"]


@pytest.mark.parametrize("learner", ["hrsf-rl", "lrsf-rl"])
def test_without_the_tracker_the_radio_keeps_its_order(learner, closing):
    # tracker = 0: n and the coverage from messages, so the order of sends within a tick matters.
    sc = Scenario().with_overrides(controller=learner, ticks=200, seed=11, epsilon=0.3, params=(("tracker", 0),))
    ref = Simulation(sc, shared_table=True)
    result = ref.run()
    assert result.radio and result.radio["sent"] > 0
    env = SwarmParallelEnv(learner, sc)
    closing(env)
    agent = TabularQ(env)
    run_episode(env, agent, seed=11)
    assert env.trace_sha256() == result.trace_sha256
    assert agent.table().values == tuple(ref.learners()[0].q.values)


def test_per_robot_tables_are_the_robots_own(closing):
    sc = Scenario().with_overrides(controller="hrsf-rl", robots=4, ticks=200, seed=2, epsilon=0.3)
    ref = Simulation(sc)  # each robot learns its own table
    ref.run()
    env = SwarmParallelEnv("hrsf-rl", sc)
    closing(env)
    agent = TabularQ(env, shared=False)
    run_episode(env, agent, seed=2)
    assert [agent.table(k).values for k in range(4)] == [tuple(lr.q.values) for lr in ref.learners()]


def test_named_and_callable_rewards(closing):
    got = {}
    for reward in ("learner", "eq2", lambda env, k, r: 7 * k):
        env = SwarmParallelEnv("hrsf-rl", robots=4, ticks=200, reward=reward)
        closing(env)
        rng = np.random.default_rng(1)
        obs, infos = env.reset(seed=1)
        seen = []
        while env.agents:
            obs, rewards, _, _, infos = env.step({a: int(rng.integers(3)) for a in env.agents})
            seen += [(a, i["tick"], i["reward_q10"]) for a, i in infos.items() if i["decide"]]
        got[reward if isinstance(reward, str) else "callable"] = seen
    # With the tracker and coverage_estimate = 0 the paper's learner pays exactly Eq. 2.
    assert got["learner"] == got["eq2"] and any(r for _, _, r in got["eq2"])
    assert [r for _, _, r in got["callable"]] == [7 * (int(a.split("_")[1]) - 1) for a, _, _ in got["callable"]]


def test_threads_end_with_close_or_when_collected():
    import gc
    import threading

    before = threading.active_count()
    env = SwarmParallelEnv("hrsf-rl", robots=3, ticks=50)
    env.reset(seed=0)
    assert threading.active_count() == before + 3
    env.reset(seed=1)  # the previous episode's threads end
    assert threading.active_count() == before + 3
    env.close()
    assert threading.active_count() == before
    env.reset(seed=2)
    del env
    gc.collect()
    assert threading.active_count() == before
