"""Optimal Conflict-Based Search on the sum of costs (Sharon et al.), with the ICBS improvements.

Sum of costs is the standard one: each agent's LAST arrival at its goal (it then waits
there forever).  Conflicts are vertex (two agents on one cell at one time, including an
agent passing over another's goal after that one has arrived) and swap (two agents
exchanging cells between t-1 and t), as :mod:`tirl_phys.rules` bounces them.

Improvements over plain CBS (Boyarski et al., ICBS; Felner et al. and Li et al., CBSH/WDG):

* prioritised conflicts: cardinal before semi-cardinal before non-cardinal, read off each
  agent's multi-valued decision diagram (MDD: the cells it can occupy at each time on
  some optimal path under its constraints);
* bypass: a child with the parent's cost and fewer conflicts gives its path to the
  parent instead of splitting;
* target reasoning: when an agent that already sits on its goal is run into, one branch
  makes it arrive later and the other bars the other agent from that cell for good;
* corridor reasoning (Li et al., "New techniques for pairwise symmetry breaking in MAPF"): two
  agents meeting head-on in a corridor (a chain of cells with two free neighbours each, of
  length k between its end cells e1 and e2) cannot pass each other in it, so one of them goes
  first; instead of a vertex or swap constraint at one time (which lets the search split again
  one step later, k times over), one branch bars the agent heading for e2 from e2 until the
  other could have come through (time ``min(d'(e2) - 1, d_other(e1) + k)``, d' its distance
  around the corridor), and the other branch the reverse;
* a quick unsolvability check: when two agents first conflict, ODrM* (whose search space is
  finite) decides whether the two of them alone can reach their goals; if not, no plan exists;
* an admissible high-level heuristic, evaluated lazily when a node is popped: a weighted
  matching in the graph of agents in cardinal conflict, each edge weighing the extra cost
  that pair needs (WDG; solved by a node-limited two-agent CBS, or a lower bound of it),
  with pathmax from parent to child;
* a low-level space-time A* over (cell, time) whose heuristic also waits out the last
  constraint on the goal, and whose ties are broken by a conflict avoidance table (fewest
  conflicts with the other agents' current paths).
"""

from __future__ import annotations

import itertools
import time
from heapq import heappop, heappush

from ..scenario import Scenario
from .lattice import Lattice
from .odrmstar import solve_odrmstar
from .result import CLOCKS, NoSolution, SearchTimeout, SolveResult, plan_from_cells

NAME = "cbs"
INF = float("inf")
CARDINAL, SEMI, NON = 0, 1, 2


class _Constraints:
    """One agent's constraints (immutable, shared between nodes, hashed by identity).

    vertex: forbidden (cell, t); edge: forbidden moves (u, v, t) (u at t-1, v at t);
    block: (cell, t) forbidden at every time >= t (target reasoning: another agent that has
    arrived there by t stays there for good); after: the agent's last arrival at its goal must
    come after this time (target reasoning's other branch; passing over the goal earlier is fine).
    """

    __slots__ = ("vertex", "edge", "block", "after", "t_max", "goal_t", "blocked")

    def __init__(
        self, vertex=frozenset(), edge=frozenset(), block=frozenset(), goal: int = -1, after: int = -1
    ) -> None:
        self.vertex = vertex
        self.edge = edge
        self.block = block
        self.after = after
        self.blocked: dict[int, int] = {}  # cell -> first forbidden time
        for c, t in block:
            self.blocked[c] = min(t, self.blocked.get(c, t))
        times = [t for _, t in vertex] + [t for _, _, t in edge] + list(self.blocked.values()) + [after]
        self.t_max = max(times, default=0)
        self.goal_t = max([t for c, t in vertex if c == goal] + [after], default=-1)  # must arrive after this

    def add(self, con: tuple, goal: int) -> _Constraints:
        """con: ("v", cell, t), ("e", u, v, t), ("b", cell, t), ("r", cell, t) (range 0..t) or ("l", goal, t)."""
        kind, v, e, b, after = con[0], self.vertex, self.edge, self.block, self.after
        if kind == "v":
            v = v | {con[1:]}
        elif kind == "e":
            e = e | {con[1:]}
        elif kind == "r":  # ("r", cell, t): the cell is forbidden at every time 0..t (a corridor range)
            v = v | {(con[1], s) for s in range(con[2] + 1)}
        elif kind == "l":  # ("l", goal, t): the last arrival at the goal comes after t
            after = max(after, con[2])
        else:
            b = b | {con[1:]}
        return _Constraints(v, e, b, goal, after)

    def forbids(self, cell: int, t: int) -> bool:
        b = self.blocked.get(cell)
        return (b is not None and t >= b) or (cell, t) in self.vertex


