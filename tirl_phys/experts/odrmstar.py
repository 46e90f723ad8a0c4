"""ODrM*: recursive M* with operator decomposition, inflated by eps (Wagner & Choset; Ferner et al.).

The search runs over joint configurations (no time axis).  Costs: every move and every
wait costs 1, except a wait ON the agent's goal, which is free (every time, also after
leaving and returning).  A vertex's collision set (disjoint groups of global robot ids
that were seen to collide downstream) decides how it is expanded:

* empty: one successor, every robot follows its individually optimal policy;
* disjoint groups, none holding all of this planner's robots: still one successor, each
  group steps along the cached optimal path of a sub-planner for exactly its robots
  (recursive M*, sub-planners keyed by robot ids and shared across the whole call);
* one group with all of this planner's robots: operator decomposition, one robot at a
  time (5 options) through intermediate vertices; conflicts on an intermediate vertex are
  checked only against robots already assigned.

Collisions found while expanding a vertex are merged into its collision set and
back-propagated to all its predecessors; a vertex whose set grows is reopened.  The
heuristic is eps * sum of individual distances, except on the vertices of a traced
(cached) path, which get their exact, uninflated cost-to-go: later searches of the same
sub-planner run straight into a cached path instead of re-exploring around it (the
detail that makes a Python port usable at 64 robots, see README "Experts").

Conflicts are vertex (two robots on one cell) and swap (two robots exchanging cells);
following into a cell vacated in the same step and rotations are allowed, exactly as
:mod:`tirl_phys.rules` resolves a joint move without bounces.
"""

from __future__ import annotations

import gc
import itertools
import time
from heapq import heappop, heappush
from operator import and_ as _both
from operator import eq

from ..scenario import Scenario
from .lattice import Lattice
from .result import CLOCKS, NoSolution, SearchTimeout, SolveResult, plan_from_cells

INF = float("inf")
NAME = "odrmstar"


def merge_colsets(add: tuple, into: tuple) -> tuple:
    """Union of two collision sets (tuples of disjoint frozensets of robot ids).

    Overlapping groups are fused.  Returns ``into`` itself (the same object) when ``add``
    brings nothing new: callers test growth by identity.
    """
    if not add:
        return into
    if not into:
        return add
    for e in add:
        for f in into:
            if e <= f:
                break
        else:
            break  # e is not covered: the set grows
    else:
        return into
    groups = list(into)
    for e in add:
        fused = e
        keep = []
        for f in groups:
            if f & fused:
                fused = fused | f
            else:
                keep.append(f)
        keep.append(fused)
        groups = keep
    return tuple(groups)


def _covered(cs: tuple, by: tuple) -> bool:
    """Every group of ``cs`` lies inside some group of ``by``."""
    for e in cs:
        for f in by:
            if e <= f:
                break
        else:
            return False
    return True


class _Vertex:
    """One joint configuration (standard) or partially assigned step (intermediate) of one planner."""

    __slots__ = (
        "key",  # standard: tuple of flat cells; intermediate: (root standard vertex, assigned next cells)
        "inter",  # True for an operator-decomposition intermediate vertex
        "hs",  # uninflated heuristic: sum of individual distances
        "h",  # heuristic used in f: eps * hs, or the exact cost-to-go once on a traced path
        "cost",  # g of the current search
        "colset",  # collision set: tuple of disjoint frozensets of global robot ids (persists)
        "gen_set",  # the collision set that generated this vertex in the current search
        "back_ptr",
        "preds",  # predecessors in the current search (targets of back-propagation)
        "forward",  # key of the next standard vertex on a traced path to the goal (its own key at the goal)
        "open",
        "closed",
        "search",  # id of the search that last reset the per-search fields
    )

    def __init__(self, key, inter: bool, hs: int, h: float) -> None:
        self.key = key
        self.inter = inter
        self.hs = hs
        self.h = h
        self.cost = INF
        self.colset = ()
        self.gen_set = ()
        self.back_ptr = None
        self.preds = None
        self.forward = None
        self.open = False
        self.closed = False
        self.search = 0


# Freeing the search graph costs about 0.3 microseconds of CPU per vertex; the deadline
# check keeps that much in reserve (scaled by how much slower than CPU time the wall clock
# runs on a shared machine) so that a timeout returns close to the limit.
_FREE_CPU_SECONDS_PER_VERTEX = 0.4e-6


class _Restart(Exception):
    """The first attempt used its expansion budget: start over with the other tie-breaking."""


