"""PettingZoo parallel view of the grid world: one agent per robot, each with its own local observation.

Optional: needs ``pettingzoo`` (in the ``dev`` extra).  Agents are ``"robot_0" ... "robot_{N-1}"``;
each observes a dict ``{"field": int8[6, 9, 9], "prev_action": int8[5], "position": int64[2]}``.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..observation import CHANNELS, FOV
from ..rules import NUM_ACTIONS
from ..scenario import Scenario
from .env import BatchGridEnv, default_max_steps


class GridParallelEnv(ParallelEnv):
    metadata = {"name": "tirl_phys_grid_v0", "render_modes": []}

    def __init__(self, scenario: Scenario, max_steps: int | None = None, border: str = "wall") -> None:
        self.scenario = scenario
        self.max_steps = default_max_steps(scenario.shape) if max_steps is None else max_steps
        self.border = border
        self.possible_agents = [f"robot_{i}" for i in range(scenario.num_agents)]
        self.agents: list[str] = []
        self._env: BatchGridEnv | None = None

    @functools.cache  # noqa: B019  (PettingZoo's documented idiom; one space per agent)
    def observation_space(self, agent):
        side = max(self.scenario.shape)
        return spaces.Dict(
            {
                "field": spaces.MultiBinary([CHANNELS, FOV, FOV]),
                "prev_action": spaces.MultiBinary(NUM_ACTIONS),
                "position": spaces.Box(0, side - 1, shape=(2,), dtype=np.int64),
            }
        )

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        return spaces.Discrete(NUM_ACTIONS)

    def _obs(self, o):
        return {
            a: {
                "field": o.field[0, i].astype(np.int8),
                "prev_action": o.prev_action[0, i].astype(np.int8),
                "position": o.position[0, i].astype(np.int64),
            }
            for i, a in enumerate(self.possible_agents)
        }

    def reset(self, seed=None, options=None):
        self._env = BatchGridEnv([self.scenario], self.max_steps, self.border)
        self.agents = list(self.possible_agents)
        return self._obs(self._env.observe()), {a: {} for a in self.agents}

    def step(self, actions):
        acts = np.array([actions.get(a, 0) for a in self.possible_agents], dtype=np.int64)[None]
        o, r, done, _ = self._env.step(acts)
        trunc = bool(self._env.truncated[0])
        obs = self._obs(o)
        rewards = {a: float(r[0, i]) for i, a in enumerate(self.possible_agents)}
        terms = {a: bool(done[0]) for a in self.agents}
        truncs = {a: trunc for a in self.agents}
        infos = {a: {} for a in self.agents}
        if done[0] or trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos
