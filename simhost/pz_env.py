"""`SwarmParallelEnv`: a PettingZoo `ParallelEnv` over the simulator's world, sensors and HAL.

The world, the sensor model and every robot's `SimHal` are `simhost.sim.Simulation`'s own; every
robot runs the chosen learning controller's firmware (`firmware.CONTROLLERS[learner]`, any class
declaring RL_STATES and RL_ACTIONS and keeping a `firmware.learner.Learner` as `learner`: the
paper's lrsf-rl and hrsf-rl today, issue 14's learners when they land), with its own motion
primitives, back-off reflex and decision epochs. The one thing the environment takes over is the
choice: the Learner's QTable is replaced by `_AgentChoice`, whose `choose(s)` hands the decision to
the agent and whose `update()` records the reward the learner computed and learns nothing itself.

Agents are "robot_1" .. "robot_N" (robot k-1 of the simulation).

Steps are decision epochs (a semi-Markov game). A step of the environment runs ticks until the
first tick at which some robot's controller takes a decision by its own rule (lrsf-rl: a target
reached, a state change, the end of a back-off, `decision_ticks` passed; hrsf-rl: a state change
or `decision_ticks` passed); the robots deciding at that tick are that step's deciders,
`infos[agent]["decide"]` is True for them, and the action given for an agent in the next
`step()` is carried out only if it is a decider (the others keep doing what they chose last;
their actions are ignored, so a random or fixed action for them is fine).

Observation (a `MultiDiscrete`, one int64 vector; `OBS_FIELDS` names the positions), read
through the robot's HAL at the step's tick, exactly as its firmware reads it:

    0        state        the learner's state index at its last decision, 0..S-1 (S: none yet)
    1-3      floor        floor(): sensors A (centre), B (left), C (right), 0..1023
    4        obstacle     obstacle(): bit 0 left, bit 1 right contact, 0..3
    5        neighbors    how many robots are closer than 2 r_c, 0..N-1
    6..      dist_1..     neighbors(): their distances in mm, nearest first, N-1 slots (the
                          firmware's buffer), 0..2 r_c - 1; 2 r_c in an empty slot
    then     cluster_size cluster_size(), 1..N
             coverage     cluster_coverage(), 0..1024 (1024 = N pi r_c^2)
             x, y         pose(): mm, 0..arena width / height (origin top-left, y down)
             heading      pose(): mrad, 0..6282

Action: `Discrete(A)`, the learner's RL_ACTIONS (lrsf-rl: normal, go-Q1..Q4, speed-up, slow-down,
stop; hrsf-rl: keep, speed-up, stop).

Reward, at a decider's decision only (0.0 for the others): `reward="learner"` (default) is what
the firmware's Learner passes its update, Eq. 2 for the paper's learners (`firmware.reward`;
with the scenario's tracker / coverage_estimate settings); "eq2" is Eq. 2 from the tracker's
cluster_size() and cluster_coverage(); or a callable `(env, robot, learner_q10) -> int` (Q10).
The float reward is the Q10 value / 1024; `infos[agent]["reward_q10"]` is the integer. A
decider's infos also say what its learner's update saw: `taken`, the action its previous decision
carried out (-1: none yet; a controller may override the one it was given: hrsf-pace explores as
a cluster), and `gamma_256`, the discount of that update (hrsf-pace sets it per epoch length).

Episodes: `reset(seed=s)` places the robots and seeds every rand() stream from s, as a trial of
the scenario with seed s; `reset()` without a seed runs the next seed (the previous + 1, as
`lcn train`'s episodes). Truncation for every agent when the scenario's `ticks` have run;
termination for a robot whose firmware faulted (the simulator's fault rule). Deterministic: the
same seed and actions give the same trajectory, bit for bit that of `Simulation.run` with the
same decisions (the tests compare trace_sha256).

How a decision is handed out: each robot's `step()` runs in a thread of its own, strictly one
thread at a time (a semaphore hand-off, no concurrency), so a robot can stop inside its firmware
at `choose(s)` while the others finish their tick; the deciders are resumed in robot order. Per
robot, everything happens in the firmware's order; across robots, the only reordering is that a
decider's code after its decision runs after the later robots' code of that tick, which nothing
observes (commands and rand() streams are per robot, and the paper's learners send their radio
messages before deciding). What an agent shares with the robot: `hal(agent)` is the robot's
SimHal, whose rand() a tabular agent must draw its exploration from to be the firmware learner
(`simhost.pz_tabular`); `params` are the firmware's parameters of the episode.

Needs the [rl] extra (pettingzoo, gymnasium), imported here only. Must not import tools.
"""