class _Context:
    """State shared by the top-level planner and all its sub-planners during one call."""

    def __init__(
        self,
        lattice: Lattice,
        eps: float,
        deadline: float,
        max_vertices: int,
        clock=time.perf_counter,
        max_expansions: float = INF,
        newest_first: bool = False,
    ) -> None:
        self.lattice = lattice
        self.clock = clock
        self.max_expansions = max_expansions
        self.newest_first = newest_first
        self._t0 = (time.perf_counter(), time.process_time())
        self.eps = float(eps)
        self.deadline = deadline
        self.max_vertices = max_vertices
        self.vertices = 0
        self.expanded = 0
        self.planners: dict[frozenset, _Planner] = {}

    def planner(self, ids: frozenset) -> _Planner:
        p = self.planners.get(ids)
        if p is None:
            p = self.planners[ids] = _Planner(self, tuple(sorted(ids)))
        return p

    def check(self) -> None:
        if self.expanded >= self.max_expansions:
            raise _Restart
        reserve = _FREE_CPU_SECONDS_PER_VERTEX * self.vertices
        if self.clock is time.perf_counter:
            wall, cpu = time.perf_counter() - self._t0[0], time.process_time() - self._t0[1]
            reserve *= max(1.0, wall / max(cpu, 1e-3))
        if self.clock() > self.deadline - reserve:
            raise SearchTimeout("time limit reached")


