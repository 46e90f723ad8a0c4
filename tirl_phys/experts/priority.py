"""Prioritised planning in index order: the expert whose plans give right of way by robot index.

Agent 0 plans first with space-time A* on the bare map, agent 1 plans around agent 0's path, and so
on: every agent treats the already planned (lower-index) agents as moving obstacles.  The labels this
produces follow the same order as the step rules (the lowest index wins a vertex conflict) and as
the right-of-way channel of the ``tirl_p`` network (robots in view with a lower index), so a robot
can learn *who yields to whom* from what it observes: a higher-index robot waits or steps aside for
a lower-index one, never the other way round.  ODrM* has no such order (it waits in only 10% of the
off-goal states where a lower-index robot blocks every closer cell, see issue 14), which is why a
right-of-way channel trained on ODrM* labels did not help.

Constraints of our rules (:mod:`tirl_phys.rules`): no two agents in one cell (vertex), no swap;
following into a vacated cell and rotations are legal, so they are not forbidden.  An agent stays on
its goal after its last arrival, so a planned agent's goal is blocked for everyone after its arrival,
and an agent may only finish at time t if no earlier agent passes its goal at or after t.

Not complete: an agent can find every route blocked by higher-priority ones (a higher agent parks on
the only corridor, or runs into a lower agent's start before that one can step aside).  The planner
then reports ``no_solution`` for the order (the instance itself may be solvable) and callers fall
back to ODrM* (see :mod:`tirl_phys.train.dataset`).
"""

from __future__ import annotations

import heapq

import numpy as np

from ..distance import UNREACHABLE, distance_tables
from ..rules import default_max_steps
from ..scenario import Scenario
from .pibt import neighbour_table
from .result import CLOCKS, NoSolution, SearchTimeout, SolveResult, plan_from_cells

NAME = "priority"
FREE = -1  # an unreserved (cell, time) slot


class Reservations:
    """Who occupies each cell at each time step: int32[T + 1, H*W], FREE where nobody does."""

    def __init__(self, cells: int, horizon: int) -> None:
        self.table = np.full((horizon + 1, cells), FREE, dtype=np.int32)
        self.horizon = horizon

    def add(self, agent: int, path: list[int]) -> None:
        """Reserve ``path`` (cell per time step from 0) and the goal for ever after the last step."""
        for t, c in enumerate(path):
            self.table[t, c] = agent
        self.table[len(path) :, path[-1]] = agent

    def last_busy(self, cell: int) -> int:
        """Latest time step at which someone occupies ``cell`` (-1 if never)."""
        busy = np.flatnonzero(self.table[:, cell] != FREE)
        return int(busy[-1]) if len(busy) else -1


def space_time_astar(
    start: int,
    goal: int,
    dist: list[int],
    nbrs: list[tuple[int, ...]],
    res: Reservations,
    deadline: float,
    clock,
) -> list[int]:
    """Shortest path (cells per time step) from ``start`` at t=0 to ``goal``, avoiding ``res``; raises on failure.

    A state is (cell, t).  Moves: stay or one of the free 4-neighbours.  Forbidden: a cell reserved at
    t+1 (vertex) and a move u->v when the agent on v at t is on u at t+1 (swap).  The goal counts only
    from a time after which nobody else ever occupies it.  h = BFS distance (consistent), f = t + h,
    ties broken towards the larger t (deeper states finish sooner).
    """
    table = res.table
    T = res.horizon
    finish_after = res.last_busy(goal)  # arriving at t > finish_after is final
    if dist[start] >= UNREACHABLE:
        raise NoSolution
    open_: list[tuple[int, int, int, int]] = [(dist[start], 0, start, 0)]  # (f, -t, cell, t)
    parent: dict[tuple[int, int], tuple[int, int] | None] = {(start, 0): None}
    pops = 0
    while open_:
        _, _, u, t = heapq.heappop(open_)
        if u == goal and t > finish_after:
            path = []
            node: tuple[int, int] | None = (u, t)
            while node is not None:
                path.append(node[0])
                node = parent[node]
            return path[::-1]
        pops += 1
        if pops & 1023 == 0 and clock() > deadline:
            raise SearchTimeout
        if t >= T:
            continue
        row_next = table[t + 1]
        row_now = table[t]
        for v in (u, *nbrs[u]):
            if row_next[v] != FREE:
                continue
            w = row_now[v]
            if w != FREE and v != u and row_next[u] == w:
                continue  # swap with the agent standing on v
            key = (v, t + 1)
            if key in parent:
                continue
            parent[key] = (u, t)
            heapq.heappush(open_, (t + 1 + dist[v], -(t + 1), v, t + 1))
    raise NoSolution


def solve_priority(
    scenario: Scenario, time_limit: float = 10.0, clock: str = "wall", max_steps: int | None = None
) -> SolveResult:
    """Prioritised planning in index order (agent 0 first); a plan within ``max_steps`` or a status."""
    tick = CLOCKS[clock]
    t0, c0 = tick(), CLOCKS["cpu"]()
    deadline = t0 + time_limit
    H, W = scenario.shape
    goals = np.asarray(scenario.goals, dtype=np.int64)
    starts = np.asarray(scenario.starts, dtype=np.int64)
    N = len(goals)
    horizon = max_steps or default_max_steps(scenario.shape)
    dist = distance_tables(scenario.obstacles, goals).reshape(N, H * W).tolist()
    nbrs = neighbour_table(~np.asarray(scenario.obstacles, dtype=bool))
    res = Reservations(H * W, horizon)
    start_cells = (starts[:, 0] * W + starts[:, 1]).tolist()
    goal_cells = (goals[:, 0] * W + goals[:, 1]).tolist()
    paths: list[list[int]] = []

    def result(status: str, reason: str, plan=None) -> SolveResult:
        return SolveResult(plan, status, reason, tick() - t0, len(paths), NAME, cpu=CLOCKS["cpu"]() - c0)

    for i in range(N):
        try:
            path = space_time_astar(start_cells[i], goal_cells[i], dist[i], nbrs, res, deadline, tick)
        except SearchTimeout:
            return result("timeout", f"agent {i}: time limit {time_limit:g} s reached")
        except NoSolution:
            return result("no_solution", f"agent {i} finds no path around agents 0..{i - 1} in {horizon} steps")
        res.add(i, path)
        paths.append(path)
    makespan = max(len(p) for p in paths) - 1
    cells = [tuple(p[min(t, len(p) - 1)] for p in paths) for t in range(makespan + 1)]
    plan = plan_from_cells(cells, W, NAME, {"order": "index"})
    return result("solved", f"{N} agents planned in index order", plan)
