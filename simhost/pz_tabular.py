"""`TabularQ`: the firmware's tabular Q-learning as an agent of `simhost.pz_env.SwarmParallelEnv`.

The agent's update and choice are the firmware's own (`firmware.qtable.QTable.update` and
`.choose`, integers, Q10), so that training through the environment and through `lcn train`
(`simhost.training.train`) give the same table byte for byte for the same seeds and settings
(tests/test_pz_env.py). What it shares with the environment, and why equality needs it:

- exploration draws from each robot's own rand() stream (`env.hal(agent)`): on a robot the
  learner's epsilon-greedy choice and the motion primitives (a random spot in a quadrant) draw
  from one stream, in an order the firmware fixes; any other random source gives another
  trajectory after the first exploration;
- alpha, gamma and epsilon are the episode's firmware parameters (`env.params`: the scenario's
  learning_rate, discount, epsilon, frozen, greedy), epsilon as the robot's learner explores
  (`env.explore16`: 0 for hrsf-pace, which explores as a cluster by its own rule); each update
  takes the action the previous decision carried out and the discount the firmware's update used
  (`infos[agent]["taken"]`, `["gamma_256"]`: hrsf-pace overrides an exploring cluster's action
  and discounts per epoch length);
- the reward is the one the firmware learner computed (`infos[agent]["reward_q10"]` with the
  environment's reward="learner"), and the state the observation's first entry;
- one table shared by every robot (the default, `lcn train`'s shared mode; the robots update it
  in robot order, as the firmware's do within a tick), or one per robot (shared=False).

Each episode starts with no previous decision (a robot boots with s = a = -1); the table carries
over from episode to episode. Needs the [rl] extra through simhost.pz_env. Must not import tools.
"""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np

from firmware.qtable import QTable
from simhost.pz_env import SwarmParallelEnv
from simhost.qtfile import QTableFile


class TabularQ:
    """Q-learning over `env`'s decision epochs with the firmware's QTable (module docstring)."""

    def __init__(self, env: SwarmParallelEnv, shared: bool = True) -> None:
        self.env = env
        self.shared = shared
        self.states = len(env.rl_states)
        self.actions = len(env.rl_actions)
        n = len(env.possible_agents)
        # The values: one array for every robot (shared) or one each, carried across episodes.
        self.values = [array("h", bytes(2 * self.states * self.actions)) for _ in range(1 if shared else n)]
        self._sim: Any = None
        self._q: dict[str, QTable] = {}
        self._prev: dict[str, tuple[int, int]] = {}

    def _bind(self) -> None:
        """A new episode: this episode's robots' rand() streams and parameters, no previous decision."""
        env = self.env
        p = env.params
        self._q = {}
        for k, agent in enumerate(env.possible_agents):
            q = QTable(env.hal(agent), self.states, self.actions, p.alpha_256, p.gamma_256, env.explore16(agent),
                       p.learn, p.greedy)
            q.values = self.values[0 if self.shared else k]
            self._q[agent] = q
        self._prev = {}
        self._sim = env.sim

    def act(self, observations: dict[str, np.ndarray], infos: dict[str, dict]) -> dict[str, int]:
        """The deciders' actions (update, then choose, robot by robot); 0 for the others (ignored)."""
        if self.env.sim is not self._sim:
            self._bind()
        actions: dict[str, int] = {}
        for agent in self.env.possible_agents:  # robot order: the firmware's order within a tick
            if agent not in observations:
                continue
            info = infos[agent]
            if not info["decide"]:
                actions[agent] = 0
                continue
            q = self._q[agent]
            s = int(observations[agent][0])
            prev = self._prev.get(agent)
            if prev is not None:
                # The action carried out and the discount, as the firmware's update used them.
                taken = int(info.get("taken", -1))
                q.gamma = int(info.get("gamma_256", q.gamma))
                q.update(prev[0], taken if taken >= 0 else prev[1], int(info["reward_q10"]), s)
            a = int(q.choose(s))
            self._prev[agent] = (s, a)
            actions[agent] = a
        return actions

    def table(self, agent: int = 0) -> QTableFile:
        """The shared table (or robot `agent`'s, 0-based, when not shared) as a `.qt` table."""
        return QTableFile(self.env.learner, self.states, self.actions, tuple(self.values[0 if self.shared else agent]))


def run_episode(env: SwarmParallelEnv, agent: TabularQ, seed: int | None = None) -> float:
    """One episode of `agent` in `env`; returns the summed reward of every decision."""
    obs, infos = env.reset(seed=seed)
    total = 0.0
    while env.agents:
        obs, rewards, _, _, infos = env.step(agent.act(obs, infos))
        total += sum(rewards.values())
    return total
