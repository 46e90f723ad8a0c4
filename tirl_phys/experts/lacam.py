"""LaCAM / LaCAM*: lazy constraints addition search for MAPF (Okumura, AAAI 2023 and IJCAI 2023).

A depth-first search over joint *configurations* (one cell per agent, no time axis).  Each
high-level node (a configuration) owns a lazily grown breadth-first tree of *constraints*
("agent order[0] goes to cell u0, agent order[1] to u1, ..."); visiting a node pops its next
constraint set and asks PIBT (:func:`tirl_phys.experts.pibt.assign`) for a successor
configuration that obeys it, agents ordered by the node's dynamic priorities.  With no
constraint that is one plain PIBT step, so easy instances are solved at PIBT's speed; when PIBT
loops (the successor is known already) the next constraint sets force other moves, and since
the constraint tree of a node eventually lists every joint move, the search is complete: it
finds a solution when one exists and, when the configuration space is exhausted, proves that
none does (``no_solution``).

LaCAM* additions: every known transition is remembered with its cost; a configuration reached
again rewires the cheapest-known parent pointers (Dijkstra over the explored graph); once a
solution is known, nodes that cannot beat it (g + h >= its cost) are pruned.  ``refine``
seconds after the first solution the search continues this way (anytime: the plan only gets
cheaper; exhausting the open list proves it optimal for the objective).  The objective is the
sum of costs (an agent pays 1 per step unless it stays on its goal), h the sum of BFS distances.

PIBT runs with LaCAM2's swap emulation: when an agent's best cell is held by an agent that must
come the other way along a corridor, it backs off (its candidates reversed) and pulls the other
one after it until the two reach a branch where they can pass; without it, such head-on
corridor meetings cost LaCAM thousands of configurations (``swap=False`` turns it off).

Conflicts are vertex and swap; following and rotations are produced and are legal under
:mod:`tirl_phys.rules`, so every plan replays through the rules without a bounce.
"""

from __future__ import annotations

import gc
import random
import time
from collections import deque
from heapq import heappop, heappush

import numpy as np
from scipy.ndimage import label

from ..scenario import Scenario
from .pibt import NONE, GridInstance, _recursion_room, assign
from .result import CLOCKS, SolveResult, plan_from_cells

NAME = "lacam"
RESTART_RATE = 0.001  # LaCAM*: chance of restarting from the initial node instead of re-inserting a known one
CHECK_EVERY = 64  # iterations between clock reads


class _Node:
    """A high-level node: a configuration, its best-known parent and cost, its constraint tree."""

    __slots__ = ("config", "parent", "g", "h", "f", "order", "prio", "tree", "neighbours", "cand")

    def __init__(self, config, parent, g, h, prio, order):
        self.config = config
        self.parent = parent
        self.g = g
        self.h = h
        self.f = g + h
        self.prio = prio
        self.order = order
        self.tree = deque([((), ())])  # constraint sets (agents, cells), breadth first
        self.neighbours: dict[_Node, int] = {}  # known successors -> transition cost
        self.cand = None  # candidate cells per agent (PIBT preferences), drawn on the first visit

    def __lt__(self, other: _Node) -> bool:  # heap ties
        return self.g < other.g


def edge_cost(a: tuple[int, ...], b: tuple[int, ...], goals: tuple[int, ...]) -> int:
    """Sum-of-costs transition cost: every agent pays 1 unless it stays on its goal."""
    return sum(1 for x, y, g in zip(a, b, goals) if not (x == g and y == g))


