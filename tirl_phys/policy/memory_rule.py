"""An own-memory decoding rule (issue 18 point 5): no step back into a cell visited in the last K steps.

Each robot remembers its own last ``k`` cells (its own odometry: no message, so the rule stays
communication-free).  A move (up/down/left/right) into one of them is ruled out while another move
is free: a neighbour cell inside the map, without an obstacle or a robot in view, and not itself
remembered.  'Stay' is never ruled out.  The remaining actions are chosen by the policy's own
selection (softmax over the remaining Q-values, or argmax) with the same draws as without the rule
(one uniform per robot per step), so the rule changes nothing where it rules nothing out.

The memory is state beyond positions and previous actions, so the wrapper, like the collision
shield, decides from the joint state (``needs_state``; evaluators pass the rows of the cases): it
reads only each robot's own position (``positions``) and its own view and map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..observation import RADIUS, Observation
from ..rules import MOVES, NUM_ACTIONS
from .action_selection import select_actions
from .base import JointStateWrapper


@dataclass
class MemoryState:
    """The last ``k`` cells of every robot of a batch of episodes: int[B, N, k, 2], most recent first (-1: none)."""

    history: np.ndarray


def ruled_out(
    positions: np.ndarray,
    history: np.ndarray,
    robots_near: np.ndarray,
    obstacles: np.ndarray,
    case: np.ndarray | None = None,
) -> np.ndarray:
    """bool[R, 5]: the actions the rule removes (never 'stay').

    positions int[R, 2], history int[R, k, 2] (-1 rows unused), robots_near bool[R, 4] (a robot in the
    up/down/left/right neighbour cell, from the robot's own view), obstacles bool[H, W], or bool[A, H, W]
    with ``case`` int[R] naming each robot's map.
    """
    R = len(positions)
    target = positions[:, None, :] + MOVES[None, 1:, :]  # [R, 4, 2]
    H, W = obstacles.shape[-2:]
    inside = (target[..., 0] >= 0) & (target[..., 0] < H) & (target[..., 1] >= 0) & (target[..., 1] < W)
    r, c = np.clip(target[..., 0], 0, H - 1), np.clip(target[..., 1], 0, W - 1)  # [R, 4]
    wall = obstacles[r, c] if obstacles.ndim == 2 else obstacles[np.asarray(case)[:, None], r, c]
    recent = (target[:, :, None, :] == history[:, None, :, :]).all(-1).any(-1)  # [R, 4]
    free = inside & ~wall & ~robots_near & ~recent  # [R, 4]
    out = np.zeros((R, NUM_ACTIONS), dtype=bool)
    out[:, 1:] = recent & free.any(axis=1, keepdims=True)
    return out


class OwnMemoryRule(JointStateWrapper):
    """A PolicyLike wrapper: the base policy's selection, minus moves back into the robot's last ``k`` cells."""

    act_refusal = "the own-memory rule keeps each robot's cells between steps: call decide(...), not act(...)"

    def __init__(self, policy, k: int) -> None:
        super().__init__(policy, "the own-memory rule")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise InputError(f"the own-memory rule needs K >= 1 steps, got {k!r}")
        self.k = k
        self.suffix = f"+memory{k}"

    def new_state(self, batch: int, agents: int) -> MemoryState:
        return MemoryState(np.full((batch, agents, self.k, 2), -1, dtype=np.int64))

    def decide(
        self,
        obs: Observation,
        rng: np.random.Generator | None,
        positions: np.ndarray,
        goals: np.ndarray,
        obstacles: np.ndarray,
        state: MemoryState,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actions int[A*N] for the cases ``rows`` of the state (all when None); remembers this step's cells."""
        positions = np.asarray(positions, dtype=np.int64)
        A, N = positions.shape[:2]
        rows = np.arange(A) if rows is None else np.asarray(rows, dtype=np.int64)
        pos = positions.reshape(A * N, 2)
        hist = state.history[rows].reshape(A * N, self.k, 2)
        field = np.asarray(obs.field)  # [A*N, C, 9, 9]; channel 0: other robots in view
        c = RADIUS
        near = np.stack(
            [field[:, 0, c - 1, c], field[:, 0, c + 1, c], field[:, 0, c, c - 1], field[:, 0, c, c + 1]], axis=1
        ).astype(bool)  # [A*N, 4] up, down, left, right
        obstacles = np.asarray(obstacles, dtype=bool)
        case = np.repeat(np.arange(A), N)  # [A*N] each robot's map
        q = np.asarray(self.policy.q_values(obs), dtype=np.float64).reshape(A * N, NUM_ACTIONS)
        q = np.where(ruled_out(pos, hist, near, obstacles, case), -np.inf, q)
        own_rng = getattr(self.policy, "_rng", None)
        actions = select_actions(q, self.selection, rng if rng is not None else own_rng)
        state.history[rows] = np.concatenate([pos[:, None], hist[:, :-1]], axis=1).reshape(A, N, self.k, 2)
        return actions

    def __repr__(self) -> str:
        return f"OwnMemoryRule({self.policy!r}, k={self.k})"
