"""Windowed LNS: cost-aware rolling-horizon planning for lifelong MAPF (RHCR's windowed scheme, repaired by LNS).

Every step the solver holds a joint plan of W steps for all robots (a *window*: conflicts matter only inside it,
as in RHCR), commits its first step and plans again.  The window's plan starts from the better of two initial
solutions, both valid joint plans:

- the last step's plan shifted by one step (the committed step was its first; every robot then waits one step
  at the window's end, which collides with nobody), so the work of earlier steps carries over;
- a fresh PIBT roll-out of W steps from the robots' running priorities (what windowed PIBT would do).

It is then improved by large neighbourhood search (MAPF-LNS, Li et al. IJCAI 2021; windowed as in the LoRR 2023
winner's PIBT + LNS): pick a delayed robot, take it and the robots nearest to it (or it and random others), drop
their paths and plan them again one by one with a space-time A* around everyone else's (no vertex conflict, no
swap; following and rotations stay legal under :mod:`tirl_phys.rules`); keep the new paths if their summed cost
is lower, else restore.  A robot's window cost is its first arrival time on its goal (with the goal free from
then on: it waits there), or W + its BFS distance to the goal from where the window leaves it; its BFS distance
from its cell is a lower bound, so a neighbourhood that cannot beat its cost is given up early and a plan with
every robot at its bound ends the search.

The search runs a fixed number of LNS iterations per step, not a time limit, so a run is the same on any machine
(the reason LaCAM's figures move with the box's load).  Robots held by a delay wait through the window and are
left out of the neighbourhoods.  Like every planner here, its steps are judged by the env's step rules (a bounce
would be counted; the tests require none).
"""

from __future__ import annotations

import random
import time
from heapq import heappop, heappush

import numpy as np

from ..errors import InputError
from .env import BatchLifelongEnv
from .pibt_core import PibtCore, _actions, _changed, _flat

DEFAULT_WINDOW = 8  # validation seeds 0-7: W = 5 / 8 / 12 / 16 -> 4.02 / 4.07 / 4.01 / 3.95 goals/step (100 iters)
DEFAULT_ITERATIONS = 200  # 100 / 200 / 400 -> 4.07 / 4.15 / 4.19 goals/step at 24 / 56 / 96 ms CPU per step
DEFAULT_NEIGHBOURHOOD = 8  # 6 / 8 / 12 robots -> 4.12 / 4.15 / 4.06 (W = 8)
_SAMPLE = 4  # robots drawn to pick the most delayed of


def window_cost(path: list[int], goal: int, dist: list[int]) -> int:
    """A window path's cost: the first step on the goal, else W + the BFS distance left from its last cell."""
    for t, c in enumerate(path):
        if c == goal:
            return t
    return len(path) - 1 + dist[path[-1]]


def window_astar(
    start: int,
    goal: int,
    dist: list[int],
    window: int,
    occ: list[dict[int, int]],
    paths: list[list[int]],
    nbrs: list[tuple[int, ...]],
) -> tuple[list[int] | None, int]:
    """The cheapest window path (``window`` + 1 cells) from ``start`` around the reservations of the others.

    occ[t]: cell -> robot for t = 0..window (everyone else's paths, ``paths``); a move u -> v from t to t + 1 needs
    v free at t + 1 and no robot coming v -> u (a swap).  The goal ends the search once no one reserves it later
    (the robot waits on it); states are (cell, t) with g = t and f = t + dist (consistent, so the first terminal
    popped is optimal).  Returns (path, cost), or (None, large) when even waiting is impossible.
    """
    free_from = 0
    for t in range(window, -1, -1):
        if goal in occ[t]:
            free_from = t + 1
            break
    span = window + 1
    seen = {start * span}
    heap = [(dist[start], 0, start, None)]  # (f, -t, cell, parent link); deeper first among equal f
    while heap:
        _, negt, u, link = heappop(heap)
        t = -negt
        node = (u, link)
        arrived = u == goal and t >= free_from
        if arrived or t == window:
            path = []
            while node is not None:
                path.append(node[0])
                node = node[1]
            path.reverse()
            path.extend([path[-1]] * (span - len(path)))
            return path, (t if arrived else window + dist[u])
        t1 = t + 1
        here, there = occ[t], occ[t1]
        for v in (u, *nbrs[u]):
            key = v * span + t1
            if key in seen or v in there:
                continue
            if v != u:
                j = here.get(v)
                if j is not None and paths[j][t1] == u:
                    continue  # a swap with robot j
            seen.add(key)
            heappush(heap, (t1 + dist[v], -t1, v, node))
    return None, 1 << 30


