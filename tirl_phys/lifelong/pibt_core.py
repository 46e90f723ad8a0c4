"""The PIBT core of the lifelong solvers: PIBT over flat cells with goals that change, and the flat-cell helpers
(windowed PIBT, rolling-horizon LaCAM and windowed LNS all build on it)."""

from __future__ import annotations

import numpy as np

from ..distance import distance_tables
from ..experts.pibt import NONE, _recursion_room, assign, cached_orders, neighbour_table
from ..rules import action_between
from .env import BatchLifelongEnv


class PibtCore:
    """PIBT over flat cells for one problem with goals that change (a lifelong :class:`PibtPlanner`)."""

    VARIANTS = 4

    def __init__(self, obstacles: np.ndarray, robots: int, seed: int = 0) -> None:
        self.obstacles = np.asarray(obstacles, dtype=bool)
        H, W = self.obstacles.shape
        self.W = W
        self.nbrs = neighbour_table(~self.obstacles)
        self.rng = np.random.default_rng(seed)
        self.base = self.rng.random(robots).tolist()  # tie-breaks in [0, 1)
        self.prio = list(self.base)
        self.dist: list[list[int]] = [[] for _ in range(robots)]
        self.goal = [NONE] * robots
        self._memo: list[dict] = [{} for _ in range(robots)]
        self._occ_now = [NONE] * (H * W)
        self._occ_next = [NONE] * (H * W)
        _recursion_room(robots)

    def set_goals(self, robots: np.ndarray, goals: np.ndarray) -> None:
        """New goals int[k, 2] for robots int[k]; their priorities drop back to the tie-break."""
        if len(robots) == 0:
            return
        tabs = distance_tables(self.obstacles, goals).reshape(len(robots), -1)  # int32[k, H*W]
        for i, g, tab in zip(robots.tolist(), goals.tolist(), tabs):
            flat = g[0] * self.W + g[1]
            if flat != self.goal[i]:
                self.goal[i] = flat
                self.dist[i] = tab.tolist()
                self._memo[i] = {}
            self.prio[i] = self.base[i]

    def _orders(self, i: int, v: int):
        return cached_orders(self._memo[i], self.dist[i], self.nbrs, v, self.VARIANTS)

    def age(self, cur: list[int]) -> None:
        """PIBT's priority update for one step: +1 while travelling, back to the tie-break on the goal."""
        prio, base, goal = self.prio, self.base, self.goal
        for i, c in enumerate(cur):
            prio[i] = base[i] if c == goal[i] else prio[i] + 1.0

    def step(self, cur: list[int], held: list[bool], age: bool = True) -> list[int]:
        """Next flat cells from ``cur``; held robots stay.  ``age``: apply this step's priority update."""
        n = len(cur)
        prio = self.prio
        if age:
            self.age(cur)
        order = sorted(range(n), key=prio.__getitem__, reverse=True)
        var = self.rng.integers(0, self.VARIANTS, size=n).tolist()
        cand = [(c,) if h else self._orders(i, c)[v] for i, (c, v, h) in enumerate(zip(cur, var, held))]
        occ_now, occ_next = self._occ_now, self._occ_next
        for i, c in enumerate(cur):
            occ_now[c] = i
        nxt = [NONE] * n
        assign(order, cur, cand, nxt, occ_now, occ_next)
        for c in cur:
            occ_now[c] = NONE
        for c in nxt:
            occ_next[c] = NONE
        return nxt


def _changed(env: BatchLifelongEnv, b: int, known: list[int]) -> np.ndarray:
    """Robots of problem b whose goal changed in the last step or differs from ``known`` (flat cells)."""
    W = env.shape[1]
    flat = env.goals[b, :, 0] * W + env.goals[b, :, 1]
    return np.flatnonzero(env.goal_changed[b] | (flat != np.asarray(known)))


def _flat(pos: np.ndarray, W: int) -> list[int]:
    return (pos[:, 0] * W + pos[:, 1]).tolist()


def _actions(cur: list[int], nxt: list[int], W: int) -> np.ndarray:
    c = np.asarray(cur, dtype=np.int64)
    n = np.asarray(nxt, dtype=np.int64)
    src = np.stack([c // W, c % W], axis=-1)
    dst = np.stack([n // W, n % W], axis=-1)
    a = action_between(src, dst)
    if np.any(a < 0):
        raise RuntimeError("planner produced a move that is not to a 4-neighbour")
    return a


__all__ = ["PibtCore"]
