"""TIRL/DHC local observations, built vectorised for a whole batch of agents.

Shared by both backends (like :mod:`tirl_phys.rules`): the grid env and the
physics executor build the policy's input with the same code.

Per agent: a 6x9x9 binary field centred on it (radius 4):
  0 other agents (centre zeroed), 1 obstacles, 2-5 heuristic up/down/left/right,
where heuristic channel d is 1 at a free cell iff its neighbour in direction d is
inside the map and strictly closer (BFS) to the agent's own goal.  Plus the
one-hot previous action (5) and the agent's [row, col] (2), kept by the env.

Border padding (outside the map):
- ``"wall"`` (project default): outside cells are obstacles (channel 1 = 1), as
  the physical border of a warehouse is a wall;
- ``"free"``: DHC's behaviour, 0 in every channel (the border looks like free space).

Speed: the static part of every agent's view (its 4 heuristic bits + the
obstacle bit) is packed into one uint8 per padded cell once per episode, so a
step gathers 81 bytes per agent for the static layers and 81 for the agents
layer, then unpacks bits.  No per-agent Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distance import UNREACHABLE, distance_tables
from .rules import NUM_ACTIONS

FOV = 9
RADIUS = FOV // 2
CHANNELS = 6
BORDERS = ("wall", "free")
_OBSTACLE_BIT = 4
# window offsets (dr, dc) for dr, dc in 0..8 -> flat offsets are computed per padded width
_DR, _DC = np.meshgrid(np.arange(FOV), np.arange(FOV), indexing="ij")


def heuristic_bits(obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """uint8[N, H, W]: bit d (0 up, 1 down, 2 left, 3 right) set where that neighbour is strictly closer to goal i."""
    obstacles = np.asarray(obstacles, dtype=bool)
    dist = distance_tables(obstacles, goals).astype(np.int64)  # [N, H, W]
    N, H, W = dist.shape
    big = np.int64(UNREACHABLE)
    pad = np.full((N, H + 2, W + 2), big, dtype=np.int64)
    pad[:, 1:-1, 1:-1] = dist
    nbrs = (pad[:, :-2, 1:-1], pad[:, 2:, 1:-1], pad[:, 1:-1, :-2], pad[:, 1:-1, 2:])  # up, down, left, right
    bits = np.zeros((N, H, W), dtype=np.uint8)
    reach = dist < big
    for d, nb in enumerate(nbrs):
        bits |= ((nb < dist) & reach).astype(np.uint8) << d
    bits[:, obstacles] = 0
    return bits


class BatchObserver:
    """Builds observations for B scenarios x N agents sharing one map shape.

    ``reset(obstacles [B,H,W], goals [B,N,2])`` packs the static layers;
    ``__call__(positions [B,N,2])`` returns bool[B, N, 6, 9, 9].
    """

    def __init__(self, border: str = "wall") -> None:
        if border not in BORDERS:
            raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
        self.border = border
        self._static: np.ndarray | None = None

    def reset(self, obstacles: np.ndarray, goals: np.ndarray, bits: list[np.ndarray] | None = None) -> None:
        obstacles = np.asarray(obstacles, dtype=bool)
        goals = np.asarray(goals, dtype=np.int64)
        B, H, W = obstacles.shape
        N = goals.shape[1]
        Hp, Wp = H + 2 * RADIUS, W + 2 * RADIUS
        outside = np.uint8(1 << _OBSTACLE_BIT) if self.border == "wall" else np.uint8(0)
        static = np.full((B, N, Hp, Wp), outside, dtype=np.uint8)
        for b in range(B):
            hb = heuristic_bits(obstacles[b], goals[b]) if bits is None else bits[b]
            static[b, :, RADIUS:-RADIUS, RADIUS:-RADIUS] = hb | (obstacles[b].astype(np.uint8) << _OBSTACLE_BIT)
        self._static = static.reshape(-1)
        self._shape = (B, N, H, W, Hp, Wp)
        self._win = (_DR * Wp + _DC).reshape(-1)  # [81]
        self._agent_layer = np.zeros(B * Hp * Wp, dtype=np.uint8)

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        if self._static is None:
            raise RuntimeError("BatchObserver.reset must be called first")
        B, N, H, W, Hp, Wp = self._shape
        positions = np.asarray(positions, dtype=np.int64)
        r, c = positions[..., 0], positions[..., 1]  # [B, N]
        # window top-left in padded coordinates is (r, c) because of the RADIUS offset
        corner = r * Wp + c  # [B, N]
        base_static = (np.arange(B * N, dtype=np.int64) * (Hp * Wp)).reshape(B, N)
        idx_s = (base_static + corner)[..., None] + self._win  # [B, N, 81]
        s = self._static[idx_s]  # uint8[B, N, 81]

        layer = self._agent_layer
        centre = (np.arange(B, dtype=np.int64) * (Hp * Wp))[:, None] + (r + RADIUS) * Wp + (c + RADIUS)  # [B, N]
        layer[centre] = 1
        idx_a = (np.arange(B, dtype=np.int64) * (Hp * Wp))[:, None, None] + corner[..., None] + self._win  # [B,N,81]
        a = layer[idx_a]  # uint8[B, N, 81]
        layer[centre] = 0  # leave the buffer clean for the next call

        out = np.empty((B, N, CHANNELS, FOV * FOV), dtype=np.uint8)
        out[:, :, 0] = a
        out[:, :, 0, (FOV * FOV) // 2] = 0  # the agent itself is not an "other agent"
        out[:, :, 1] = (s >> _OBSTACLE_BIT) & 1
        for d in range(4):
            out[:, :, 2 + d] = (s >> d) & 1
        return out.view(bool).reshape(B, N, CHANNELS, FOV, FOV)


def observe(obstacles: np.ndarray, positions: np.ndarray, goals: np.ndarray, border: str = "wall") -> np.ndarray:
    """Observation field of one scenario: bool[N, 6, 9, 9]."""
    ob = BatchObserver(border)
    ob.reset(np.asarray(obstacles, dtype=bool)[None], np.asarray(goals)[None])
    return ob(np.asarray(positions)[None])[0]


@dataclass(frozen=True)
class Observation:
    """Observations of agents, with any leading batch axes ``[...]``.

    field bool[..., 6, 9, 9]; prev_action bool[..., 5] (one-hot; stay before the first step);
    position int[..., 2] ([row, col]).  The policy takes the flat form ``[B, ...]``.
    """

    field: np.ndarray
    prev_action: np.ndarray
    position: np.ndarray

    def flat(self) -> Observation:
        """Merge all leading axes: [B*N, ...]."""
        return Observation(
            self.field.reshape((-1,) + self.field.shape[-3:]),
            self.prev_action.reshape(-1, NUM_ACTIONS),
            self.position.reshape(-1, 2),
        )

    def __len__(self) -> int:
        return self.field.shape[0]


def make_observation(observer: BatchObserver, positions: np.ndarray, prev_actions: np.ndarray) -> Observation:
    """Full observation of B x N agents: positions int[B, N, 2], prev_actions int[B, N]."""
    onehot = np.eye(NUM_ACTIONS, dtype=bool)[np.asarray(prev_actions, dtype=np.int64)]
    return Observation(observer(positions), onehot, np.asarray(positions, dtype=np.int64).copy())
