"""TIRL/DHC local observations, built vectorised for a whole batch of agents.

Shared by both backends (like :mod:`tirl_phys.rules`): the grid env and the
physics executor build the policy's input with the same code.

Per agent: a 6x9x9 binary field centred on it (radius 4):
  0 other agents (centre zeroed), 1 obstacles, 2-5 heuristic up/down/left/right,
where heuristic channel d is 1 at a free cell iff its neighbour in direction d is
inside the map and strictly closer (BFS) to the agent's own goal.  Plus the
one-hot previous action (5) and the agent's [row, col] (2), kept by the env.

Right of way (``rank``, bool[..., 9, 9], the 7th input channel of the ``tirl_p`` network): the cells
of the view that hold a robot with a *lower index* than the observer.  The step rules give right of
way by index (the lowest index wins a vertex conflict), and robots carry visible IDs, so this is
local perception, not communication.  Indices carry no other information: agents are placed one
after another at uniformly random cells (:func:`tirl_phys.generate.place_agents`), so an index is a
random permutation of the team in every episode.

Border padding (outside the map):
- ``"wall"`` (project default): outside cells are obstacles (channel 1 = 1), as
  the physical border of a warehouse is a wall;
- ``"free"``: DHC's behaviour, 0 in every channel (the border looks like free space).

Speed: the static part of every agent's view (obstacles and its 4 heuristic
channels) is laid out once per episode so that a step copies whole window rows;
no per-agent Python loop (see :class:`BatchObserver`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distance import UNREACHABLE, distance_tables
from .rules import NUM_ACTIONS

FOV = 9
RADIUS = FOV // 2
CHANNELS = 6
RANK_CHANNEL = "outranking_agents"  # name of the right-of-way channel (tirl_p's 7th)
BORDERS = ("wall", "free")
_STATIC = 5  # static channels per cell: obstacle + 4 heuristic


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

    Layout (why it is fast): the static layers are stored cell-major,
    ``uint8[B, N, Hp, Wp, 5]`` (obstacle + 4 heuristic channels), so one window
    row of one agent (9 cells x 5 channels) is 45 contiguous bytes.  A strided
    view turns "the 45 bytes starting at cell k" into row k of a 2-D array, and a
    step gathers 9 such rows per agent instead of 405 single bytes.
    """

    def __init__(self, border: str = "wall") -> None:
        if border not in BORDERS:
            raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
        self.border = border
        self._static: np.ndarray | None = None

    def reset(self, obstacles: np.ndarray, goals: np.ndarray) -> None:
        obstacles = np.asarray(obstacles, dtype=bool)
        goals = np.asarray(goals, dtype=np.int64)
        B, H, W = obstacles.shape
        N = goals.shape[1]
        Hp, Wp = H + 2 * RADIUS, W + 2 * RADIUS
        static = np.zeros((B, N, Hp, Wp, _STATIC), dtype=np.uint8)
        if self.border == "wall":
            static[..., 0] = 1  # outside the map is an obstacle; the interior is overwritten below
        for b in range(B):
            hb = heuristic_bits(obstacles[b], goals[b])  # uint8[N, H, W]
            inner = static[b, :, RADIUS:-RADIUS, RADIUS:-RADIUS]  # [N, H, W, 5]
            inner[..., 0] = obstacles[b]
            for d in range(4):
                inner[..., 1 + d] = (hb >> d) & 1
        flat = static.reshape(-1)
        cells = B * N * Hp * Wp
        # rows[k] = the 9 cells x 5 channels starting at cell k (a view, no copy)
        self._rows = np.lib.stride_tricks.as_strided(
            flat, shape=(cells - FOV + 1, FOV * _STATIC), strides=(_STATIC, 1), writeable=False
        )
        self._static = static
        self._shape = (B, N, H, W, Hp, Wp)
        self._row_off = np.arange(FOV, dtype=np.int64) * Wp  # [9]
        self._agent_layer = np.zeros(B * Hp * Wp, dtype=np.uint8)
        self._agent_rows = np.lib.stride_tricks.as_strided(
            self._agent_layer, shape=(B * Hp * Wp - FOV + 1, FOV), strides=(1, 1), writeable=False
        )

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        if self._static is None:
            raise RuntimeError("BatchObserver.reset must be called first")
        B, N, H, W, Hp, Wp = self._shape
        positions = np.asarray(positions, dtype=np.int64)
        r, c = positions[..., 0], positions[..., 1]  # [B, N]
        # window top-left in padded coordinates is (r, c) because of the RADIUS offset
        corner = r * Wp + c  # [B, N]
        agent_base = (np.arange(B * N, dtype=np.int64) * (Hp * Wp)).reshape(B, N)
        s = self._rows[(agent_base + corner)[..., None] + self._row_off]  # uint8[B, N, 9, 9*5]

        layer = self._agent_layer
        map_base = (np.arange(B, dtype=np.int64) * (Hp * Wp))[:, None]  # [B, 1]
        centre = map_base + (r + RADIUS) * Wp + (c + RADIUS)  # [B, N]
        layer[centre] = 1
        a = self._agent_rows[(map_base + corner)[..., None] + self._row_off]  # uint8[B, N, 9, 9]
        layer[centre] = 0  # leave the buffer clean for the next call

        out = np.empty((B, N, CHANNELS, FOV, FOV), dtype=np.uint8)
        out[:, :, 0] = a
        out[:, :, 0, RADIUS, RADIUS] = 0  # the agent itself is not an "other agent"
        out[:, :, 1:] = s.reshape(B, N, FOV, FOV, _STATIC).transpose(0, 1, 4, 2, 3)
        return out.view(bool)


