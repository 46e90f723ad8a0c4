"""PIBT: Priority Inheritance with Backtracking (Okumura et al., AIJ 2022), one joint step at a time.

Two faces:

* :func:`pibt_step` -- one collision-free joint action from *given* per-agent action
  preferences and priorities (what the "Causal PIBT" shield of Veerapaneni et al., ICAPS 2024,
  calls with a policy's preferences);
* :func:`solve_pibt` -- PIBT as a planner: repeated steps with shortest-distance preferences
  and the standard dynamic priorities, until every agent stands on its goal.

Both share :func:`assign`, the core on flat cell ids (``r * W + c``) that LaCAM also uses as its
configuration generator.  The agent with the highest priority picks its most preferred cell that
no one has reserved for the next step and that would not swap it with the agent occupying that
cell; if another, still undecided agent stands there, that agent inherits the priority and must
move away first (recursively); if it cannot, the first agent backtracks to its next choice.  A
joint move built this way has no vertex conflict and no swap, so :func:`tirl_phys.rules.step`
bounces nobody: following into a vacated cell and rotation cycles are produced and are legal
under our rules.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

import numpy as np

from ..distance import distance_tables
from ..errors import InputError
from ..rules import MOVES, NUM_ACTIONS, default_max_steps
from ..scenario import Scenario
from .result import CLOCKS, SolveResult, plan_from_cells

NAME = "pibt"
NONE = -1  # an undecided next cell / an unoccupied cell in the occupancy tables


def assign(
    order: Sequence[int],
    cur: Sequence[int],
    cand: Sequence[Sequence[int]],
    nxt: list[int],
    occ_now: list[int],
    occ_next: list[int],
    swap=None,
) -> bool:
    """PIBT over flat cell ids; fills ``nxt`` in place.  Returns False iff an agent of ``order`` fails.

    order: agents by decreasing priority; cur[i]: agent i's cell; cand[i]: the cells agent i may
    take next (free cells only, its own cell included), most preferred first; nxt[i]: its next
    cell, NONE where undecided (cells given beforehand are constraints, already reserved in
    ``occ_next``); occ_now[c] / occ_next[c]: the agent on cell c now / next (NONE if none).  On
    return ``occ_next`` holds the reservations of this step; a caller resets them through ``nxt``.

    Without constraints nobody fails (an agent that cannot move away stays, and its cell is only
    ever reserved by the agent that pushed it, which then backtracks).  With constraints an agent
    that is required to leave and cannot makes the configuration infeasible (False).

    ``swap(i, best)`` (optional, LaCAM2's swap emulation, see :mod:`.lacam`): the agent that agent i,
    whose best cell is ``best``, must pass in a corridor, or NONE.  Then i tries its candidates in
    reverse order (it backs off) and, when it gets its first one, pulls that agent into its cell.
    """

    def pibt(i: int) -> bool:
        here = cur[i]
        cands = cand[i]
        mate = NONE
        if swap is not None and cands[0] != here:
            mate = swap(i, cands[0])
            if mate != NONE:
                cands = cands[::-1]
        for v in cands:
            if occ_next[v] != NONE:  # vertex conflict
                continue
            k = occ_now[v]
            if k != NONE and nxt[k] == here:  # the agent on v is moving into our cell: a swap
                continue
            occ_next[v] = i
            nxt[i] = v
            if k != NONE and k != i and nxt[k] == NONE and not pibt(k):  # k inherits our priority, must make way
                continue  # k stays on v (and holds it now): try our next choice
            if mate != NONE and v == cands[0] and nxt[mate] == NONE and occ_next[here] == NONE:
                nxt[mate] = here  # the swap partner follows us back
                occ_next[here] = mate
            return True
        occ_next[here] = i  # nothing works: stay (the agent that pushed us backtracks)
        nxt[i] = here
        return False

    for i in order:
        if nxt[i] == NONE and not pibt(i):
            return False
    return True


def _recursion_room(n: int) -> None:
    """Priority inheritance recurses up to one level per agent."""
    need = 2 * n + 200
    if sys.getrecursionlimit() < need:
        sys.setrecursionlimit(need)


def pibt_step(
    obstacles: np.ndarray,
    positions: np.ndarray,
    preferences: np.ndarray,
    priorities: np.ndarray,
) -> np.ndarray:
    """One joint action with no vertex conflict, no swap and no move off the map or into an obstacle.

    obstacles bool[H, W]; positions int[N, 2] (distinct free cells); preferences int[N, 5], each row
    a permutation of the five actions (0 stay, 1 up, 2 down, 3 left, 4 right), best first;
    priorities float[N], higher is served first, ties by lower index.  Returns int64[N]: each agent
    takes its most preferred action that PIBT with priority inheritance can grant.  When the joint
    move of all first preferences breaks no rule, every agent gets its first preference.
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    pos = np.asarray(positions, dtype=np.int64)
    prefs = np.asarray(preferences, dtype=np.int64)
    prio = np.asarray(priorities, dtype=np.float64)
    if obstacles.ndim != 2:
        raise InputError(f"obstacles must be bool[H, W], got shape {obstacles.shape}")
    H, W = obstacles.shape
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise InputError(f"positions must be int[N, 2], got shape {pos.shape}")
    N = pos.shape[0]
    if prefs.shape != (N, NUM_ACTIONS):
        raise InputError(f"preferences must be int[{N}, {NUM_ACTIONS}], got shape {prefs.shape}")
    if prio.shape != (N,):
        raise InputError(f"priorities must be float[{N}], got shape {prio.shape}")
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    bad = np.flatnonzero(np.any(np.sort(prefs, axis=1) != np.arange(NUM_ACTIONS), axis=1))
    if len(bad):
        raise InputError(f"preferences of agent {bad[0]} are not a permutation of 0..4: {prefs[bad[0]].tolist()}")
    inside = (pos[:, 0] >= 0) & (pos[:, 0] < H) & (pos[:, 1] >= 0) & (pos[:, 1] < W)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise InputError(f"agent {i} at {tuple(pos[i].tolist())} is off the {H}x{W} map")
    if obstacles[pos[:, 0], pos[:, 1]].any():
        i = int(np.flatnonzero(obstacles[pos[:, 0], pos[:, 1]])[0])
        raise InputError(f"agent {i} at {tuple(pos[i].tolist())} is on an obstacle")
    flat = pos[:, 0] * W + pos[:, 1]  # [N]
    if len(np.unique(flat)) != N:
        raise InputError("two agents share a cell")

    # Candidate cells per agent in preference order, without moves off the map or into obstacles.
    tgt = pos[:, None, :] + MOVES[prefs]  # [N, 5, 2]
    ok = (tgt[..., 0] >= 0) & (tgt[..., 0] < H) & (tgt[..., 1] >= 0) & (tgt[..., 1] < W)  # [N, 5]
    ok[ok] = ~obstacles[tgt[..., 0][ok], tgt[..., 1][ok]]
    tflat = (tgt[..., 0] * W + tgt[..., 1]).tolist()  # [N][5]
    okl = ok.tolist()
    cand = [[c for c, g in zip(tflat[i], okl[i]) if g] for i in range(N)]

    order = np.lexsort((np.arange(N), -prio)).tolist()  # priority descending, then index ascending
    cur = flat.tolist()
    occ_now = [NONE] * (H * W)
    for i, c in enumerate(cur):
        occ_now[c] = i
    occ_next = [NONE] * (H * W)
    nxt = [NONE] * N
    _recursion_room(N)
    assign(order, cur, cand, nxt, occ_now, occ_next)  # never fails without constraints
    nxt_a = np.asarray(nxt, dtype=np.int64)
    d = np.stack([nxt_a // W - pos[:, 0], nxt_a % W - pos[:, 1]], axis=-1)  # [N, 2]
    return ((d[:, None, :] == MOVES[None]).all(axis=-1)).argmax(axis=1).astype(np.int64)


# ---------------------------------------------------------------------------------------- planner
class GridInstance:
    """Flat-cell facts of one scenario for PIBT and LaCAM: free neighbours, distances, candidate orders.

    ``orders(i, v)`` lists agent i's candidate next cells from v by BFS distance to its goal.  On a
    grid every neighbour is exactly one step closer or farther than the cell itself, so the order
    is: closer neighbours, stay, farther ones.  Ties among equally good neighbours are broken by
    one of ``VARIANTS`` precomputed orders (rotations of each tie group) that callers pick at
    random, as LaCAM's random tie-breakers do; variant 0 is the rules order (up, down, left,
    right).  Built lazily per (agent, cell): a search visits few of the cells.
    """

    VARIANTS = 4

    def __init__(self, scenario: Scenario) -> None:
        H, W = scenario.shape
        self.height, self.width = H, W
        starts = np.asarray(scenario.starts, dtype=np.int64)
        goals = np.asarray(scenario.goals, dtype=np.int64)
        self.starts = tuple((starts[:, 0] * W + starts[:, 1]).tolist())
        self.goals = tuple((goals[:, 0] * W + goals[:, 1]).tolist())
        self.num_agents = len(self.goals)
        dist = distance_tables(scenario.obstacles, goals).reshape(self.num_agents, H * W)  # int32[N, H*W]
        self.dist = dist.tolist()
        self.nbrs = neighbour_table(~np.asarray(scenario.obstacles, dtype=bool))
        self._memo: list[dict[int, tuple[tuple[int, ...], ...]]] = [{} for _ in range(self.num_agents)]

    def orders(self, i: int, v: int) -> tuple[tuple[int, ...], ...]:
        return cached_orders(self._memo[i], self.dist[i], self.nbrs, v, self.VARIANTS)

    def h(self, config: Sequence[int]) -> int:
        """Sum of the agents' distances to their goals."""
        return sum(d[c] for d, c in zip(self.dist, config))

    def initial_priorities(self) -> list[float]:
        """The tie-breaking part of PIBT's priorities: the start distance, scaled into [0, 1)."""
        d0 = [self.dist[i][s] for i, s in enumerate(self.starts)]
        top = max(d0, default=0) + 1
        return [d / top for d in d0]


def candidate_orders(dist: Sequence[int], nbrs: Sequence[int], v: int, variants: int) -> tuple[tuple[int, ...], ...]:
    """PIBT's candidate orders at cell ``v`` for one agent with distance table ``dist``: the neighbours strictly
    closer to the goal, then ``v`` itself, then the rest; ``variants`` rotations of each group break ties."""
    here = dist[v]
    closer = [u for u in nbrs if dist[u] < here]
    farther = [u for u in nbrs if dist[u] >= here]
    out = []
    for k in range(variants):
        a = closer[k % len(closer) :] + closer[: k % len(closer)] if closer else []
        b = farther[k % len(farther) :] + farther[: k % len(farther)] if farther else []
        out.append(tuple(a + [v] + b))
    return tuple(out)


def cached_orders(memo: dict, dist: Sequence[int], nbrs: Sequence[Sequence[int]], v: int, variants: int):
    """:func:`candidate_orders` at ``v`` through ``memo`` (one agent's cell -> orders; cleared on a new goal)."""
    out = memo.get(v)
    if out is None:
        out = memo[v] = candidate_orders(dist, nbrs[v], v, variants)
    return out


def neighbour_table(free: np.ndarray) -> list[tuple[int, ...]]:
    """Free 4-neighbours of every cell in rules order (up, down, left, right); () for obstacles."""
    H, W = free.shape
    fl = free.ravel().tolist()
    out: list[tuple[int, ...]] = []
    for c in range(H * W):
        if not fl[c]:
            out.append(())
            continue
        r, q = divmod(c, W)
        nb = []
        if r > 0 and fl[c - W]:
            nb.append(c - W)
        if r < H - 1 and fl[c + W]:
            nb.append(c + W)
        if q > 0 and fl[c - 1]:
            nb.append(c - 1)
        if q < W - 1 and fl[c + 1]:
            nb.append(c + 1)
        out.append(tuple(nb))
    return out


class PibtPlanner:
    """PIBT as a planner, one step at a time.

    Preferences: shortest distance to the goal, ties broken at random (seeded, one draw per agent
    and step); priorities: the standard dynamic ones, the number of steps since an agent last stood
    on its goal plus its scaled start distance as the tie-break (an agent on its goal drops back to
    the tie-break part, so agents still travelling are served first).
    """

    def __init__(self, scenario: Scenario, seed: int = 0) -> None:
        self.inst = GridInstance(scenario)
        n = self.inst.num_agents
        self.rng = np.random.default_rng(seed)
        self.base = self.inst.initial_priorities()
        self.prio = list(self.base)
        cells = self.inst.height * self.inst.width
        self._occ_now = [NONE] * cells
        self._occ_next = [NONE] * cells
        _recursion_room(n)

    def _prepare(self, cur: Sequence[int]) -> tuple[list[int], list[tuple[int, ...]]]:
        """This step's priorities (updated in place), service order and candidate cells."""
        inst, prio, base = self.inst, self.prio, self.base
        for i, (c, g) in enumerate(zip(cur, inst.goals)):
            prio[i] = base[i] if c == g else prio[i] + 1.0
        order = sorted(range(inst.num_agents), key=prio.__getitem__, reverse=True)  # stable: ties by index
        var = self.rng.integers(0, GridInstance.VARIANTS, size=inst.num_agents).tolist()
        cand = [inst.orders(i, c)[v] for i, (c, v) in enumerate(zip(cur, var))]
        return order, cand

    def step(self, cur: Sequence[int]) -> list[int]:
        """The next joint configuration (flat cells) from ``cur``."""
        order, cand = self._prepare(cur)
        occ_now, occ_next = self._occ_now, self._occ_next
        for i, c in enumerate(cur):
            occ_now[c] = i
        nxt = [NONE] * len(cur)
        assign(order, cur, cand, nxt, occ_now, occ_next)
        for c in cur:
            occ_now[c] = NONE
        for c in nxt:
            occ_next[c] = NONE
        return nxt

    def preferences(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same step's inputs in :func:`pibt_step`'s terms: (preferences int[N, 5], priorities float[N]).

        Consumes the step's random draws exactly as :meth:`step` does (use one or the other per step).
        """
        W = self.inst.width
        pos = np.asarray(positions, dtype=np.int64)
        cur = (pos[:, 0] * W + pos[:, 1]).tolist()
        _, cand = self._prepare(cur)
        rows = []
        for i, cells in enumerate(cand):
            acts = [_action(cur[i], c, W) for c in cells]
            rows.append(acts + [a for a in range(NUM_ACTIONS) if a not in acts])  # blocked moves last
        return np.asarray(rows, dtype=np.int64), np.asarray(self.prio, dtype=np.float64)


def _action(src: int, dst: int, W: int) -> int:
    d = dst - src
    return 0 if d == 0 else 1 if d == -W else 2 if d == W else 3 if d == -1 else 4


def solve_pibt(
    scenario: Scenario,
    time_limit: float = 10.0,
    max_steps: int | None = None,
    clock: str = "wall",
    seed: int = 0,
) -> SolveResult:
    """PIBT as a planner (:class:`PibtPlanner`): repeated PIBT steps until every agent is on its goal at once.

    PIBT alone is not complete: an episode that does not finish within ``max_steps`` (default:
    the project's step limit for the map) is a livelock and comes back as ``timeout`` with the reason.
    """
    now = CLOCKS[clock]
    t0, c0 = now(), time.process_time()
    w0 = time.perf_counter()
    planner = PibtPlanner(scenario, seed)
    goals = planner.inst.goals
    limit = max_steps if max_steps is not None else default_max_steps(scenario.shape)
    cur = list(planner.inst.starts)
    cells = [tuple(cur)]
    status, reason = "timeout", f"livelock: not all agents on their goals after {limit} steps"
    for t in range(limit + 1):
        if all(c == g for c, g in zip(cur, goals)):
            status, reason = "solved", f"all agents on their goals after {t} steps"
            break
        if t == limit:
            break
        if now() - t0 > time_limit:
            reason = f"time limit {time_limit:g} s reached after {t} steps"
            break
        cur = planner.step(cur)
        cells.append(tuple(cur))
    elapsed = time.perf_counter() - w0
    cpu = time.process_time() - c0
    if status != "solved":
        return SolveResult(None, status, reason, elapsed, len(cells) - 1, NAME, cpu=cpu)
    plan = plan_from_cells(cells, planner.inst.width, NAME, {"steps": len(cells) - 1})
    return SolveResult(plan, "solved", reason, elapsed, len(cells) - 1, NAME, cost=float(plan.sum_of_costs()), cpu=cpu)
