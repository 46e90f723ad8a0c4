"""Gymnasium view of one lifelong problem, registered as ``tirl_phys/Lifelong-v0``.

Pass ``problem=`` (a :class:`LifelongProblem` or a PROBLEM string: LoRR JSON or generator spec); without it a
POGEMA-recipe problem is drawn from the reset seed (``side``, ``num_agents``).  Observations are the grid env's
(field, previous action, position) plus each robot's current goal; the action is the joint action; the reward is
the number of errands finished in the step; an episode is truncated after ``max_steps`` (lifelong problems
never terminate).  ``info`` carries the tasks finished, bounces and held robots of the step.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..observation import CHANNELS, FOV, make_observation
from ..rules import NUM_ACTIONS
from .env import BatchLifelongEnv, LifelongObserver
from .generators import load_problem, pogema_problem
from .tasks import LifelongProblem


class LifelongEnv(gym.Env):
    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self,
        problem: LifelongProblem | str | None = None,
        side: int = 12,
        num_agents: int = 8,
        max_steps: int = 256,
        border: str = "wall",
        render_mode: str | None = None,
    ) -> None:
        self._fixed = load_problem(problem) if isinstance(problem, str) else problem
        self._side = side
        n = self._fixed.team_size if self._fixed is not None else num_agents
        shape = self._fixed.shape if self._fixed is not None else (side, side)
        self.num_agents = n
        self.max_steps = int(max_steps)
        self.border = border
        self.render_mode = render_mode
        self.action_space = spaces.MultiDiscrete([NUM_ACTIONS] * n)
        hi = max(shape) - 1
        self.observation_space = spaces.Dict(
            {
                "field": spaces.MultiBinary([n, CHANNELS, FOV, FOV]),
                "prev_action": spaces.MultiBinary([n, NUM_ACTIONS]),
                "position": spaces.Box(0, hi, shape=(n, 2), dtype=np.int64),
                "goal": spaces.Box(0, hi, shape=(n, 2), dtype=np.int64),
            }
        )
        self._env: BatchLifelongEnv | None = None

    def _obs(self) -> dict:
        env = self._env
        if env.t > 0:
            ch = np.flatnonzero(env.goal_changed[0])
            self._observer.retarget(env.obstacles[0], 0, ch, env.goals[0, ch])
        o = make_observation(self._observer, env.positions, env.prev_actions)
        return {
            "field": o.field[0].astype(np.int8),
            "prev_action": o.prev_action[0].astype(np.int8),
            "position": env.positions[0].astype(np.int64),
            "goal": env.goals[0].astype(np.int64),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        prob = self._fixed
        if prob is None:
            prob = pogema_problem(self._side, self.num_agents, int(self.np_random.integers(2**31)))
        self.problem = prob
        self._env = BatchLifelongEnv([prob])
        self._observer = LifelongObserver(self.border)
        self._observer.reset(self._env.obstacles, self._env.goals)
        return self._obs(), {"problem": prob.name}

    def step(self, action):
        assert self._env is not None, "call reset() first"
        env = self._env
        bounced = env.step(np.asarray(action, dtype=np.int64)[None])
        reward = float(env.errands_per_step[-1][0])
        info = {
            "tasks_finished": int(env.tasks_per_step[-1][0]),
            "bounced": bounced[0],
            "held": env.held[0].copy(),
        }
        return self._obs(), reward, False, env.t >= self.max_steps, info

    def render(self):
        if self._env is None:
            return ""
        grid = np.where(self.problem.obstacles, "#", ".").astype("<U1")
        for r, c in self._env.goals[0]:
            grid[r, c] = "*"
        for i, (r, c) in enumerate(self._env.positions[0]):
            grid[r, c] = str(i % 10)
        return "\n".join("".join(row) for row in grid)