def solve_lacam(
    scenario: Scenario,
    time_limit: float = 10.0,
    clock: str = "wall",
    refine: float = 0.0,
    seed: int = 0,
    swap: bool = True,
    priorities=None,
) -> SolveResult:
    """LaCAM with PIBT as its configuration generator, complete (LaCAM*'s search bookkeeping).

    ``priorities`` (optional, float[N]): the start node's PIBT priorities instead of the scaled start distances
    (a lifelong caller passes its robots' running priorities, so that a replan keeps PIBT's aging).

    Agents in different free-space components never meet, so each component's agents are
    searched on their own (smallest first: an unsolvable pocket is proven so in microseconds
    instead of hiding in the product space) and the plans are joined, the shorter ones
    padded with waits on the goals.  Returns the first solution found (``refine`` = 0) or the
    best one after ``refine`` more seconds of LaCAM* refinement (per component); ``no_solution``
    when a component's search space is exhausted without reaching its goal configuration (a
    proof that none exists); ``timeout`` otherwise.
    """
    now = CLOCKS[clock]
    t0, c0, w0 = now(), time.process_time(), time.perf_counter()
    deadline = t0 + time_limit
    groups = component_groups(scenario)
    gc_was = gc.isenabled()
    gc.disable()  # the search makes many small objects; collections would cost up to 2x
    parts = []
    iters = cost = 0
    failed = None
    try:
        for g, agents in enumerate(groups):
            sub = scenario
            if len(groups) > 1:
                sub = scenario.with_agents(scenario.starts[agents], scenario.goals[agents])
            prio0 = None if priorities is None else [float(priorities[a]) for a in agents.tolist()]
            goal, status, reason, n_it, lat = _search(sub, now, deadline, refine, seed + g, swap, prio0)
            iters += n_it
            if goal is None:
                ids = agents.tolist()
                named = ids if len(ids) <= 8 else f"{ids[:4]}... ({len(ids)} robots)"
                who = "" if len(groups) == 1 else f"robots {named} (a free-space component of their own): "
                failed = (status, who + reason)
                break
            parts.append((agents, _path(goal), goal.g, status))
            cost += goal.g
    finally:
        if gc_was:
            gc.enable()
    elapsed, cpu = time.perf_counter() - w0, time.process_time() - c0
    if failed is not None:
        return SolveResult(None, failed[0], failed[1], elapsed, iters, NAME, cpu=cpu)
    T = max(len(path) for _, path, _, _ in parts)
    cells = np.empty((T, scenario.num_agents), dtype=np.int64)  # [T+1, N] flat cells
    for agents, path, _, _ in parts:
        arr = np.asarray(path, dtype=np.int64)  # [T_g+1, n_g]
        cells[: len(arr), agents] = arr
        cells[len(arr) :, agents] = arr[-1]  # done: wait on the goals
    optimal = all(st == "optimal" for *_, st in parts)
    W = scenario.shape[1]
    plan = plan_from_cells([tuple(r) for r in cells.tolist()], W, NAME, {"cost": cost, "optimal": optimal})
    why = f"solved, optimal sum of costs {cost} (search space exhausted)" if optimal else "solved"
    return SolveResult(plan, "solved", why, elapsed, iters, NAME, cost=float(cost), cpu=cpu)


