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
        self._obstacles, self._goals, self._dist = obstacles, goals, None
        self._row_off = np.arange(FOV, dtype=np.int64) * Wp  # [9]
        self._agent_layer = np.zeros(B * Hp * Wp, dtype=np.uint8)
        self._agent_rows = np.lib.stride_tricks.as_strided(
            self._agent_layer, shape=(B * Hp * Wp - FOV + 1, FOV), strides=(1, 1), writeable=False
        )

    def padded_distances(self) -> np.ndarray:
        """int32[B, N, Hp, Wp]: BFS distance to each agent's goal, -1 outside / on obstacles / cut off (cached).

        Computed on first use only (tirl_m's cost-to-go channels need it; the six-channel view does not).
        """
        if self._dist is None:
            B, N, H, W, Hp, Wp = self._shape
            d = np.full((B, N, Hp, Wp), -1, dtype=np.int32)
            for b in range(B):
                t = distance_tables(self._obstacles[b], self._goals[b]).astype(np.int64)  # [N, H, W]
                inner = np.where(t < UNREACHABLE, t, -1)
                inner[:, self._obstacles[b]] = -1
                d[b, :, RADIUS:-RADIUS, RADIUS:-RADIUS] = inner
            self._dist = d
        return self._dist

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


#: tirl_m's motion channels: cells of the view holding a robot that moved up/down/left/right in the last step
MOTION_CHANNELS = ("moved_up", "moved_down", "moved_left", "moved_right")
#: tirl_m's cost-to-go channels: a thermometer code of the clipped window of the robot's own goal distance relative
#: to its cell, rel = d(cell) - d(centre): rel <= -3, rel <= -1, rel >= 1, rel >= 3 (obstacles, the outside and cells
#: cut off from the goal are 0 in all four: they are coded apart, by the obstacle channel)
CTG_CHANNELS = ("ctg_le_m3", "ctg_le_m1", "ctg_ge_p1", "ctg_ge_p3")
_MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)  # up, down, left, right (rules numbering - 1)


def _windows(grid: np.ndarray, corner: np.ndarray, Wp: int) -> np.ndarray:
    """grid[G] flat padded layers, corner int[...] window top-left offsets -> grid values [..., 9, 9] (a gather)."""
    rows = np.lib.stride_tricks.as_strided(
        grid, shape=(grid.size - FOV + 1, FOV), strides=(grid.itemsize, grid.itemsize), writeable=False
    )
    return rows[corner[..., None] + np.arange(FOV, dtype=np.int64) * Wp]


def motion(positions: np.ndarray, prev_positions: np.ndarray) -> np.ndarray:
    """bool[B, N, 4, 9, 9]: for agent i, the cells of its view holding an agent whose last step was up/down/left/right.

    From two consecutive frames (positions and prev_positions int[B, N, 2]): what on-board perception sees of the
    robots around, no message.  The agent's own cell shows its own displacement.  Like :func:`outranking`: a code
    grid per map (0 = no robot or no move, 1..4 the direction), each agent gathers its 9x9 window.
    """
    pos = np.asarray(positions, dtype=np.int64)
    d = pos - np.asarray(prev_positions, dtype=np.int64)  # [B, N, 2]
    B, N = pos.shape[:2]
    code = np.zeros((B, N), np.int8)
    for k, m in enumerate(_MOVES):
        code[np.all(d == m, axis=-1)] = k + 1
    Hp, Wp = int(pos[..., 0].max(initial=0)) + 1 + 2 * RADIUS, int(pos[..., 1].max(initial=0)) + 1 + 2 * RADIUS
    grid = np.zeros(B * Hp * Wp, dtype=np.int8)
    corner = (np.arange(B, dtype=np.int64) * (Hp * Wp))[:, None] + pos[..., 0] * Wp + pos[..., 1]  # [B, N]
    grid[corner + RADIUS * Wp + RADIUS] = code
    win = _windows(grid, corner, Wp)  # int8[B, N, 9, 9]
    return win[:, :, None] == np.arange(1, 5, dtype=np.int8)[None, None, :, None, None]