class WindowSearch:
    """One window's LNS over a joint plan (paths[i]: window + 1 flat cells, paths[i][0] = cur[i])."""

    def __init__(self, paths, cur, goals, dists, nbrs, width: int, fixed: set[int]) -> None:
        self.paths, self.cur, self.goals, self.dists, self.nbrs, self.width = paths, cur, goals, dists, nbrs, width
        self.window = len(paths[0]) - 1
        self.costs = [window_cost(p, g, d) for p, g, d in zip(paths, goals, dists)]
        self.bound = [d[c] for d, c in zip(dists, cur)]  # no path can beat the BFS distance
        self.free = [i for i in range(len(cur)) if i not in fixed]
        self.occ: list[dict[int, int]] = [{} for _ in range(self.window + 1)]
        for i, p in enumerate(paths):
            self._reserve(i, p)
        self.improved = 0

    def _reserve(self, i: int, path: list[int]) -> None:
        for t, c in enumerate(path):
            self.occ[t][c] = i

    def _release(self, i: int, path: list[int]) -> None:
        for t, c in enumerate(path):
            if self.occ[t].get(c) == i:
                del self.occ[t][c]

    def _neighbourhood(self, it: int, rnd: random.Random, size: int) -> list[int]:
        costs, bound, free, cur, W = self.costs, self.bound, self.free, self.cur, self.width
        drawn = rnd.sample(free, min(len(free), _SAMPLE))  # drawn every iteration: one random stream for both kinds
        if it % 2:
            return rnd.sample(free, min(len(free), size))
        a = max(drawn, key=lambda i: costs[i] - bound[i])  # the most delayed of a few
        ra, ca = divmod(cur[a], W)
        return sorted(free, key=lambda j: abs(cur[j] // W - ra) + abs(cur[j] % W - ca))[:size]

    def run(self, iterations: int, rnd: random.Random, size: int) -> None:
        paths, costs, bound = self.paths, self.costs, self.bound
        for it in range(iterations):
            if not self.free or all(costs[i] == bound[i] for i in self.free):
                return  # every robot at its bound: nothing left to gain
            group = self._neighbourhood(it, rnd, size)
            old = {i: (paths[i], costs[i]) for i in group}
            before = sum(costs[i] for i in group)
            for i in group:
                self._release(i, paths[i])
            rnd.shuffle(group)
            left = sum(bound[i] for i in group)
            spent, ok = 0, True
            for i in group:
                p, c = window_astar(self.cur[i], self.goals[i], self.dists[i], self.window, self.occ, paths, self.nbrs)
                if p is None:
                    ok = False
                    break
                paths[i], costs[i] = p, c
                self._reserve(i, p)
                spent += c
                left -= bound[i]
                if spent + left >= before:  # cannot beat the old paths any more
                    ok = False
                    break
            if ok:
                self.improved += 1
                continue
            for i in group:  # restore the old paths
                if paths[i] is not old[i][0]:
                    self._release(i, paths[i])
            for i, (p, c) in old.items():
                paths[i], costs[i] = p, c
                self._reserve(i, p)


class LnsSolver:
    """Windowed LNS (see the module docstring): window W, I LNS iterations per step, neighbourhoods of K robots."""

    def __init__(
        self,
        window: int = DEFAULT_WINDOW,
        iterations: int = DEFAULT_ITERATIONS,
        neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
        seed: int = 0,
        lacam=None,
    ) -> None:
        if window < 1 or iterations < 0 or neighbourhood < 1:
            raise InputError(f"lns:W:I needs W >= 1 and I >= 0, got W={window}, I={iterations}")
        self.window, self.iterations, self.neighbourhood, self.seed = window, iterations, neighbourhood, seed
        self.name = f"lns:{window}:{iterations}"
        # lacam (a rolling-horizon LacamSolver, or None): also start the window from LaCAM's plan to the goals (its
        # first W steps; deadlock-free where LaCAM finds one within its CPU limit).  Off by default: validation seeds
        # 0-7 4.15 with it and without, at 1.6x the CPU, and LaCAM's time limit makes a run depend on the machine
        self.lacam = lacam
        if lacam:
            self.name = f"lacam-lns:{window}:{iterations}"

    def reset(self, env: BatchLifelongEnv) -> None:
        self.cores = [PibtCore(env.obstacles[b], env.N, self.seed + b) for b in range(env.B)]
        self.plans: list[list[list[int]] | None] = [None] * env.B
        self.rnd = random.Random(self.seed)
        self.replans = 0
        self.improved = 0
        self.warm = 0  # windows started from the last plan (the rest from a PIBT roll-out)
        self.plan_cpu = 0.0
        self.lacam_starts = 0  # windows started from LaCAM's plan
        if self.lacam:
            self.lacam.reset(env)
            self.lacam.cores = self.cores  # its targets and priorities are ours

    @property
    def timeouts(self) -> int:
        """LaCAM replans past their time limit (with ``lacam``)."""
        return self.lacam.timeouts if self.lacam else 0

    def _rollout(self, core, cur: list[int], held: list[bool]) -> list[list[int]]:
        """W PIBT steps from cur with the running priorities (restored afterwards); held robots wait throughout."""
        saved = list(core.prio)
        paths = [[c] for c in cur]
        c = cur
        for _ in range(self.window):
            c = core.step(c, held, age=True)
            for p, v in zip(paths, c):
                p.append(v)
        core.prio[:] = saved
        return paths

    def _window(self, env: BatchLifelongEnv, b: int, core, cur: list[int], held: list[bool]) -> list[list[int]]:
        """The window's initial plan, the cheapest of: LaCAM's (with ``lacam``), the shifted last plan, a PIBT
        roll-out.  While a robot is held only the roll-out (the others may move it later in the window)."""
        starts: list[tuple[str, list[list[int]]]] = []
        if self.lacam and not any(held):
            first = self.lacam._plan(b, env)
            if first is not None:
                full = first + self.lacam.rests[b]  # flat configurations after the current one
                starts.append(("lacam", [[c] + [full[min(t, len(full) - 1)][i] for t in range(self.window)]
                                         for i, c in enumerate(cur)]))  # fmt: skip
        prev = self.plans[b]
        if prev is not None and not any(held) and all(p[1] == c for p, c in zip(prev, cur)):
            starts.append(("warm", [p[1:] + [p[-1]] for p in prev]))
        starts.append(("pibt", self._rollout(core, cur, held)))
        total = [sum(window_cost(p, g, d) for p, g, d in zip(s, core.goal, core.dist)) for _, s in starts]
        kind, paths = starts[min(range(len(starts)), key=total.__getitem__)]  # the first of equals
        self.warm += kind == "warm"
        self.lacam_starts += kind == "lacam"
        return paths

    def act(self, env: BatchLifelongEnv) -> np.ndarray:
        W = env.shape[1]
        out = np.zeros((env.B, env.N), dtype=np.int64)
        for b, core in enumerate(self.cores):
            ch = _changed(env, b, core.goal)
            core.set_goals(ch, env.goals[b, ch])
            cur = _flat(env.positions[b], W)
            core.age(cur)
            held = env.held[b].tolist()
            c0 = time.process_time()
            paths = self._window(env, b, core, cur, held)  # held robots wait through it (see _window)
            fixed = {i for i, h in enumerate(held) if h}
            search = WindowSearch(paths, cur, core.goal, core.dist, core.nbrs, W, fixed)
            search.run(self.iterations, self.rnd, self.neighbourhood)
            self.plan_cpu += time.process_time() - c0
            self.replans += 1
            self.improved += search.improved
            self.plans[b] = paths
            out[b] = _actions(cur, [p[1] for p in paths], W)  # the env judges it by the step rules (bounces)
        return out


__all__ = ["LnsSolver", "WindowSearch", "window_astar", "window_cost"]
