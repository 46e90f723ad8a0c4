"""Optimal Conflict-Based Search on the sum of costs (Sharon et al.), with the ICBS improvements.

Sum of costs is the standard one: each agent's LAST arrival at its goal (it then waits
there forever).  Conflicts are vertex (two agents on one cell at one time, including an
agent passing over another's goal after that one has arrived) and swap (two agents
exchanging cells between t-1 and t), as :mod:`tirl_phys.rules` bounces them.

Improvements over plain CBS (Boyarski et al., ICBS; Felner et al., CG heuristic):

* prioritised conflicts: cardinal before semi-cardinal before non-cardinal, read off each
  agent's multi-valued decision diagram (MDD: the cells it can occupy at each time on
  some optimal path under its constraints);
* bypass: a child with the parent's cost and fewer conflicts gives its path to the
  parent instead of splitting;
* an admissible high-level heuristic: a matching in the cardinal-conflict graph (every
  cardinal conflict costs one of its two agents at least one step), evaluated lazily;
* a low-level space-time A* over (cell, time) whose ties are broken by a conflict
  avoidance table (fewest conflicts with the other agents' current paths).
"""

from __future__ import annotations

import itertools
import time
from heapq import heappop, heappush

from ..scenario import Scenario
from .lattice import Lattice
from .result import NoSolution, SearchTimeout, SolveResult, plan_from_cells

NAME = "cbs"
CARDINAL, SEMI, NON = 0, 1, 2


class _Constraints:
    """One agent's constraints: forbidden (cell, t) and forbidden moves (u, v, t) (u at t-1, v at t)."""

    __slots__ = ("vertex", "edge", "t_max", "goal_t")

    def __init__(self, vertex=frozenset(), edge=frozenset(), goal: int = -1) -> None:
        self.vertex = vertex
        self.edge = edge
        self.t_max = max([t for _, t in vertex] + [t for _, _, t in edge], default=0)
        self.goal_t = max([t for c, t in vertex if c == goal], default=-1)  # must arrive after this

    def add(self, con: tuple, goal: int) -> _Constraints:
        if len(con) == 2:
            return _Constraints(self.vertex | {con}, self.edge, goal)
        return _Constraints(self.vertex, self.edge | {con}, goal)


class _Node:
    __slots__ = ("paths", "cons", "soc", "mdds", "conflicts", "h", "evaluated", "depth")

    def __init__(self, paths, cons, mdds, depth) -> None:
        self.paths = paths  # list[list[int]]: per agent, flat cells at t = 0..cost
        self.cons = cons  # list[_Constraints]
        self.soc = sum(len(p) - 1 for p in paths)
        self.mdds = mdds  # list[list[set] | None], per agent, valid for its constraints and cost
        self.conflicts = None
        self.h = 0
        self.evaluated = False
        self.depth = depth