def outranking(positions: np.ndarray) -> np.ndarray:
    """bool[B, N, 9, 9]: for agent i, the cells of its view that hold an agent j < i (positions int[B, N, 2]).

    Like the agent channel of :class:`BatchObserver`: every agent writes its index into a padded grid per map
    (empty cells hold N, which outranks nobody) and each agent gathers its 9x9 window of that grid, so the cost
    is N x 81 per map, not N x N.  Agents stand on distinct cells (the step rules never put two on one).
    """
    pos = np.asarray(positions, dtype=np.int64)
    B, N = pos.shape[:2]
    if N < 2:
        return np.zeros((B, N, FOV, FOV), dtype=bool)
    # the grid only needs to reach the farthest agent: rows/cols beyond it are empty anyway
    Hp, Wp = int(pos[..., 0].max()) + 1 + 2 * RADIUS, int(pos[..., 1].max()) + 1 + 2 * RADIUS
    grid = np.full(B * Hp * Wp, N, dtype=np.int32)
    base = (np.arange(B, dtype=np.int64) * (Hp * Wp))[:, None]  # [B, 1]
    corner = base + pos[..., 0] * Wp + pos[..., 1]  # [B, N]: window top-left in padded coordinates
    grid[corner + RADIUS * Wp + RADIUS] = np.arange(N, dtype=np.int32)  # each agent's own cell
    rows = np.lib.stride_tricks.as_strided(
        grid, shape=(B * Hp * Wp - FOV + 1, FOV), strides=(grid.itemsize, grid.itemsize), writeable=False
    )
    window = rows[corner[..., None] + np.arange(FOV, dtype=np.int64) * Wp]  # int32[B, N, 9, 9]: indices in view
    return window < np.arange(N, dtype=np.int32)[None, :, None, None]  # j < i (the centre holds i itself)


def observe(obstacles: np.ndarray, positions: np.ndarray, goals: np.ndarray, border: str = "wall") -> np.ndarray:
    """Observation field of one scenario: bool[N, 6, 9, 9]."""
    ob = BatchObserver(border)
    ob.reset(np.asarray(obstacles, dtype=bool)[None], np.asarray(goals)[None])
    return ob(np.asarray(positions)[None])[0]


@dataclass(frozen=True)
class Observation:
    """Observations of agents, with any leading batch axes ``[...]``.

    field bool[..., 6, 9, 9]; prev_action bool[..., 5] (one-hot; stay before the first step);
    position int[..., 2] ([row, col]); rank bool[..., 9, 9] (robots in view with a lower index, see the
    module docstring; None where the builder did not know the indices: only ``tirl_p`` needs it).
    The policy takes the flat form ``[B, ...]``.
    """

    field: np.ndarray
    prev_action: np.ndarray
    position: np.ndarray
    rank: np.ndarray | None = None

    def flat(self) -> Observation:
        """Merge all leading axes: [B*N, ...]."""
        return Observation(
            self.field.reshape((-1,) + self.field.shape[-3:]),
            self.prev_action.reshape(-1, NUM_ACTIONS),
            self.position.reshape(-1, 2),
            None if self.rank is None else self.rank.reshape(-1, FOV, FOV),
        )

    def take(self, index) -> Observation:
        """The observations ``[index]`` of every part (a slice, a mask or indices over the first axis)."""
        return Observation(
            self.field[index],
            self.prev_action[index],
            self.position[index],
            None if self.rank is None else self.rank[index],
        )

    def __len__(self) -> int:
        return self.field.shape[0]


def make_observation(observer: BatchObserver, positions: np.ndarray, prev_actions: np.ndarray) -> Observation:
    """Full observation of B x N agents (index order = right of way): positions int[B, N, 2], prev_actions int[B, N]."""
    onehot = np.eye(NUM_ACTIONS, dtype=bool)[np.asarray(prev_actions, dtype=np.int64)]
    positions = np.asarray(positions, dtype=np.int64)
    return Observation(observer(positions), onehot, positions.copy(), outranking(positions))