def component_groups(scenario: Scenario) -> list[np.ndarray]:
    """Agent indices per free-space component, fewest agents (then fewest cells) first."""
    lab, _ = label(~np.asarray(scenario.obstacles, dtype=bool), structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    comp = lab[scenario.starts[:, 0], scenario.starts[:, 1]]  # [N]
    sizes = np.bincount(lab.ravel())
    groups = [np.flatnonzero(comp == c) for c in np.unique(comp)]
    groups.sort(key=lambda a: (len(a), int(sizes[comp[a[0]]])))
    return groups


def _path(goal: _Node) -> list[tuple[int, ...]]:
    path = []
    n = goal
    while n is not None:
        path.append(n.config)
        n = n.parent
    path.reverse()
    return path


def _moves(lat: GridInstance, rnd: random.Random, use_swap: bool, prio0, stack: list):
    """The search's three moves over one instance, as closures sharing its scratch arrays (fast lookups):
    ``priorities`` (PIBT's, aged per step), ``successor`` (PIBT under a node's constraints) and ``rewrite``
    (LaCAM*'s cost propagation; nodes that got cheaper go back on ``stack``)."""
    N = lat.num_agents
    goals = lat.goals
    getbits = rnd.getrandbits
    cells = lat.height * lat.width
    occ_now = [NONE] * cells
    occ_next = [NONE] * cells
    orders = lat.orders
    nbrs = lat.nbrs

    def priorities(config, parent_prio):
        if parent_prio is None:
            prio = lat.initial_priorities() if prio0 is None else list(prio0)
        else:
            prio = [p + 1.0 if c != g else p - int(p) for p, c, g in zip(parent_prio, config, goals)]
        order = sorted(range(N), key=prio.__getitem__, reverse=True)
        return prio, order

    dist = lat.dist

    def stuck(u: int) -> bool:
        """A dead-end cell held by an agent on its goal: nobody passes through it."""
        if len(nbrs[u]) != 1:
            return False
        k = occ_now[u]
        return k != NONE and goals[k] == u

    def swap_required(p: int, q: int, a: int, b: int) -> bool:
        """p at a wants b, held by q: walking on along the corridor while p keeps getting closer,
        does q find no side cell to step into, and do the two want to pass each other?"""
        dp = dist[p]
        while dp[b] < dp[a]:
            exits = [u for u in nbrs[b] if u != a and not stuck(u)]
            if len(exits) >= 2:
                return False  # q can step aside at b
            if not exits:
                break  # a dead end
            a, b = b, exits[0]
        dq = dist[q]
        return dq[a] < dq[b] and (dp[a] == 0 or dp[b] < dp[a])

    def swap_possible(a: int, b: int) -> bool:
        """Backing off from a through b: is there a branch where the two can pass, before a dead end?"""
        origin = a
        while b != origin:
            exits = [u for u in nbrs[b] if u != a and not stuck(u)]
            if len(exits) >= 2:
                return True
            if not exits:
                return False
            a, b = b, exits[0]
        return False

    def successor(node: _Node, who, where):
        """PIBT from node.config under the constraints (who[k] -> where[k]); None if infeasible."""
        cur = node.config
        nxt = [NONE] * N

        def swap(i: int, best: int) -> int:
            j = occ_now[best]
            if j != NONE and nxt[j] == NONE and swap_required(i, j, cur[i], best) and swap_possible(best, cur[i]):
                return j
            return NONE

        for i, c in enumerate(cur):
            occ_now[c] = i
        ok = True
        for i, v in zip(who, where):
            if occ_next[v] != NONE:  # two constrained agents on one cell
                ok = False
                break
            j = occ_next[cur[i]]
            if j != NONE and j == occ_now[v]:  # a constrained swap
                ok = False
                break
            nxt[i] = v
            occ_next[v] = i
        if ok:
            if node.cand is None:  # tie-breakers drawn once per node
                node.cand = [orders(i, c)[getbits(2)] for i, c in enumerate(cur)]
            ok = assign(node.order, cur, node.cand, nxt, occ_now, occ_next, swap if use_swap else None)
        for c in cur:
            occ_now[c] = NONE
        for c in nxt:
            if c != NONE:
                occ_next[c] = NONE
        return tuple(nxt) if ok else None

    def rewrite(src: _Node, dst: _Node, goal: _Node | None) -> None:
        """LaCAM*: remember src -> dst and propagate cheaper costs (Dijkstra over known edges)."""
        c = src.neighbours.get(dst)
        if c is None:
            c = src.neighbours[dst] = edge_cost(src.config, dst.config, goals)
        if src.g + c >= dst.g:
            return  # nothing gets cheaper
        heap = [(src.g, src)]
        while heap:
            g, a = heappop(heap)
            if g > a.g:
                continue
            for b, c in a.neighbours.items():
                nb = a.g + c
                if nb < b.g:
                    b.g = nb
                    b.f = nb + b.h
                    b.parent = a
                    heappush(heap, (nb, b))
                    if goal is not None and b.f < goal.g:
                        stack.append(b)  # cheaper now: worth searching on from it again

    return priorities, successor, rewrite


def _search(scenario: Scenario, now, deadline: float, refine: float, seed: int, use_swap: bool, prio0=None):
    lat = GridInstance(scenario)
    N = lat.num_agents
    goals = lat.goals
    rnd = random.Random(seed)
    nbrs = lat.nbrs
    _recursion_room(N)
    stack: list[_Node] = []
    priorities, successor, rewrite = _moves(lat, rnd, use_swap, prio0, stack)
    prio0, order0 = priorities(lat.starts, None)
    start = _Node(lat.starts, None, 0, lat.h(lat.starts), prio0, order0)
    explored = {start.config: start}
    stack.append(start)
    goal: _Node | None = None
    goal_time = None
    iters = 0
    while stack:
        iters += 1
        if iters % CHECK_EVERY == 0:
            t = now()
            if t > deadline or (goal_time is not None and t > goal_time + refine):
                break
        node = stack[-1]
        if not node.tree:
            stack.pop()
            continue
        if goal is not None and node.f >= goal.g:
            stack.pop()
            continue
        if goal is None and node.config == goals:
            goal = node
            goal_time = now()
            if refine <= 0:
                return goal, "solved", "solved", iters, lat
            continue
        who, where = node.tree.popleft()
        depth = len(who)
        if depth < N:  # grow the constraint tree by the next agent in priority order, in random order
            i = node.order[depth]
            v = node.config[i]
            opts = [v, *nbrs[v]]
            rnd.shuffle(opts)
            who2 = (*who, i)
            for u in opts:
                node.tree.append((who2, (*where, u)))
        nxt = successor(node, who, where)
        if nxt is None:
            continue
        known = explored.get(nxt)
        if known is not None:
            rewrite(node, known, goal)
            again = known if rnd.random() >= RESTART_RATE else start
            if goal is None or again.f < goal.g:
                stack.append(again)
            continue
        prio, order = priorities(nxt, node.prio)
        c = edge_cost(node.config, nxt, goals)
        new = _Node(nxt, node, node.g + c, lat.h(nxt), prio, order)
        node.neighbours[new] = c
        explored[nxt] = new
        if goal is None or new.f < goal.g:
            stack.append(new)
    if goal is not None:
        if not stack:
            return goal, "optimal", f"optimal sum of costs {goal.g} (search space exhausted)", iters, lat
        return goal, "solved", "solved", iters, lat
    if not stack:
        return (
            None,
            "no_solution",
            f"no solution: all {len(explored)} reachable configurations explored",
            iters,
            lat,
        )
    return None, "timeout", f"time limit reached ({len(explored)} configurations explored)", iters, lat


__all__ = ["NAME", "component_groups", "solve_lacam"]