class _Node:
    __slots__ = ("paths", "cons", "soc", "conflicts", "h", "evaluated", "depth")

    def __init__(self, paths, cons, depth) -> None:
        self.paths = paths  # list[list[int]]: per agent of the search, flat cells at t = 0..cost
        self.cons = cons  # list[_Constraints], aligned with paths
        self.soc = sum(len(p) - 1 for p in paths)
        self.conflicts = None  # [(class, conflict)], most urgent first
        self.h = 0
        self.evaluated = False
        self.depth = depth


class _CBS:
    def __init__(self, lat: Lattice, deadline: float, clock=time.perf_counter) -> None:
        self.lat = lat
        self.clock = clock
        self.n = len(lat.starts)
        self.deadline = deadline
        self.expanded = 0  # high-level nodes expanded
        self.low_level = 0  # low-level searches
        self.horizon_pad = lat.height * lat.width
        self.cells = lat.height * lat.width
        self.pair_node_limit = 64
        self._mdds: dict = {}
        self._pairs: dict = {}
        self.nbrs = lat.neighbour_table()
        self._corridors()
        self._bfs: dict = {}
        self._solvable: dict = {}  # (agent, agent) -> whether the two alone can reach their goals
        self.scenario = None  # set by solve_cbs: the pair check builds two-agent sub-scenarios of it

    # ------------------------------------------------------------------ corridors
    def _corridors(self) -> None:
        """Chains of cells with exactly two free neighbours: chain_of[cell] (-1 outside), their cells and end cells."""
        deg2 = [len(n) == 3 for n in self.nbrs]  # neighbours() lists the cell itself first (the wait)
        self.chain_of = [-1] * self.cells
        self.chain_cells: list[set[int]] = []
        self.chain_ends: list[tuple[int, ...]] = []
        for c in range(self.cells):
            if not deg2[c] or self.chain_of[c] >= 0:
                continue
            cid, todo, members, ends = len(self.chain_cells), [c], set(), set()
            while todo:
                u = todo.pop()
                if u in members:
                    continue
                members.add(u)
                self.chain_of[u] = cid
                for v in self.nbrs[u][1:]:
                    if deg2[v]:
                        todo.append(v)
                    else:
                        ends.add(v)
            self.chain_cells.append(members)
            self.chain_ends.append(tuple(sorted(ends)))

    def _distances(self, src: int, avoid: int = -1) -> list[float]:
        """BFS distances from ``src`` (lower bounds of any arrival time), around chain ``avoid`` when >= 0."""
        key = (src, avoid)
        d = self._bfs.get(key)
        if d is None:
            bar = self.chain_cells[avoid] if avoid >= 0 else ()
            d = [INF] * self.cells
            d[src] = 0
            frontier = [src]
            while frontier:
                nxt = []
                for u in frontier:
                    for v in self.nbrs[u][1:]:
                        if d[v] == INF and v not in bar:
                            d[v] = d[u] + 1
                            nxt.append(v)
                frontier = nxt
            self._bfs[key] = d
        return d

    def _passage(self, path: list[int], t: int, cid: int) -> tuple[int, int] | None:
        """(entry end, exit end) of the path's pass through chain ``cid`` around time t, or None."""
        chain = self.chain_cells[cid]
        at = lambda s: path[s] if s < len(path) else path[-1]  # noqa: E731
        s = t if at(t) in chain else t - 1
        if s < 0 or at(s) not in chain:
            return None
        back = s
        while back >= 0 and at(back) in chain:
            back -= 1
        fwd = s
        while fwd < len(path) and at(fwd) in chain:
            fwd += 1
        if back < 0 or fwd >= len(path):
            return None  # it starts or ends inside the corridor: not a pass-through
        return at(back), at(fwd)

    def _corridor_branches(self, node: _Node, agents: list[int], conf: tuple) -> tuple | None:
        """The two range constraints of a head-on corridor conflict (see the module docstring), or None."""
        t, kind, a, b, where = conf
        cells = (where,) if kind == "v" else where
        cid = next((self.chain_of[c] for c in cells if self.chain_of[c] >= 0), -1)
        if cid < 0 or len(self.chain_ends[cid]) != 2:
            return None  # not in a corridor, or a dead end / loop
        pa = self._passage(node.paths[a], t, cid)
        pb = self._passage(node.paths[b], t, cid)
        if pa is None or pb is None or pa[0] == pa[1] or pa != pb[::-1]:
            return None  # not both passing through, head-on
        e1, e2 = pa  # a goes e1 -> e2, b goes e2 -> e1
        k = len(self.chain_cells[cid])
        sa, sb = self.lat.starts[agents[a]], self.lat.starts[agents[b]]
        ra = min(self._distances(sa, cid)[e2] - 1, self._distances(sb)[e1] + k)
        rb = min(self._distances(sb, cid)[e1] - 1, self._distances(sa)[e2] + k)
        first = lambda path, c: path.index(c) if c in path else INF  # noqa: E731
        if not (first(node.paths[a], e2) <= ra and first(node.paths[b], e1) <= rb):
            return None  # a branch would not change its agent's path: split the usual way
        return ("r", e2, int(ra)), ("r", e1, int(rb))

    def _check_pair(self, ga: int, gb: int) -> None:
        """NoSolution when agents ga and gb alone cannot both reach their goals (decided by ODrM*, briefly)."""
        key = (min(ga, gb), max(ga, gb))
        if key in self._solvable or self.scenario is None:
            return
        self._check_time()  # the sub-search's set-up (tables for the pair) is not covered by its own budget
        sc = self.scenario
        pair = sc.with_agents(sc.starts[list(key)], sc.goals[list(key)], name=f"{sc.name}-pair")
        budget = min(0.2, max(0.0, (self.deadline - self.clock()) / 10))
        res = solve_odrmstar(pair, time_limit=budget) if budget > 0 else None  # any epsilon proves it
        self._solvable[key] = res is None or res.status != "no_solution"
        if not self._solvable[key]:
            raise NoSolution(f"robots {key[0]} and {key[1]} cannot both reach their goals ({res.reason})")

    def _check_time(self) -> None:
        if self.clock() > self.deadline:
            raise SearchTimeout("time limit reached")

    # ------------------------------------------------------------------ low level
    def plan_agent(self, i: int, cons: _Constraints, others: list) -> list[int] | None:
        """Shortest path of agent i under its constraints, ties broken by fewest conflicts with ``others``.

        Space-time states are coded as one int, ``t * C + cell`` (C = number of cells), so
        that the sets and dicts of the search hash ints rather than tuples.
        """
        self.low_level += 1
        lat = self.lat
        C = self.cells
        start, goal, dist = lat.starts[i], lat.goals[i], lat.dist[i]
        vcon = {t * C + c for c, t in cons.vertex}
        econ = {(t * C + u) * C + v for u, v, t in cons.edge}
        cap = cons.t_max + 1  # beyond the last constraint, (cell, t) and (cell, t') are the same state
        horizon = cons.t_max + self.horizon_pad
        goal_after = cons.goal_t
        blocked = cons.blocked
        if goal in blocked:
            return None  # it could never stay on its goal
        # conflict avoidance table from the other agents' paths
        occ: dict[int, int] = {}
        parked: dict[int, int] = {}  # cell -> time from which an agent sits there for good
        for p in others:
            for t, c in enumerate(p):
                k = t * C + c
                occ[k] = occ.get(k, 0) + 1
            parked[p[-1]] = len(p) - 1
        nbrs = self.nbrs
        tick = itertools.count()
        # entries: (f, conflicts, -t, tiebreak, cell, t, parent entry id)
        # h = max(distance, time left until the goal is free for good): a constraint on the goal
        # at a late time would otherwise make the search sweep every (cell, t) before it
        earliest = goal_after + 1
        heap = [(max(dist[start], earliest), 0, 0, next(tick), start, 0, -1)]
        cells: list[int] = []
        parents: list[int] = []
        closed: set[int] = set()
        best: dict[int, int] = {}
        pops = 0
        while heap:
            _, nc, _, _, cell, t, par = heappop(heap)
            key = (t if t < cap else cap) * C + cell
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
            base = nt * C
            ebase = (t * C + cell) * C + C * C  # edge code of (cell -> v) into time nt, minus v
            capbase = (nt if nt < cap else cap) * C
            for v in nbrs[cell]:
                if base + v in vcon or ebase + v in econ:
                    continue
                bt = blocked.get(v)
                if bt is not None and nt >= bt:
                    continue
                k2 = capbase + v
                if k2 in closed:
                    continue
                c = nc + occ.get(base + v, 0)
                pt = parked.get(v)
                if pt is not None and nt >= pt:
                    c += 1
                if c >= best.get(k2, 1 << 30):
                    continue
                best[k2] = c
                f = nt + dist[v]
                heappush(heap, (f if f > earliest else earliest, c, -nt, next(tick), v, nt, me))
        return None

    def mdd(self, i: int, cons: _Constraints, cost: int) -> list[set[int]]:
        """Cells agent i can occupy at t = 0..cost on some path of length ``cost`` under its constraints."""
        lat = self.lat
        start, goal, dist = lat.starts[i], lat.goals[i], lat.dist[i]
        econ = cons.edge
        nbrs = lat.neighbours
        levels = [{start}]
        for t in range(1, cost + 1):
            left = cost - t
            nxt = set()
            for u in levels[-1]:
                for v in nbrs(u):
                    if dist[v] <= left and not cons.forbids(v, t) and (u, v, t) not in econ:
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

    def _mdd(self, agent: int, cons: _Constraints, cost: int) -> list[set[int]]:
        key = (agent, cons, cost)  # constraint objects are immutable and shared, hashed by identity
        m = self._mdds.get(key)
        if m is None:
            m = self._mdds[key] = self.mdd(agent, cons, cost)
        return m

    def _cardinal_side(self, agent: int, cons: _Constraints, path: list[int], conf: tuple) -> bool:
        """True when every optimal path of the agent (under its constraints) has this conflict."""
        t, kind = conf[0], conf[1]
        cost = len(path) - 1
        if kind == "v":
            if t >= cost:
                return True  # it already sits on its goal: avoiding the conflict means arriving later
            return len(self._mdd(agent, cons, cost)[t]) == 1
        if t > cost:
            return False
        m = self._mdd(agent, cons, cost)
        return len(m[t]) == 1 and len(m[t - 1]) == 1

    def evaluate(self, node: _Node, agents: list[int], wdg: bool) -> None:
        """Classify the node's conflicts (cardinal first) and set its admissible heuristic h.

        h is the weight of a matching in the graph whose edges join agents in a cardinal
        conflict; an edge weighs the extra cost the pair needs to be conflict-free (its
        optimum from a small two-agent CBS, or a proven lower bound of it) with ``wdg``,
        else 1.  Disjoint pairs add up, so a matching never overestimates.
        """
        confs = self.find_conflicts(node.paths)
        ranked = []
        for k, c in enumerate(confs):
            self._check_time()  # a crowded root has hundreds of conflicts, each needing MDDs
            a, b = c[2], c[3]
            sa = self._cardinal_side(agents[a], node.cons[a], node.paths[a], c)
            sb = self._cardinal_side(agents[b], node.cons[b], node.paths[b], c)
            ranked.append((CARDINAL if sa and sb else SEMI if sa or sb else NON, c[0], k, c))
        ranked.sort()
        node.conflicts = [(cls, c) for cls, _, _, c in ranked]
        pairs: dict[tuple[int, int], int] = {}
        for cls, c in node.conflicts:
            if cls != CARDINAL:
                break
            pairs.setdefault((c[2], c[3]), 1)
        if wdg:
            for a, b in pairs:
                self._check_time()
                pairs[(a, b)] = self._pair_delta(node, agents, a, b)
        used: set[int] = set()
        h = 0
        for (a, b), w in sorted(pairs.items(), key=lambda kv: -kv[1]):
            if a not in used and b not in used:
                used.update((a, b))
                h += w
        node.h = h
        node.evaluated = True

    def _pair_delta(self, node: _Node, agents: list[int], a: int, b: int) -> float:
        """Extra cost agents a and b (search-local indices) need to get out of each other's way."""
        ga, gb = agents[a], agents[b]
        ca, cb = node.cons[a], node.cons[b]
        key = (ga, gb, ca, cb)
        d = self._pairs.get(key)
        if d is None:
            pa, pb = node.paths[a], node.paths[b]
            best = self.search([ga, gb], [ca, cb], [pa, pb], node_limit=self.pair_node_limit, wdg=False)
            d = self._pairs[key] = best - (len(pa) - 1) - (len(pb) - 1)
        return d

    # ------------------------------------------------------------------ high level
    def child(self, node: _Node, agents: list[int], k: int, con: tuple) -> _Node | None:
        cons = list(node.cons)
        cons[k] = cons[k].add(con, self.lat.goals[agents[k]])
        others = node.paths[:k] + node.paths[k + 1 :]
        path = self.plan_agent(agents[k], cons[k], others)
        if path is None:
            return None
        paths = list(node.paths)
        paths[k] = path
        return _Node(paths, cons, node.depth + 1)

    def search(self, agents: list[int], cons: list, paths: list, node_limit: int | None = None, wdg: bool = True):
        """Best-first search of the constraint tree over ``agents`` from the given root.

        Returns the conflict-free paths; with ``node_limit``, returns the optimal sum of costs,
        or a lower bound of it (the least f left open) once that many nodes are expanded
        (inf when the branch is infeasible).
        """
        root = _Node(paths, cons, 0)
        tick = itertools.count()
        heap = [(root.soc, 0, 0, next(tick), root)]
        expanded = 0
        while heap:
            self._check_time()
            f, _, _, _, node = heappop(heap)
            if not node.evaluated:
                self.evaluate(node, agents, wdg)
                if not node.conflicts:
                    return node.paths if node_limit is None else node.soc
                f2 = max(f, node.soc + node.h)
                if f2 > f:
                    if f2 < INF:
                        heappush(heap, (f2, len(node.conflicts), -node.depth, next(tick), node))
                    continue
            if not node.conflicts:
                return node.paths if node_limit is None else node.soc
            if node_limit is not None and expanded >= node_limit:
                return f
            expanded += 1
            if node_limit is None:
                self.expanded += 1
            while True:
                cls, conf = node.conflicts[0]
                t, kind, a, b, where = conf
                if node_limit is None:
                    self._check_pair(agents[a], agents[b])
                corridor = self._corridor_branches(node, agents, conf)
                if corridor is not None:
                    ca, cb = corridor
                elif kind == "v":
                    ca, cb = ("v", where, t), ("v", where, t)
                    # target reasoning: when one agent already sits on its goal, either its last
                    # arrival there comes after t, or it has arrived for good by t and the other
                    # agent may never enter that cell again (a plain vertex constraint would let
                    # the other agent come one step later, and split again, and again).  The first
                    # branch constrains the arrival only: barring the goal at t itself would drop
                    # the plans in which the agent passes over its goal at t and settles later.
                    goal_a = self.lat.goals[agents[a]]
                    goal_b = self.lat.goals[agents[b]]
                    if where == goal_a and t >= len(node.paths[a]) - 1:
                        ca, cb = ("l", where, t), ("b", where, t)
                    elif where == goal_b and t >= len(node.paths[b]) - 1:
                        ca, cb = ("b", where, t), ("l", where, t)
                else:
                    u, v = where
                    ca, cb = ("e", u, v, t), ("e", v, u, t)
                kids = []
                bypassed = False
                for k, con in ((a, ca), (b, cb)):
                    kid = self.child(node, agents, k, con)
                    if kid is None:
                        continue
                    if cls != CARDINAL and kid.soc == node.soc:
                        self.evaluate(kid, agents, wdg)
                        if len(kid.conflicts) < len(node.conflicts):
                            # bypass: the parent adopts the path; its constraints stay valid
                            node.paths[k] = kid.paths[k]
                            self.evaluate(node, agents, wdg)
                            bypassed = True
                            break
                    kids.append(kid)
                if not bypassed:
                    break
                if not node.conflicts:
                    return node.paths if node_limit is None else node.soc
                self._check_time()
            for kid in kids:
                # A child's solutions are a subset of its parent's, so the parent's f bounds it
                # too (pathmax).  Unevaluated children are evaluated, and re-queued, when popped.
                pri = max(f, kid.soc + kid.h)
                if pri >= INF:
                    continue
                heappush(heap, (pri, len(kid.conflicts) if kid.evaluated else 1 << 20, -kid.depth, next(tick), kid))
        if node_limit is not None:
            return INF
        raise NoSolution("every constraint branch is infeasible")

    def solve(self) -> list[tuple[int, ...]]:
        n = self.n
        agents = list(range(n))
        cons = [_Constraints(goal=self.lat.goals[i]) for i in agents]
        paths: list = []
        for i in agents:
            path = self.plan_agent(i, cons[i], paths)
            if path is None:
                raise NoSolution(f"agent {i} cannot reach its goal")
            paths.append(path)
        return self._padded(self.search(agents, cons, paths))

    @staticmethod
    def _padded(paths: list) -> list[tuple[int, ...]]:
        T = max(len(p) for p in paths)
        return [tuple(p[t] if t < len(p) else p[-1] for p in paths) for t in range(T)]