from __future__ import annotations

import threading
import weakref
from array import array
from typing import Any, Callable

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv  # type: ignore[import-untyped]

from firmware import CONTROLLERS
from firmware.qtable import QTable
from firmware.reward import reward_q10
from hal.contract import COVERAGE_ONE, FLOOR_MAX, HEADING_MRAD
from hal.errors import InitError
from simhost.scenario import Scenario
from simhost.sim import FAULT_STATE, Simulation

#: The controllers an agent can drive: those whose class declares a Q-table's rows and columns.
LEARNERS = tuple(sorted(name for name, cls in CONTROLLERS.items() if hasattr(cls, "RL_ACTIONS")))

RewardHook = Callable[["SwarmParallelEnv", int, int], int]


def _eq2(env: "SwarmParallelEnv", k: int, learner_q10: int) -> int:
    """Eq. 2 from the tracker's exact cluster size and coverage, whatever the learner computed."""
    hal = env.hal(env.possible_agents[k])
    return int(reward_q10(hal.cluster_size(), hal.cluster_coverage(), env.params.tr))


#: Named rewards (Q10 integers); a callable of the same signature may be passed instead.
REWARDS: dict[str, RewardHook] = {
    "learner": lambda env, k, learner_q10: learner_q10,
    "eq2": _eq2,
}

_IDLE, _DONE, _DECIDE, _FAULT = 0, 1, 2, 3


class _Stop(BaseException):
    """Unwinds a robot's thread out of its firmware when the environment closes."""


class _Robot:
    """One robot's step() in a thread of its own, run by hand-off: `go` lets it run, `back` says
    it finished its step, faulted, or stopped at a decision (`status`)."""

    def __init__(self, index: int, step: Callable[[], None]) -> None:
        self.index = index
        self.step = step
        self.go = threading.Semaphore(0)
        self.back = threading.Semaphore(0)
        self.status = _IDLE
        self.stop = False
        self.action = 0
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._loop, name=f"lcn-pz-robot-{index + 1}", daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while True:
            self.go.acquire()
            if self.stop:
                return
            try:
                self.step()
                self.status = _DONE
            except _Stop:
                return
            except Exception as exc:  # a firmware bug: the simulator's fault rule stops this robot
                self.error = exc
                self.status = _FAULT
            self.back.release()

    def run(self) -> int:
        """Let the robot run until it finishes its step or stops at a decision."""
        self.go.release()
        self.back.acquire()
        return self.status

    def decide(self) -> int:
        """Called in the robot's thread at choose(s): hand over, wait for the agent's action."""
        self.status = _DECIDE
        self.back.release()
        self.go.acquire()
        if self.stop:
            raise _Stop
        return self.action

    def close(self) -> None:
        self.stop = True
        self.go.release()
        self.thread.join(timeout=5)


class _AgentChoice(QTable):
    """The Learner's QTable in the environment: chooses what the agent says, learns nothing.

    learn = 0, so the Learner never saves a table; `update` keeps the reward the Learner computed
    (its own Eq. 2 or whatever a newer learner pays) for the environment to return, the action
    the previous decision carried out (a controller may override the agent's, hrsf-pace's
    cluster-wide exploration does) and the discount the update would use (hrsf-pace sets it per
    epoch length before each update)."""

    def __init__(self, q: QTable, robot: _Robot) -> None:
        super().__init__(q.hal, q.states, q.actions, q.alpha, q.gamma, q.eps16, 0, 1)
        self.robot = robot
        self.reward = 0
        self.taken = -1
        self.gamma_used = q.gamma

    def update(self, s, a, r, s2):
        self.reward = r
        self.taken = a
        self.gamma_used = self.gamma

    def choose(self, s):
        return self.robot.decide()


def _close_robots(robots: list[_Robot]) -> None:
    """End the robots' threads (close(), reset(), or the environment collected without close())."""
    for robot in robots:
        robot.close()
    robots.clear()