class _Planner:
    """M* over the joint configurations of one robot subset (global ids ``ids``)."""

    def __init__(self, ctx: _Context, ids: tuple[int, ...]) -> None:
        lat = ctx.lattice
        self.ctx = ctx
        self.ids = ids
        self.n = len(ids)
        self.full = frozenset(ids)
        self.goal = tuple(lat.goals[i] for i in ids)
        self.dist = [lat.dist[i] for i in ids]
        self.policy = [lat.policy[i] for i in ids]
        self.eps = ctx.eps
        self.graph: dict = {}
        self.search = 0
        self._groups: dict[frozenset, tuple[tuple[int, ...], _Planner]] = {}
        # equal (f, h): oldest first, or newest first in the restart (see solve_odrmstar)
        self._tick = itertools.count(0, -1) if ctx.newest_first else itertools.count()
        self._pos = {g: k for k, g in enumerate(ids)}
        self._nbrs = ctx.lattice._nbrs

    # ------------------------------------------------------------------ public
    def path(self, start: tuple[int, ...]) -> list[tuple[int, ...]]:
        """Joint states from ``start`` to the goal (both included)."""
        self._find(start)
        graph = self.graph
        v = graph[start]
        out = [v.key]
        while v.forward != v.key:
            v = graph[v.forward]
            out.append(v.key)
        return out

    def step(self, start: tuple[int, ...]) -> tuple[int, ...]:
        """The next joint state from ``start`` on this planner's (cached) path to the goal."""
        v = self.graph.get(start)
        if v is None or v.forward is None:
            self._find(start)
            v = self.graph[start]
        return v.forward

    # ------------------------------------------------------------------ search
    def _new(self, key, inter: bool, hs: int) -> _Vertex:
        ctx = self.ctx
        ctx.vertices += 1
        if ctx.vertices > ctx.max_vertices:
            raise SearchTimeout(f"vertex budget of {ctx.max_vertices} exhausted")
        v = _Vertex(key, inter, hs, self.eps * hs)
        self.graph[key] = v
        return v

    @staticmethod
    def _reset(v: _Vertex, sid: int) -> None:
        v.search = sid
        v.cost = INF
        v.gen_set = ()
        v.back_ptr = None
        v.preds = None
        v.open = False
        v.closed = False

    def _find(self, start: tuple[int, ...]) -> None:
        """A* from ``start`` until a vertex with a known way to the goal is popped; then trace it."""
        ctx = self.ctx
        self.search += 1
        sid = self.search
        v = self.graph.get(start)
        if v is None:
            v = self._new(start, False, sum(map(list.__getitem__, self.dist, start)))
        self._reset(v, sid)
        v.cost = 0
        v.open = True
        heap = [(v.h, v.h, next(self._tick), v)]
        goal = self.goal
        full = (self.full,)
        n = self.n
        while heap:
            v = heappop(heap)[3]
            if v.closed:
                continue
            v.open = False
            if v.forward is None and not v.inter and v.key == goal:
                v.forward = goal
                v.h = 0.0
            if v.forward is not None:
                self._trace(v)
                return
            ctx.expanded += 1
            if not ctx.expanded & 31:
                ctx.check()
            if v.inter:
                self._expand_od(v, heap, sid)
                continue
            cs = v.colset
            gs = v.gen_set
            # A vertex generated by sub-planner steps keeps following them while its own
            # collision set is covered by theirs: the cached joint path already avoids the
            # collision, and falling back to individual policies would only re-find it.
            if gs and gs != full and _covered(cs, gs):
                cs = gs
            if len(cs) == 1 and len(cs[0]) == n:
                self._expand_od(v, heap, sid)
            else:
                self._expand_step(v, cs, heap, sid)
        raise NoSolution(f"robots {list(self.ids)} cannot all reach their goals")

    def _trace(self, end: _Vertex) -> None:
        """Set forward pointers and exact (uninflated) cost-to-go back from ``end`` to the search start."""
        # Forward pointers are keys, not vertices, so that the search graph has no reference
        # cycles and is freed by reference counting (the solver runs with the cyclic GC off).
        nxt = end.forward if end.inter else end.key
        v = end
        while v.back_ptr is not None:
            p = v.back_ptr
            p.h = v.h + (v.cost - p.cost)
            p.forward = nxt
            if not p.inter:
                nxt = p.key
            v = p

    def _expand_step(self, v: _Vertex, cs: tuple, heap, sid: int) -> None:
        """The single M* successor: policies for free robots, sub-planner steps for each collision group."""
        v.closed = True
        key = v.key
        nxt = list(map(list.__getitem__, self.policy, key))
        for e in cs:
            grp = self._groups.get(e)
            if grp is None:
                loc = tuple(sorted(self._pos[g] for g in e))
                grp = self._groups[e] = (loc, self.ctx.planner(e))
            loc, sub = grp
            for k, c in zip(loc, sub.step(tuple([key[k] for k in loc]))):
                nxt[k] = c
        nxt = tuple(nxt)
        found = self._collisions(key, nxt)
        if found:
            self._back_prop(v, found, heap)
            return
        u = self.graph.get(nxt)
        if u is None:
            u = self._new(nxt, False, sum(map(list.__getitem__, self.dist, nxt)))
        if u.search != sid:
            self._reset(u, sid)
        if u.preds is None:
            u.preds = [v]
        elif u.preds[-1] is not v:
            u.preds.append(v)
        if not u.closed:
            # free waits on the goal: robots that stay on their goal cost nothing
            goal = self.goal
            c = v.cost + self.n - sum(map(_both, map(eq, key, goal), map(eq, nxt, goal)))
            if c < u.cost:
                u.cost = c
                u.back_ptr = v
                u.gen_set = cs
                u.open = True
                heappush(heap, (c + u.h, u.h, next(self._tick), u))
        if u.colset:
            self._back_prop(v, u.colset, heap)

    def _expand_od(self, v: _Vertex, heap, sid: int) -> None:
        """Operator decomposition: assign the next robot's move (wait or a free 4-neighbour)."""
        v.closed = True
        if v.inter:
            root, moved = v.key
            base = root.key
        else:
            root, base, moved = v, v.key, ()
        k = len(moved)
        cur = base[k]
        last = k + 1 == self.n
        dk = self.dist[k]
        hs0 = v.hs - dk[cur]
        wait_cost = 0 if cur == self.goal[k] else 1
        # conflicts with the robots already assigned: a vertex conflict is a cell in `moved`;
        # a swap is the one assigned robot that moves into our cell, coming from `swap_from`
        swap_from = base[moved.index(cur)] if cur in moved else -1
        graph = self.graph
        tick = self._tick
        full = (self.full,)
        g0 = v.cost
        eps = self.eps
        nb = self._nbrs.get(cur)
        if nb is None:
            nb = self._nbrs[cur] = self.ctx.lattice.neighbours(cur)
        for p in nb:
            if p == swap_from or p in moved:
                continue
            nm = moved + (p,)
            ukey = nm if last else (root, nm)  # the root vertex stands for its key: hashed by identity
            u = graph.get(ukey)
            if u is None:
                hs = hs0 + dk[p]
                self.ctx.vertices += 1
                u = graph[ukey] = _Vertex(ukey, not last, hs, eps * hs)
            if u.search != sid:
                self._reset(u, sid)
            elif u.closed:
                continue
            c = g0 + (wait_cost if p == cur else 1)
            if c < u.cost:
                u.cost = c
                u.back_ptr = v
                u.gen_set = full
                u.open = True
                heappush(heap, (c + u.h, u.h, next(tick), u))
        if self.ctx.vertices > self.ctx.max_vertices:
            raise SearchTimeout(f"vertex budget of {self.ctx.max_vertices} exhausted")
        # Collisions met here need no back-propagation: the root of this decomposition
        # already couples all of the planner's robots.

    def _collisions(self, old: tuple, new: tuple) -> tuple:
        """Collision set of the joint move old -> new (vertex and swap conflicts), () when free."""
        n = self.n
        if len(set(new)) == n:
            # where = old cell -> new cell; a robot i swaps iff the robot that stood on new[i]
            # goes to old[i] (counting stays, which trivially satisfy it)
            where = dict(zip(old, new))
            if sum(map(eq, map(where.get, new), old)) == sum(map(eq, old, new)):
                return ()
        ids = self.ids
        found: tuple = ()
        first: dict[int, int] = {}
        for k, c in enumerate(new):
            j = first.get(c)
            if j is None:
                first[c] = k
            else:
                found = merge_colsets((frozenset((ids[j], ids[k])),), found)
        at = {c: k for k, c in enumerate(old)}
        for k in range(n):
            a, b = old[k], new[k]
            if a != b:
                j = at.get(b)
                if j is not None and j > k and new[j] == a:
                    found = merge_colsets((frozenset((ids[j], ids[k])),), found)
        return found

    def _back_prop(self, v: _Vertex, cs: tuple, heap) -> None:
        """Merge ``cs`` into v's collision set and, where it grows, reopen and pass it on to predecessors."""
        todo = [(v, cs)]
        tick = self._tick
        while todo:
            x, c = todo.pop()
            new = merge_colsets(c, x.colset)
            if new is x.colset:
                continue
            x.colset = new
            x.closed = False
            if not x.open:
                x.open = True
                heappush(heap, (x.cost + x.h, x.h, next(tick), x))
            if x.preds:
                todo.extend((p, new) for p in x.preds)


