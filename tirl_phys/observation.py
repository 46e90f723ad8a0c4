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
channels) is packed once per episode, one byte per cell, so that a step copies whole
window rows and splits the bits eight cells at a time; no per-agent Python loop
(see :class:`BatchObserver`).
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
_OBSTACLE_BIT = 1  # bit 0 of a packed cell (field channel 1); bits 1-4: the heuristic (channels 2-5)
_SHIFTS = np.arange(_STATIC, dtype=np.uint64)[:, None]  # [5, 1]: field channel k + 1 is bit k of a packed cell
_LOW_BITS = np.uint64(0x0101010101010101)  # the lowest bit of each of the 8 bytes of a uint64
_ACTION_IDS = np.arange(NUM_ACTIONS, dtype=np.int64)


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


def _window_rows(flat: np.ndarray) -> np.ndarray:
    """flat uint8[G] -> void9[G - 8]: element k is the 9 bytes flat[k:k+9] (a view, no copy).

    Gathering one 9-byte element per window row is several times faster than a 2-D strided gather of 9 bytes.
    """
    return np.ndarray(shape=(flat.size - FOV + 1,), dtype=np.dtype((np.void, FOV)), buffer=flat, strides=(1,))


class _LegacyStatic:
    """Write-through stand-in for the old cell-major ``uint8[B, N, Hp, Wp, 5]`` static layers.

    ``obs._static[b, robots, rows, cols, ch] = bits`` (ch 0 obstacle, 1-4 heuristic up/down/left/right) sets
    bit ``ch`` of the packed code, so code written against the old layout keeps working
    (:meth:`BatchObserver.retarget` is the direct way).
    """

    def __init__(self, code: np.ndarray) -> None:
        self._code = code  # uint8[B, N, Hp, Wp]

    def __setitem__(self, key, value) -> None:
        *cells, ch = key
        bit = np.uint8(1 << int(ch))
        old = self._code[tuple(cells)]
        self._code[tuple(cells)] = np.where(np.asarray(value) != 0, old | bit, old & ~bit)

    def __getitem__(self, key) -> np.ndarray:
        *cells, ch = key
        return (self._code[tuple(cells)] >> int(ch)) & 1