class _CBS:
    def __init__(self, lat: Lattice, deadline: float) -> None:
        self.lat = lat
        self.n = len(lat.starts)
        self.deadline = deadline
        self.expanded = 0  # high-level nodes expanded
        self.low_level = 0  # low-level searches
        self.horizon_pad = lat.height * lat.width

    def _check_time(self) -> None:
        if time.perf_counter() > self.deadline:
            raise SearchTimeout("time limit reached")

    # ------------------------------------------------------------------ low level
    def plan_agent(self, i: int, cons: _Constraints, paths: list) -> list[int] | None:
        """Shortest path of agent i under its constraints, ties broken by fewest conflicts with ``paths``."""
        self.low_level += 1
        lat = self.lat
        start, goal, dist = lat.starts[i], lat.goals[i], lat.dist[i]
        vcon, econ = cons.vertex, cons.edge
        cap = cons.t_max + 1  # beyond the last constraint, (cell, t) and (cell, t') are the same state
        horizon = cons.t_max + self.horizon_pad
        goal_after = cons.goal_t
        # conflict avoidance table from the other agents' paths
        occ: dict[tuple[int, int], int] = {}
        parked: dict[int, int] = {}  # cell -> time from which an agent sits there for good
        for j, p in enumerate(paths):
            if j == i or p is None:
                continue
            for t, c in enumerate(p):
                occ[(c, t)] = occ.get((c, t), 0) + 1
            parked[p[-1]] = len(p) - 1
        nbrs = lat.neighbours
        tick = itertools.count()
        # entries: (f, conflicts, -t, tiebreak, cell, t, parent entry id)
        heap = [(dist[start], 0, 0, next(tick), start, 0, -1)]
        cells: list[int] = []
        parents: list[int] = []
        closed: set[tuple[int, int]] = set()
        best: dict[tuple[int, int], int] = {}
        pops = 0
        while heap:
            _, nc, negt, _, cell, t, par = heappop(heap)
            key = (cell, t if t < cap else cap)
            if key in closed:
                continue
            closed.add(key)
            me = len(cells)
            cells.append(cell)
            parents.append(par)
            if cell == goal and t > goal_after:
                out = []
                k = me
                while k >= 0:
                    out.append(cells[k])
                    k = parents[k]
                return out[::-1]
            pops += 1
            if not pops & 1023:
                self._check_time()
            nt = t + 1
            if nt > horizon:
                continue
            for v in nbrs(cell):
                if (v, nt) in vcon or (cell, v, nt) in econ:
                    continue
                k2 = (v, nt if nt < cap else cap)
                if k2 in closed:
                    continue
                c = nc + occ.get((v, nt), 0)
                pt = parked.get(v)
                if pt is not None and nt >= pt:
                    c += 1
                if c >= best.get(k2, 1 << 30):
                    continue
                best[k2] = c
                heappush(heap, (nt + dist[v], c, -nt, next(tick), v, nt, me))
        return None

    def mdd(self, i: int, cons: _Constraints, cost: int) -> list[set[int]]:
        """Cells agent i can occupy at t = 0..cost on some path of length ``cost`` under its constraints."""
        lat = self.lat
        start, goal, dist = lat.starts[i], lat.goals[i], lat.dist[i]
        vcon, econ = cons.vertex, cons.edge
        nbrs = lat.neighbours
        levels = [{start}]
        for t in range(1, cost + 1):
            left = cost - t
            nxt = set()
            for u in levels[-1]:
                for v in nbrs(u):
                    if dist[v] <= left and (v, t) not in vcon and (u, v, t) not in econ:
                        nxt.add(v)
            levels.append(nxt)
        levels[cost] &= {goal}
        for t in range(cost - 1, -1, -1):
            after = levels[t + 1]
            levels[t] = {u for u in levels[t] if any(v in after and (u, v, t + 1) not in econ for v in nbrs(u))}
        return levels

    # ------------------------------------------------------------------ conflicts
    def find_conflicts(self, paths: list) -> list[tuple]:
        """All conflicts as (t, kind, a, b, cell_or_move); kind "v" (a and b at cell at t) or "e" (a: u->v, b: v->u)."""
        T = max(len(p) for p in paths)
        out = []
        prev: dict[int, int] | None = None
        for t in range(T):
            here: dict[int, int] = {}
            for a, p in enumerate(paths):
                c = p[t] if t < len(p) else p[-1]
                b = here.get(c)
                if b is None:
                    here[c] = a
                else:
                    out.append((t, "v", b, a, c))
            if prev is not None:
                for a, p in enumerate(paths):
                    if t >= len(p):
                        continue
                    u, v = p[t - 1], p[t]
                    if u == v:
                        continue
                    b = prev.get(v)
                    if b is not None and b > a:
                        q = paths[b]
                        if t < len(q) and q[t] == u:
                            out.append((t, "e", a, b, (u, v)))
            prev = here
        return out

    def _mdd_of(self, node: _Node, a: int) -> list[set[int]]:
        m = node.mdds[a]
        if m is None:
            m = node.mdds[a] = self.mdd(a, node.cons[a], len(node.paths[a]) - 1)
        return m

    def _cardinal_side(self, node: _Node, a: int, conf: tuple) -> bool:
        """True when every optimal path of agent a (under its constraints) has this conflict."""
        t, kind = conf[0], conf[1]
        cost = len(node.paths[a]) - 1
        if kind == "v":
            if t >= cost:
                return True  # a already sits on its goal: avoiding it means arriving later
            m = self._mdd_of(node, a)
            return len(m[t]) == 1
        if t > cost:
            return False
        m = self._mdd_of(node, a)
        return len(m[t]) == 1 and len(m[t - 1]) == 1

    def classify(self, node: _Node, conf: tuple) -> int:
        sa = self._cardinal_side(node, conf[2], conf)
        sb = self._cardinal_side(node, conf[3], conf)
        return CARDINAL if sa and sb else SEMI if sa or sb else NON

    def evaluate(self, node: _Node) -> None:
        """Conflicts of the node, each classified; h = size of a matching in the cardinal-conflict graph."""
        confs = self.find_conflicts(node.paths)
        ranked = sorted(((self.classify(node, c), c[0], k, c) for k, c in enumerate(confs)))
        node.conflicts = [(cls, c) for cls, _, _, c in ranked]
        used: set[int] = set()
        h = 0
        for cls, c in node.conflicts:
            if cls != CARDINAL:
                break
            a, b = c[2], c[3]
            if a not in used and b not in used:
                used.update((a, b))
                h += 1
        node.h = h
        node.evaluated = True

    # ------------------------------------------------------------------ high level
    def child(self, node: _Node, a: int, con: tuple) -> _Node | None:
        cons = list(node.cons)
        cons[a] = cons[a].add(con, self.lat.goals[a])
        path = self.plan_agent(a, cons[a], node.paths)
        if path is None:
            return None
        paths = list(node.paths)
        paths[a] = path
        mdds = list(node.mdds)
        mdds[a] = None
        return _Node(paths, cons, mdds, node.depth + 1)

    def solve(self) -> list[list[int]]:
        n = self.n
        cons0 = [_Constraints(goal=self.lat.goals[i]) for i in range(n)]
        paths: list = [None] * n
        for i in range(n):
            paths[i] = self.plan_agent(i, cons0[i], paths)
        root = _Node(paths, cons0, [None] * n, 0)
        tick = itertools.count()
        heap = [(root.soc, 0, 0, next(tick), root)]
        while heap:
            self._check_time()
            f, _, _, _, node = heappop(heap)
            if not node.evaluated:
                self.evaluate(node)
                if not node.conflicts:
                    return self._padded(node.paths)
                if node.soc + node.h > f:
                    heappush(heap, (node.soc + node.h, len(node.conflicts), -node.depth, next(tick), node))
                    continue
            if not node.conflicts:
                return self._padded(node.paths)
            self.expanded += 1
            while True:
                cls, conf = node.conflicts[0]
                t, kind, a, b, where = conf
                if kind == "v":
                    ca, cb = (where, t), (where, t)
                else:
                    u, v = where
                    ca, cb = (u, v, t), (v, u, t)
                kids = []
                bypassed = False
                for agent, con in ((a, ca), (b, cb)):
                    kid = self.child(node, agent, con)
                    if kid is None:
                        continue
                    if cls != CARDINAL and kid.soc == node.soc:
                        self.evaluate(kid)
                        if len(kid.conflicts) < len(node.conflicts):
                            # bypass: the parent adopts the path; its constraints and MDDs stay valid
                            node.paths[agent] = kid.paths[agent]
                            self.evaluate(node)
                            bypassed = True
                            break
                    kids.append(kid)
                if not bypassed:
                    break
                if not node.conflicts:
                    return self._padded(node.paths)
                self._check_time()
            for kid in kids:
                # unevaluated children enter with h = 0 and are evaluated (and re-queued) when popped
                pri = kid.soc + kid.h
                heappush(heap, (pri, len(kid.conflicts) if kid.evaluated else 1 << 20, -kid.depth, next(tick), kid))
        raise NoSolution("every constraint branch is infeasible")

    @staticmethod
    def _padded(paths: list) -> list[tuple[int, ...]]:
        T = max(len(p) for p in paths)
        return [tuple(p[t] if t < len(p) else p[-1] for p in paths) for t in range(T)]


def solve_cbs(scenario: Scenario, time_limit: float = 10.0) -> SolveResult:
    """Optimal sum-of-costs plan by CBS; timeouts and failures come back as a status, never an exception."""
    t0 = time.perf_counter()
    lat = Lattice.build(scenario)
    cbs = _CBS(lat, t0 + time_limit)
    info = {"time_limit": float(time_limit)}
    try:
        cells = cbs.solve()
    except SearchTimeout as exc:
        el = time.perf_counter() - t0
        return SolveResult(None, "timeout", f"{exc} after {el:.2f} s", el, cbs.expanded, NAME)
    except NoSolution as exc:
        el = time.perf_counter() - t0
        return SolveResult(None, "no_solution", str(exc), el, cbs.expanded, NAME)
    el = time.perf_counter() - t0
    plan = plan_from_cells(cells, lat.width, NAME, info)
    cost = float(plan.sum_of_costs())
    plan.info.update(cost=cost, expanded=cbs.expanded, low_level=cbs.low_level, elapsed=el)
    return SolveResult(plan, "solved", "solved", el, cbs.expanded, NAME, cost)