# The run time of hard instances is heavy-tailed and very sensitive to the order in which
# equally good vertices are expanded.  On the DHC 40x40/64 cases, oldest-first and
# newest-first each leave 4 of 198 solvable cases unsolved in 10 s, but mostly different
# ones; one restart with the other order after this many expansions (a few CPU seconds)
# leaves 2.  Counting expansions, not seconds, keeps the returned plan independent of the
# machine and its load.
RESTART_AFTER_EXPANSIONS = 600_000


def solve_odrmstar(
    scenario: Scenario,
    epsilon: float = 10.0,
    time_limit: float = 10.0,
    max_vertices: int = 3_000_000,
    clock: str = "wall",
    restart_after: int | None = RESTART_AFTER_EXPANSIONS,
) -> SolveResult:
    """Plan with ODrM*; never raises for a hard instance: timeouts and failures come back as a status.

    ``clock`` "wall" measures the limit in wall-clock seconds, "cpu" in this process's CPU
    seconds (benchmarks on a shared machine).  ``restart_after``: expansions before the
    search starts over with the opposite tie-breaking (None: never).  The cyclic garbage
    collector is paused during the search: the search graph holds millions of small
    objects without reference cycles, and full collections over it would cost up to two
    thirds of the run time.  ``max_vertices`` bounds memory per attempt (about 1 kB per
    vertex at 64 robots, less in sub-planners); running out of it is reported as a timeout.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    now = CLOCKS[clock]
    deadline = now() + time_limit
    gc_was_enabled = gc.isenabled()
    gc.disable()
    expanded = 0
    attempts = [(False, INF if restart_after is None else restart_after)]
    if restart_after is not None:
        attempts.append((True, INF))
    try:
        lat = Lattice.build(scenario)
        used = 0
        for newest_first, budget in attempts:
            used += 1
            ctx = _Context(lat, epsilon, deadline, max_vertices, now, budget, newest_first)
            status, reason, cells, cost, width, subplanners = _search(ctx, scenario.num_agents)
            expanded += ctx.expanded
            del ctx  # frees this attempt's search graph before the next one starts
            if status != "restart":
                break
    finally:
        if gc_was_enabled:
            gc.enable()
    el, cpu = time.perf_counter() - t0, time.process_time() - c0
    if status != "solved":
        if status == "timeout":
            reason = f"{reason} after {el:.2f} s" + (f" ({cpu:.2f} s CPU)" if clock == "cpu" else "")
        return SolveResult(None, status, reason, el, expanded, NAME, cpu=cpu)
    info = {"epsilon": float(epsilon), "time_limit": float(time_limit), "cost": cost, "expanded": expanded}
    info.update(elapsed=el, cpu=cpu, subplanners=subplanners, attempts=used)
    plan = plan_from_cells(cells, width, NAME, info)
    return SolveResult(plan, "solved", "solved", el, expanded, NAME, cost, cpu)


def _search(ctx: _Context, num_agents: int):
    lat = ctx.lattice
    top = ctx.planner(frozenset(range(num_agents)))
    cells, cost = None, None
    try:
        cells = top.path(lat.starts)
        cost = float(top.graph[lat.goals].cost) if len(cells) > 1 else 0.0
        status, reason = "solved", "solved"
    except _Restart:
        status, reason = "restart", "expansion budget of the first attempt used"
    except SearchTimeout as exc:
        status, reason = "timeout", str(exc)
    except NoSolution as exc:
        status, reason = "no_solution", str(exc)
    out = (status, reason, cells, cost, lat.width, len(ctx.planners) - 1)
    ctx.planners.clear()  # the only reference cycle (planner <-> context): the graph is freed right here
    return out