class SwarmParallelEnv(ParallelEnv):
    """The simulator as a PettingZoo parallel environment (module docstring: observations,
    actions, rewards, steps).

    :param learner: a name in LEARNERS: the controller whose action set and decision rule the
        agents use.
    :param scenario: the world (default: the paper's set-up, `Scenario()`); its controller is
        replaced by `learner`.
    :param reward: a name in REWARDS or a callable `(env, robot, learner_q10) -> int`.
    :param overrides: scenario fields to change (ticks=500, robots=4, seed=3, ...).
    """

    metadata = {"name": "lcn_swarm_v0", "render_modes": []}
    render_mode = None

    def __init__(self, learner: str = "hrsf-rl", scenario: Scenario | None = None,
                 reward: str | RewardHook = "learner", **overrides: Any) -> None:
        if learner not in LEARNERS:
            raise InitError(f"learner {learner!r}: not a learning controller; choose one of {', '.join(LEARNERS)}")
        if isinstance(reward, str):
            if reward not in REWARDS:
                raise InitError(f"reward {reward!r}: not one of {', '.join(REWARDS)} (or pass a callable)")
            self._reward: RewardHook = REWARDS[reward]
        else:
            self._reward = reward
        self.scenario = (scenario or Scenario()).with_overrides(controller=learner, **overrides)
        cls: Any = CONTROLLERS[learner]
        self.learner = learner
        self.rl_states: tuple[str, ...] = tuple(cls.RL_STATES)
        self.rl_actions: tuple[str, ...] = tuple(cls.RL_ACTIONS)
        sc = self.scenario
        n = sc.robots
        self.possible_agents = [f"robot_{k + 1}" for k in range(n)]
        self.agents: list[str] = []
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        slots = max(1, n - 1)
        far = 2 * sc.coverage_radius_mm
        self.OBS_FIELDS = (("state", "floor_a", "floor_b", "floor_c", "obstacle", "neighbors")
                           + tuple(f"dist_{m + 1}" for m in range(slots))
                           + ("cluster_size", "coverage", "x", "y", "heading"))
        nvec = ([len(self.rl_states) + 1] + [FLOOR_MAX + 1] * 3 + [4, n] + [far + 1] * slots
                + [n + 1, COVERAGE_ONE + 1, sc.arena_width_mm + 1, sc.arena_height_mm + 1, HEADING_MRAD])
        self._obs_space = spaces.MultiDiscrete(np.array(nvec, dtype=np.int64))
        self._act_space = spaces.Discrete(len(self.rl_actions))
        self._far = far
        self._next_seed = sc.seed
        self.sim: Simulation | None = None
        self._robots: list[_Robot] = []  # changed in place: the finalizer holds it, not the env
        weakref.finalize(self, _close_robots, self._robots)
        self._choices: list[_AgentChoice] = []
        self._deciders: list[int] = []
        self._buf = np.zeros(0, dtype=np.int64)

    # -- spaces ------------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.MultiDiscrete:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    # -- what an agent shares with its robot ---------------------------------------------

    def hal(self, agent: str):
        """The robot's SimHal (its rand() stream is the one the firmware learner explores with)."""
        if self.sim is None:
            raise InitError("hal(): call reset() first")
        return self.sim.hals[self._index[agent]]

    def explore16(self, agent: str) -> int:
        """The epsilon (of 65536) the robot's learner explores with on its own rand() draws: the
        scenario's, or 0 where the controller explores by a rule of its own (hrsf-pace)."""
        if self.sim is None:
            raise InitError("explore16(): call reset() first")
        return int(self._choices[self._index[agent]].eps16)

    @property
    def params(self):
        """The firmware parameters of this episode (alpha_256, gamma_256, eps16, tr, ...)."""
        if self.sim is None:
            raise InitError("params: call reset() first")
        return self.sim.params

    def trace_sha256(self) -> str:
        """SHA-256 of every robot's x, y at every tick so far: `RunResult.trace_sha256` of the same run."""
        if self.sim is None:
            raise InitError("trace_sha256(): call reset() first")
        return self.sim._hash.hexdigest()

    @property
    def tick(self) -> int:
        return 0 if self.sim is None else self.sim.tick

    # -- the episode -------------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict | None = None):
        self.close()
        if seed is not None:
            self._next_seed = int(seed)
        sc = self.scenario.with_overrides(seed=self._next_seed)
        self._next_seed += 1
        self.sim = sim = Simulation(sc)
        self._choices = []
        for k, ctrl in enumerate(sim.controllers):
            robot = _Robot(k, ctrl.step)
            choice = _AgentChoice(ctrl.learner.q, robot)
            ctrl.learner.q = choice
            self._robots.append(robot)
            self._choices.append(choice)
        self.agents = list(self.possible_agents)
        self._buf = np.zeros((sc.robots, len(self.OBS_FIELDS)), dtype=np.int64)
        self._advance()
        obs = self._observe()
        return obs, self._infos()

    def step(self, actions: dict[str, Any]):
        sim = self.sim
        if sim is None or not self.agents:
            raise InitError("step(): the episode is over or not started; call reset()")
        for k in self._deciders:
            agent = self.possible_agents[k]
            if agent not in actions:
                raise InitError(f"step(): {agent} decides at tick {sim.tick} and was given no action")
            a = int(actions[agent])
            if not 0 <= a < len(self.rl_actions):
                raise InitError(f"step(): {agent}'s action {a} is not in 0..{len(self.rl_actions) - 1} ({self.learner})")
            robot = self._robots[k]
            robot.action = a
            self._finish(robot, robot.run())
        sim.act()
        self._advance()
        rewards = dict.fromkeys(self.agents, 0.0)
        q10 = {}
        for k in self._deciders:
            r = int(self._reward(self, k, self._choices[k].reward))
            q10[k] = r
            rewards[self.possible_agents[k]] = r / COVERAGE_ONE
        obs = self._observe()
        infos = self._infos(q10)
        over = sim.tick >= sim.scenario.ticks
        faulted = {self.possible_agents[k] for k in range(sim.scenario.robots) if sim.state[k] == FAULT_STATE}
        terminations = {a: a in faulted for a in self.agents}
        truncations = {a: over and a not in faulted for a in self.agents}
        if over:
            self.agents = []
        else:
            self.agents = [a for a in self.agents if a not in faulted]
        return obs, rewards, terminations, truncations, infos

    def close(self) -> None:
        _close_robots(self._robots)
        self._deciders = []

    # -- inside ------------------------------------------------------------------------

    def _advance(self) -> None:
        """Run ticks (sense, every live robot's step, act) until one has robots stopped at a
        decision, or the scenario's ticks are done."""
        sim = self.sim
        assert sim is not None
        total = sim.scenario.ticks
        while sim.tick < total:
            sim.sense()
            deciders = []
            for k in list(sim._active):
                status = self._robots[k].run()
                if status == _DECIDE:
                    deciders.append(k)
                else:
                    self._finish(self._robots[k], status)
            self._deciders = deciders
            if deciders:
                return
            sim.act()
        self._deciders = []

    def _finish(self, robot: _Robot, status: int) -> None:
        if status == _FAULT:
            sim = self.sim
            assert sim is not None and robot.error is not None
            sim._fault(robot.index, robot.error)
            sim._active = [k for k in sim._active if k != robot.index]

    def _observe(self) -> dict[str, np.ndarray]:
        sim = self.sim
        assert sim is not None
        buf = self._buf
        s_none = len(self.rl_states)
        slots = len(self.OBS_FIELDS) - 11
        # The firmware's own buffer types: floor and distances array('H'), the pose array('h').
        floor = array("H", bytes(6))
        pose = array("h", bytes(6))
        dist = array("H", bytes(2 * slots))
        out = {}
        for agent in self.agents:
            k = self._index[agent]
            hal = sim.hals[k]
            row = buf[k]
            s = sim.controllers[k].learner.s
            row[0] = s if s >= 0 else s_none
            hal.floor(floor)
            row[1:4] = floor
            row[4] = hal.obstacle()
            n = hal.neighbors(dist)
            row[5] = n
            row[6:6 + slots] = self._far
            row[6:6 + n] = dist[:n]
            p = 6 + slots
            row[p] = hal.cluster_size()
            row[p + 1] = hal.cluster_coverage()
            hal.pose(pose)
            row[p + 2:p + 5] = pose
            out[agent] = row.copy()
        return out

    def _infos(self, q10: dict[int, int] | None = None) -> dict[str, dict]:
        tick = self.tick
        deciding = set(self._deciders)
        q10 = q10 or {}
        out = {}
        for a in self.agents:
            k = self._index[a]
            info: dict = {"decide": k in deciding, "tick": tick, "reward_q10": q10.get(k, 0)}
            if k in q10:  # a decider: what its learner's update saw (TabularQ replays it)
                c = self._choices[k]
                info["taken"], info["gamma_256"] = int(c.taken), int(c.gamma_used)
            out[a] = info
        return out