def solve_cbs(scenario: Scenario, time_limit: float = 10.0, clock: str = "wall") -> SolveResult:
    """Optimal sum-of-costs plan by CBS; timeouts and failures come back as a status, never an exception.

    ``clock``: "wall" or "cpu" seconds for the limit, as in :func:`~.odrmstar.solve_odrmstar`.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    now = CLOCKS[clock]
    deadline = now() + time_limit  # the limit covers the set-up too (the lattice and its distance tables)
    lat = Lattice.build(scenario)
    cbs = _CBS(lat, deadline, now)
    cbs.scenario = scenario
    info = {"time_limit": float(time_limit)}
    status, reason, cells = "solved", "solved", None
    try:
        cells = cbs.solve()
    except SearchTimeout as exc:
        status, reason = "timeout", str(exc)
    except NoSolution as exc:
        status, reason = "no_solution", str(exc)
    el, cpu = time.perf_counter() - t0, time.process_time() - c0
    if cells is None:
        if status == "timeout":
            reason = f"{reason} after {el:.2f} s" + (f" ({cpu:.2f} s CPU)" if clock == "cpu" else "")
        return SolveResult(None, status, reason, el, cbs.expanded, NAME, cpu=cpu)
    plan = plan_from_cells(cells, lat.width, NAME, info)
    cost = float(plan.sum_of_costs())
    plan.info.update(cost=cost, expanded=cbs.expanded, low_level=cbs.low_level, elapsed=el, cpu=cpu)
    return SolveResult(plan, "solved", "solved", el, cbs.expanded, NAME, cost, cpu)