class BatchObserver:
    """Builds observations for B scenarios x N agents sharing one map shape.

    ``reset(obstacles [B,H,W], goals [B,N,2])`` packs the static layers;
    ``__call__(positions [B,N,2])`` returns bool[B, N, 6, 9, 9].

    Layout (why it is fast): every cell of every agent's padded map is one byte, ``uint8[B, N, Hp, Wp]``,
    whose bit k is field channel k + 1: bit 0 obstacle, bits 1-4 the heuristic of the agent's own goal.  A
    step gathers 9 window rows of 9 bytes per agent (one 9-byte element each, see :func:`_window_rows`),
    splits the bits into the five static channels eight cells at a time (uint64 shifts and masks) and lays
    them out agent-major with one copy of 81-byte rows; the agent channel is the same gather from a per-map
    layer that holds a 1 where a robot stands.  Buffers are allocated once per reset.
    """

    def __init__(self, border: str = "wall") -> None:
        if border not in BORDERS:
            raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
        self.border = border
        self._code: np.ndarray | None = None

    def reset(self, obstacles: np.ndarray, goals: np.ndarray) -> None:
        obstacles = np.asarray(obstacles, dtype=bool)
        goals = np.asarray(goals, dtype=np.int64)
        B, H, W = obstacles.shape
        N = goals.shape[1]
        Hp, Wp = H + 2 * RADIUS, W + 2 * RADIUS
        # outside the map: an obstacle ("wall") or nothing ("free"); the interior is overwritten below
        code = np.full((B, N, Hp, Wp), _OBSTACLE_BIT if self.border == "wall" else 0, dtype=np.uint8)
        for b in range(B):
            hb = heuristic_bits(obstacles[b], goals[b])  # uint8[N, H, W]
            code[b, :, RADIUS:-RADIUS, RADIUS:-RADIUS] = (hb << 1) | obstacles[b].astype(np.uint8)
        self._code = code
        self._code_rows = _window_rows(code.reshape(-1))
        P = Hp * Wp
        self._layer = np.zeros(B * P, dtype=np.uint8)  # 1 where a robot stands (per map), 0 between calls
        self._layer_rows = _window_rows(self._layer)
        row_off = np.arange(FOV, dtype=np.int64) * Wp  # [9]
        self._code_idx = np.arange(B * N, dtype=np.int64).reshape(B, N, 1) * P + row_off  # [B, N, 9]
        self._layer_idx = np.arange(B, dtype=np.int64).reshape(B, 1, 1) * P + row_off  # [B, 1, 9]
        self._centre = (np.arange(B, dtype=np.int64) * P)[:, None] + RADIUS * Wp + RADIUS  # [B, 1]
        self._idx = np.empty((B, N, FOV), dtype=np.int64)
        cells = B * N * FOV * FOV
        self._words = np.zeros(-(-cells // 8) * 8, dtype=np.uint8)  # the code windows padded to whole uint64s
        self._split = np.empty((_STATIC, len(self._words) // 8), dtype=np.uint64)  # [5, ceil(cells / 8)]
        self._shape = (B, N, H, W, Hp, Wp)
        self._obstacles, self._goals, self._dist = obstacles, goals, None

    @property
    def _static(self) -> _LegacyStatic:
        return _LegacyStatic(self._code)

    def retarget(self, obstacles: np.ndarray, b: int, robots: np.ndarray, goals: np.ndarray) -> None:
        """New goals for some robots of scenario b: obstacles bool[H, W]; robots int[k]; goals int[k, 2].

        Rewrites only those robots' heuristic bits (lifelong operation); the cost-to-go cache is dropped.
        """
        robots = np.asarray(robots, dtype=np.int64)
        if len(robots) == 0:
            return
        hb = heuristic_bits(obstacles, goals)  # uint8[k, H, W]
        inner = self._code[b, robots, RADIUS:-RADIUS, RADIUS:-RADIUS]  # [k, H, W] (a copy)
        self._code[b, robots, RADIUS:-RADIUS, RADIUS:-RADIUS] = (inner & _OBSTACLE_BIT) | (hb << 1)
        self._goals = self._goals.copy()
        self._goals[b, robots] = goals
        self._dist = None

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
        if self._code is None:
            raise RuntimeError("BatchObserver.reset must be called first")
        B, N, H, W, Hp, Wp = self._shape
        positions = np.asarray(positions, dtype=np.int64)
        # window top-left in padded coordinates is (r, c) because of the RADIUS offset
        corner = positions[..., 0] * Wp + positions[..., 1]  # [B, N]
        c3 = corner[..., None]
        code = self._code_rows[np.add(self._code_idx, c3, out=self._idx)].view(np.uint8)  # [B, N, 81]
        centre = self._centre + corner  # [B, N]: each robot's cell in the per-map layer
        self._layer[centre] = 1
        agents = self._layer_rows[np.add(self._layer_idx, c3, out=self._idx)].view(np.uint8)  # [B, N, 81]
        self._layer[centre] = 0  # leave the layer clean for the next call
        agents[:, :, RADIUS * FOV + RADIUS] = 0  # the agent itself is not an "other agent"
        cells = B * N * FOV * FOV
        if cells % 8:  # pad to whole uint64s
            self._words[:cells] = code.reshape(-1)
            words = self._words.view(np.uint64)
        else:
            words = code.reshape(-1).view(np.uint64)
        split = self._split
        np.right_shift(words, _SHIFTS, out=split)  # byte j of split[k] holds bit k of cell j ...
        np.bitwise_and(split, _LOW_BITS, out=split)  # ... in its lowest bit only
        out = np.empty((B, N, CHANNELS, FOV * FOV), dtype=np.uint8)
        out[:, :, 0] = agents
        out[:, :, 1:] = split.view(np.uint8)[:, :cells].reshape(_STATIC, B, N, FOV * FOV).transpose(1, 2, 0, 3)
        return out.reshape(B, N, CHANNELS, FOV, FOV).view(bool)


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
    onehot = np.asarray(prev_actions, dtype=np.int64)[..., None] == _ACTION_IDS  # bool[B, N, 5]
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
