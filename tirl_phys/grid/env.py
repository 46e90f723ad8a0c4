"""Batched numpy grid environment: B scenarios of N agents stepped together.

All scenarios of a batch share the map shape and the team size (one DHC
setting, or one curriculum stage).  Finished (or truncated) scenarios are
frozen: their agents stay put and get reward 0 until the next reset.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..observation import BatchObserver, Observation, heuristic_bits, make_observation
from ..rules import STAY, default_max_steps, step_batch
from ..scenario import Scenario


class BatchGridEnv:
    """Steps B scenarios with the shared rules; observations vectorised."""

    def __init__(self, scenarios: Sequence[Scenario], max_steps: int | None = None, border: str = "wall") -> None:
        if not scenarios:
            raise ValueError("BatchGridEnv needs at least one scenario")
        shape, n = scenarios[0].shape, scenarios[0].num_agents
        for k, sc in enumerate(scenarios):
            if sc.shape != shape or sc.num_agents != n:
                raise ValueError(
                    f"scenario {k} ({sc.name}) is {sc.shape[0]}x{sc.shape[1]} with {sc.num_agents} agents; "
                    f"the batch is {shape[0]}x{shape[1]} with {n}"
                )
        self.scenarios = list(scenarios)
        self.batch_size = len(scenarios)
        self.num_agents = n
        self.shape = shape
        self.max_steps = default_max_steps(shape) if max_steps is None else int(max_steps)
        self.border = border
        self.obstacles = np.stack([sc.obstacles for sc in scenarios])  # bool[B, H, W]
        self.goals = np.stack([sc.goals for sc in scenarios]).astype(np.int64)  # [B, N, 2]
        self.observer = BatchObserver(border)
        self.observer.reset(self.obstacles, self.goals)
        self.reset()

    def reset(self) -> Observation:
        B, N = self.batch_size, self.num_agents
        self.positions = np.stack([sc.starts for sc in self.scenarios]).astype(np.int64)
        self.prev_positions = self.positions.copy()  # the frame before (tirl_m's motion channels): no move at t=0
        self.prev_actions = np.zeros((B, N), dtype=np.int64)
        self.steps = np.zeros(B, dtype=np.int64)
        self.done = np.all(self.positions == self.goals, axis=(1, 2))  # already solved at t=0
        self.truncated = np.zeros(B, dtype=bool)
        return self.observe()

    @property
    def active(self) -> np.ndarray:
        """bool[B]: scenarios still running."""
        return ~(self.done | self.truncated)

    def stop(self, mask: np.ndarray) -> None:
        """Freeze the scenarios in ``mask`` (bool[B]) as truncated, e.g. a deterministic policy caught in a loop."""
        self.truncated = self.truncated | (np.asarray(mask, dtype=bool) & ~self.done)

    def observe(self) -> Observation:
        """Observation of every agent: field [B, N, 6, 9, 9], prev_action [B, N, 5], position [B, N, 2]."""
        return make_observation(self.observer, self.positions, self.prev_actions, self.prev_positions)

    def step(self, actions: np.ndarray) -> tuple[Observation, np.ndarray, np.ndarray, np.ndarray]:
        """actions int[B, N] -> (obs, rewards float32[B, N], done bool[B], bounced bool[B, N]).

        Frozen scenarios ignore their actions (agents stay, reward 0).
        """
        actions = np.asarray(actions, dtype=np.int64).reshape(self.batch_size, self.num_agents)
        act = self.active
        actions = np.where(act[:, None], actions, STAY)
        res = step_batch(self.obstacles, self.positions, self.goals, actions)
        rewards = np.where(act[:, None], res.rewards, 0.0).astype(np.float32)
        self.prev_positions = self.positions
        self.positions = res.positions
        self.prev_actions = actions
        self.steps = self.steps + act
        self.done = self.done | (res.done & act)
        self.truncated = self.truncated | (act & ~self.done & (self.steps >= self.max_steps))
        return self.observe(), rewards, self.done.copy(), res.bounced & act[:, None]


def heuristic_tables(scenario: Scenario) -> np.ndarray:
    """uint8[N, H, W] heuristic bits of one scenario (see observe.heuristic_bits)."""
    return heuristic_bits(scenario.obstacles, scenario.goals)
