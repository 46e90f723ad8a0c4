"""Held-out map families: braided mazes and warehouses, structurally unlike the training maps.

Training (``tirl_phys.train``) draws only i.i.d. uniform-obstacle maps (``tirl_phys.generate.random_map``,
density 0.2-0.4); these two families are never used there.  Each case is drawn from an explicit
``numpy.random.Generator``; the agents are placed with :func:`tirl_phys.generate.place_agents` (DHC's
placement: all 2N start/goal cells distinct, each pair in one free component).  Both maps are one connected
free component, so every start reaches its goal.

- **maze** (odd SIZE >= 5): cells on the odd coordinates, walls between them, every (even, even) cell a wall
  pillar; a recursive backtracker (iterative, random neighbour order) carves a perfect maze, then a fraction
  ``loops`` of the walls still standing between two cells is knocked out, so that robots can pass each other.
  Corridors are exactly one cell wide: every 2x2 block holds a pillar, so no 2x2 block is free.
- **warehouse** (SIZE >= 11): a free staging border ``border`` cells wide around a storage area of shelf
  blocks ``depth`` rows tall and K columns long (K drawn per case from ``lengths``), rows of blocks separated by
  one-cell aisles, columns of blocks by cross aisles 1 or 2 cells wide (drawn per case); the grid of blocks is
  centred, and the leftover is free floor.
- **large warehouse** (SIZE >= ``LARGE_SIDE``, e.g. 100-200 with 256-1,024 robots): shelf blocks of the same
  depth and lengths with two-way aisles (``LARGE_AISLE`` cells) inside a wider staging border (``LARGE_BORDER``
  cells: the highway around the storage area), and pick stations on the west and east walls: every
  ``STATION_PITCH``-th row a station desk (an obstacle cell in the outer column) with its pick cell in front
  of it.  A quarter of the robots (at most one per pick cell) are sent to pick cells, the others to cells
  across the storage area; all 2N cells stay distinct.  Smaller warehouses are drawn exactly as before (the
  held-out suite's cases do not change).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import label

from ..generate import place_agents
from ..scenario import DEFAULT_CELL_SIZE, Scenario

FAMILIES = ("maze", "warehouse")
DEFAULT_LOOPS = 0.15  # maze: fraction of the remaining inner walls knocked out after the perfect maze
SHELF_DEPTH = 2
SHELF_LENGTHS = (3, 4, 5, 6)
BORDER = 2
LARGE_SIDE = 100  # warehouses this wide and wider get the staging highway and pick stations
LARGE_BORDER = 4
LARGE_AISLE = 2  # cells: two-way aisles between the shelf rows and columns of a large warehouse
STATION_PITCH = 3  # rows between pick stations along a wall


def maze_map(rng: np.random.Generator, size: int, loops: float = DEFAULT_LOOPS) -> np.ndarray:
    """bool[size, size] obstacles: a braided maze of one-cell corridors (``size`` odd, >= 5)."""
    if size < 5 or size % 2 == 0:
        raise ValueError(f"maze side must be odd and >= 5, got {size}")
    if not 0.0 <= loops <= 1.0:
        raise ValueError(f"maze loops must lie in [0, 1], got {loops}")
    n = (size - 1) // 2  # cells per side; cell (i, j) sits at (2i + 1, 2j + 1)
    obst = np.ones((size, size), dtype=bool)
    seen = np.zeros((n, n), dtype=bool)
    start = (int(rng.integers(n)), int(rng.integers(n)))
    seen[start] = True
    obst[2 * start[0] + 1, 2 * start[1] + 1] = False
    stack = [start]
    steps = ((-1, 0), (1, 0), (0, -1), (0, 1))
    while stack:
        i, j = stack[-1]
        nxt = [(i + di, j + dj) for di, dj in steps if 0 <= i + di < n and 0 <= j + dj < n and not seen[i + di, j + dj]]
        if not nxt:
            stack.pop()
            continue
        a, b = nxt[int(rng.integers(len(nxt)))]
        seen[a, b] = True
        obst[2 * a + 1, 2 * b + 1] = False
        obst[i + a + 1, j + b + 1] = False  # the wall between the two cells
        stack.append((a, b))
    # walls between two cells: one odd and one even coordinate, off the border
    r, c = np.nonzero(obst)
    inner = ((r % 2) != (c % 2)) & (r > 0) & (c > 0) & (r < size - 1) & (c < size - 1)
    walls = np.stack([r[inner], c[inner]], axis=1)
    k = int(round(loops * len(walls)))
    if k:
        pick = walls[rng.choice(len(walls), size=k, replace=False)]
        obst[pick[:, 0], pick[:, 1]] = False
    return obst


def warehouse_min_side(depth: int = SHELF_DEPTH, border: int = BORDER) -> int:
    """The smallest warehouse side: the border on both sides, two block rows and their aisle."""
    return 2 * border + 2 * depth + 3


def warehouse_map(
    rng: np.random.Generator,
    size: int,
    depth: int = SHELF_DEPTH,
    lengths: tuple[int, ...] = SHELF_LENGTHS,
    border: int = BORDER,
) -> np.ndarray:
    """bool[size, size] obstacles: shelf blocks ``depth`` x K in rows with aisles, inside a free border."""
    if size < warehouse_min_side(depth, border):
        raise ValueError(f"warehouse side must be >= {warehouse_min_side(depth, border)}, got {size}")
    length = int(lengths[int(rng.integers(len(lengths)))])
    cross = int(rng.integers(1, 3))  # cross aisles 1 or 2 cells wide
    inner = size - 2 * border
    rows = (inner + 1) // (depth + 1)  # block rows with one-cell aisles between them
    length = min(length, inner)
    cols = max(1, (inner + cross) // (length + cross))
    height = rows * depth + (rows - 1)
    width = cols * length + (cols - 1) * cross
    top = border + (inner - height) // 2
    left = border + (inner - width) // 2
    obst = np.zeros((size, size), dtype=bool)
    for a in range(rows):
        r0 = top + a * (depth + 1)
        for b in range(cols):
            c0 = left + b * (length + cross)
            obst[r0 : r0 + depth, c0 : c0 + length] = True
    return obst


def pick_cells(size: int) -> np.ndarray:
    """int[K, 2] pick cells of a large warehouse of side ``size``: in front of each station desk, west then east."""
    rows = np.arange(LARGE_BORDER, size - LARGE_BORDER, STATION_PITCH)
    west = np.stack([rows, np.full_like(rows, 1)], 1)
    east = np.stack([rows, np.full_like(rows, size - 2)], 1)
    return np.concatenate([west, east]).astype(np.int64)


def large_warehouse_map(rng: np.random.Generator, size: int) -> np.ndarray:
    """bool[size, size]: shelf rows and two-way aisles inside a ``LARGE_BORDER`` highway, station desks on two walls.

    Aisles are ``LARGE_AISLE`` cells wide (between block rows and between block columns): robots parked on
    their goals in an aisle leave a lane free, as AGV aisles do.
    """
    length = int(SHELF_LENGTHS[int(rng.integers(len(SHELF_LENGTHS)))])
    inner = size - 2 * LARGE_BORDER
    rows = (inner + LARGE_AISLE) // (SHELF_DEPTH + LARGE_AISLE)
    cols = max(1, (inner + LARGE_AISLE) // (length + LARGE_AISLE))
    height = rows * SHELF_DEPTH + (rows - 1) * LARGE_AISLE
    width = cols * length + (cols - 1) * LARGE_AISLE
    top = LARGE_BORDER + (inner - height) // 2
    left = LARGE_BORDER + (inner - width) // 2
    obst = np.zeros((size, size), dtype=bool)
    for a in range(rows):
        r0 = top + a * (SHELF_DEPTH + LARGE_AISLE)
        for b in range(cols):
            c0 = left + b * (length + LARGE_AISLE)
            obst[r0 : r0 + SHELF_DEPTH, c0 : c0 + length] = True
    picks = pick_cells(size)
    desk_col = np.where(picks[:, 1] == 1, 0, size - 1)  # the desk sits against the wall, behind its pick cell
    obst[picks[:, 0], desk_col] = True
    return obst


def _send_to_stations(rng: np.random.Generator, size: int, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Goals with a quarter of the robots (at most one per free pick cell) re-sent to pick cells."""
    picks = pick_cells(size)
    used = {tuple(c) for c in np.concatenate([starts, goals]).tolist()}
    free = np.array([c for c in picks.tolist() if tuple(c) not in used], dtype=np.int64).reshape(-1, 2)
    k = min(len(starts) // 4, len(free))
    goals = goals.copy()
    if k:
        robots = rng.choice(len(starts), size=k, replace=False)
        goals[robots] = free[rng.choice(len(free), size=k, replace=False)]
    return goals


def family_map(family: str, rng: np.random.Generator, size: int) -> np.ndarray:
    if family == "maze":
        return maze_map(rng, size)
    if family == "warehouse":
        return large_warehouse_map(rng, size) if size >= LARGE_SIDE else warehouse_map(rng, size)
    raise ValueError(f"unknown map family {family!r} (expected one of {FAMILIES})")


def free_components(obstacles: np.ndarray) -> int:
    """Number of 4-connected free components."""
    return int(label(~obstacles, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])[1])


def family_scenario(
    family: str,
    seed: int | np.random.Generator,
    size: int,
    num_agents: int,
    cell_size: float = DEFAULT_CELL_SIZE,
    name: str | None = None,
) -> Scenario:
    """One seeded case of a family: its map, then DHC's agent placement."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    obstacles = family_map(family, rng, size)
    starts, goals = place_agents(rng, obstacles, num_agents)
    if family == "warehouse" and size >= LARGE_SIDE:
        goals = _send_to_stations(rng, size, starts, goals)
    return Scenario(obstacles, starts, goals, cell_size, name or f"{family}-{size}-{num_agents}")


def family_suite(family: str, seed: int, size: int, num_agents: int, cases: int) -> list[Scenario]:
    """``cases`` scenarios from one seed (independent child streams per case; the first N never change)."""
    children = np.random.SeedSequence(seed).spawn(cases)
    return [
        family_scenario(family, np.random.default_rng(c), size, num_agents, name=f"{family}-{size}-{num_agents}#{k}")
        for k, c in enumerate(children)
    ]
