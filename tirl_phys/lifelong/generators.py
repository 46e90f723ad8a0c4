"""The project's own lifelong problems, named by generator specs like the eval suites.

- ``pogema-lifelong:SIDE:AGENTS:SEED[:DENSITY]``: POGEMA's lifelong recipe.  A random map (i.i.d. obstacles,
  :func:`tirl_phys.generate.random_map`) SIDE cells a side (SIDE = ``N`` or a range ``LO-HI`` drawn from the
  seed, e.g. ``17-21`` as POGEMA's random family), obstacle density DENSITY (default: drawn uniformly in
  [0, 0.3] from the seed); robots placed by DHC's placement; every robot's tasks come from its own generator
  (seeded per robot from SEED): a new goal uniform in its connected component on arrival, never its cell.
- ``warehouse-lifelong:SIZE:AGENTS:SEED``: a shelf-row warehouse (:func:`tirl_phys.benchmarks.families.warehouse_map`)
  with **pick stations** (the aisle cells beside a shelf face) and **drop-off rows** (the free cells of the top
  and bottom rows of the staging border); every task is two errands, a pick station then a drop-off cell,
  drawn from one seeded generator; a revealed pool of one task per robot, assigned greedy-nearest-free.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation, label

from ..benchmarks.families import warehouse_map, warehouse_min_side
from ..errors import InputError
from ..generate import place_agents, random_map
from .lorr import read_lorr
from .tasks import LifelongProblem, Task, TaskStream

GENERATORS = ("pogema-lifelong", "warehouse-lifelong")
POGEMA_MAX_DENSITY = 0.3


def _ints(parts: list[str], spec: str, names: tuple[str, ...]) -> list[int]:
    out = []
    for p, n in zip(parts, names):
        try:
            out.append(int(p))
        except ValueError:
            raise InputError(f"{spec}: {n} must be an integer, got {p!r}") from None
    return out


def pogema_problem(
    side: int | tuple[int, int], agents: int, seed: int, density: float | None = None
) -> LifelongProblem:
    """POGEMA's lifelong recipe on a random map (see the module docstring)."""
    rng = np.random.default_rng(seed)
    size = int(rng.integers(side[0], side[1] + 1)) if isinstance(side, tuple) else int(side)
    dens = float(rng.uniform(0.0, POGEMA_MAX_DENSITY)) if density is None else float(density)
    obst = random_map(rng, size, dens)
    starts, goals = place_agents(rng, obst, agents)
    first = tuple(Task(i, (tuple(int(v) for v in g),), 0) for i, g in enumerate(goals))
    stream = TaskStream("component", "own", tasks=first, seed=seed)
    return LifelongProblem(
        f"pogema-lifelong-{size}-{agents}-{seed}",
        obst,
        starts,
        stream,
        info={"format": "pogema-lifelong", "side": size, "density": round(dens, 4), "team_size": agents},
    )


def warehouse_stations(obstacles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pick stations int[P, 2]: free cells 4-adjacent to a shelf; drop-off cells int[D, 2]: free cells of the
    first and last rows)."""
    free = ~obstacles
    near = binary_dilation(obstacles, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]]) & free
    picks = np.argwhere(near)
    rows = np.zeros_like(free)
    rows[0], rows[-1] = free[0], free[-1]
    return picks, np.argwhere(rows)


def warehouse_problem(size: int, agents: int, seed: int) -> LifelongProblem:
    """A warehouse with pick stations and drop-off rows (see the module docstring)."""
    if size < warehouse_min_side():
        raise InputError(f"warehouse-lifelong: SIZE must be >= {warehouse_min_side()}, got {size}")
    rng = np.random.default_rng(seed)
    obst = warehouse_map(rng, size)
    lab, n = label(~obst, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    if n != 1:
        raise InputError(f"warehouse-lifelong:{size}: the layout is not one free component")
    picks, drops = warehouse_stations(obst)
    free = np.argwhere(~obst)
    if agents > len(free) // 2:
        raise InputError(f"warehouse-lifelong:{size}:{agents}: {agents} robots do not fit {len(free)} free cells")
    starts = free[rng.choice(len(free), size=agents, replace=False)]
    stream = TaskStream(
        "pickdrop",
        "nearest",
        reveal=agents,
        seed=seed,
        picks=tuple(map(tuple, picks.tolist())),
        drops=tuple(map(tuple, drops.tolist())),
    )
    return LifelongProblem(
        f"warehouse-lifelong-{size}-{agents}-{seed}",
        obst,
        starts,
        stream,
        info={
            "format": "warehouse-lifelong",
            "side": size,
            "team_size": agents,
            "pick_stations": len(picks),
            "drop_offs": len(drops),
        },
    )


def parse_spec(spec: str) -> LifelongProblem:
    """A generator spec -> problem; InputError naming the spec when malformed."""
    name, _, rest = spec.partition(":")
    parts = rest.split(":") if rest else []
    if name == "pogema-lifelong":
        if len(parts) not in (3, 4):
            raise InputError(f"{spec}: expected pogema-lifelong:SIDE:AGENTS:SEED[:DENSITY]")
        side_txt = parts[0]
        if "-" in side_txt:
            lo_hi = _ints(side_txt.split("-", 1), spec, ("SIDE low", "SIDE high"))
            side: int | tuple[int, int] = (lo_hi[0], lo_hi[1])
            if not 3 <= lo_hi[0] <= lo_hi[1]:
                raise InputError(f"{spec}: SIDE range must be LO-HI with 3 <= LO <= HI")
        else:
            side = _ints([side_txt], spec, ("SIDE",))[0]
            if side < 3:
                raise InputError(f"{spec}: SIDE must be >= 3")
        agents, seed = _ints(parts[1:3], spec, ("AGENTS", "SEED"))
        density = None
        if len(parts) == 4:
            try:
                density = float(parts[3])
            except ValueError:
                raise InputError(f"{spec}: DENSITY must be a number, got {parts[3]!r}") from None
            if not 0.0 <= density < 1.0:
                raise InputError(f"{spec}: DENSITY must lie in [0, 1)")
        if agents < 1:
            raise InputError(f"{spec}: AGENTS must be >= 1")
        try:
            return pogema_problem(side, agents, seed, density)
        except InputError as exc:
            raise InputError(f"{spec}: {exc}") from None
    if name == "warehouse-lifelong":
        if len(parts) != 3:
            raise InputError(f"{spec}: expected warehouse-lifelong:SIZE:AGENTS:SEED")
        size, agents, seed = _ints(parts, spec, ("SIZE", "AGENTS", "SEED"))
        if agents < 1:
            raise InputError(f"{spec}: AGENTS must be >= 1")
        return warehouse_problem(size, agents, seed)
    raise InputError(f"{spec}: unknown lifelong generator {name!r} (known: {', '.join(GENERATORS)})")


def load_problem(problem: str) -> LifelongProblem:
    """PROBLEM of ``tirl-phys lifelong``: a LoRR JSON file or a generator spec."""
    if problem.split(":", 1)[0] in GENERATORS:
        return parse_spec(problem)
    return read_lorr(problem)