def cost_to_go(observer: BatchObserver, positions: np.ndarray) -> np.ndarray:
    """bool[B, N, 4, 9, 9]: the thermometer-coded cost-to-go window of each agent's own goal (CTG_CHANNELS)."""
    dist = observer.padded_distances()  # int32[B, N, Hp, Wp], -1 outside / obstacle / cut off
    B, N, Hp, Wp = dist.shape
    pos = np.asarray(positions, dtype=np.int64)
    corner = (np.arange(B * N, dtype=np.int64) * (Hp * Wp)).reshape(B, N) + pos[..., 0] * Wp + pos[..., 1]
    win = _windows(dist.reshape(-1), corner, Wp)  # int32[B, N, 9, 9]
    centre = win[:, :, RADIUS, RADIUS][..., None, None]
    rel = win - centre
    ok = win >= 0
    out = np.stack([rel <= -3, rel <= -1, rel >= 1, rel >= 3], axis=2)  # [B, N, 4, 9, 9]
    return out & ok[:, :, None]


class Observation:
    """Observations of agents, with any leading batch axes ``[...]``.

    field bool[..., 6, 9, 9]; prev_action bool[..., 5] (one-hot; stay before the first step);
    position int[..., 2] ([row, col]); the optional channels, computed only when a network reads them (each may be
    given as an array or as a zero-argument function; see the module docstring): rank bool[..., 9, 9] (robots in view
    with a lower index, tirl_p), motion bool[..., 4, 9, 9] and ctg bool[..., 4, 9, 9] (tirl_m).  None where the
    builder could not know them.  The policy takes the flat form ``[B, ...]``.
    """

    __slots__ = ("field", "prev_action", "position", "_extra")
    EXTRAS = ("rank", "motion", "ctg")

    def __init__(self, field, prev_action, position, rank=None, motion=None, ctg=None) -> None:
        object.__setattr__(self, "field", field)
        object.__setattr__(self, "prev_action", prev_action)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "_extra", {"rank": rank, "motion": motion, "ctg": ctg})

    def __setattr__(self, name, value):  # frozen, like the dataclass it replaces
        raise AttributeError(f"Observation is immutable (cannot set {name!r})")

    def _get(self, name: str):
        v = self._extra[name]
        if callable(v):  # lazy: computed on first use, then kept
            v = v()
            self._extra[name] = v
        return v

    rank = property(lambda self: self._get("rank"))
    motion = property(lambda self: self._get("motion"))
    ctg = property(lambda self: self._get("ctg"))

    def _map(self, fn, tail: dict[str, int]) -> dict:
        """The extras with ``fn(array, trailing_dims)`` applied, lazily where they are still lazy."""
        out = {}
        for name, v in self._extra.items():
            if v is None:
                out[name] = None
            elif callable(v):
                out[name] = lambda n=name: fn(self._get(n), tail[n])
            else:
                out[name] = fn(v, tail[name])
        return out

    def flat(self) -> Observation:
        """Merge all leading axes: [B*N, ...]."""
        ex = self._map(lambda a, k: np.asarray(a).reshape((-1,) + np.shape(a)[-k:]), {"rank": 2, "motion": 3, "ctg": 3})
        return Observation(
            self.field.reshape((-1,) + self.field.shape[-3:]),
            self.prev_action.reshape(-1, NUM_ACTIONS),
            self.position.reshape(-1, 2),
            **ex,
        )

    def take(self, index) -> Observation:
        """The observations ``[index]`` of every part (a slice, a mask or indices over the first axis)."""
        ex = self._map(lambda a, k: np.asarray(a)[index], {"rank": 2, "motion": 3, "ctg": 3})
        return Observation(self.field[index], self.prev_action[index], self.position[index], **ex)

    def __len__(self) -> int:
        return self.field.shape[0]


def make_observation(
    observer: BatchObserver,
    positions: np.ndarray,
    prev_actions: np.ndarray,
    prev_positions: np.ndarray | None = None,
) -> Observation:
    """Full observation of B x N agents (index order = right of way): positions int[B, N, 2], prev_actions int[B, N].

    The optional channels are lazy: a network that does not read them (every one but tirl_p / tirl_m) never pays
    for them.  ``prev_positions`` int[B, N, 2] (the frame before): the motion channels; without it the displacement
    is taken from the previous actions (exact unless a move bounced).
    """
    onehot = np.eye(NUM_ACTIONS, dtype=bool)[np.asarray(prev_actions, dtype=np.int64)]
    positions = np.asarray(positions, dtype=np.int64).copy()
    if prev_positions is None:
        step = np.vstack([np.zeros((1, 2), np.int64), _MOVES])[np.asarray(prev_actions, dtype=np.int64)]
        prev_positions = positions - step
    prev_positions = np.asarray(prev_positions, dtype=np.int64).copy()
    return Observation(
        observer(positions),
        onehot,
        positions,
        rank=lambda: outranking(positions),
        motion=lambda: motion(positions, prev_positions),
        ctg=lambda: cost_to_go(observer, positions),
    )
