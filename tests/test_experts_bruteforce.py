"""Brute-force joint-space optima on tiny maps (the references the planner tests compare against).

Joint moves are exactly those the shared step rules carry out without a bounce; the
transition table is built with :func:`tirl_phys.rules.step_batch`, one batch per BFS layer.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from tirl_phys import Scenario, ScenarioError
from tirl_phys.generate import random_scenario
from tirl_phys.rules import step_batch


def transitions(sc: Scenario) -> tuple[int, dict[int, list[tuple[int, int, int]]]]:
    """Joint positions coded as one int (agent i's flat cell times C**i).

    Returns (start code, table): every reachable code -> [(next code, mask of moving agents,
    ODrM* step cost)] over the bounce-free joint moves.
    """
    n = sc.num_agents
    H, W = sc.shape
    C = H * W
    powers = C ** np.arange(n, dtype=np.int64)  # [n]
    acts = np.array(list(itertools.product(range(5), repeat=n)), dtype=np.int64)  # [A, n]
    masks = ((acts != 0) * (2 ** np.arange(n))).sum(axis=1)  # [A]
    goal_flat = sc.goals[:, 0] * W + sc.goals[:, 1]  # [n]

    def decode(codes):  # [L] -> positions [L, n, 2]
        flat = (np.asarray(codes, dtype=np.int64)[:, None] // powers) % C  # [L, n]
        return np.stack([flat // W, flat % W], axis=-1)

    start = int(((sc.starts[:, 0] * W + sc.starts[:, 1]) * powers).sum())
    table: dict[int, list] = {}
    layer = [start]
    while layer:
        P = np.repeat(decode(layer), len(acts), axis=0)  # [L*A, n, 2]
        A = np.tile(acts, (len(layer), 1))  # [L*A, n]
        res = step_batch(sc.obstacles, P, np.broadcast_to(sc.goals, P.shape), A)
        ok = ~res.bounced.any(axis=1)  # [L*A]
        new_flat = res.positions[..., 0] * W + res.positions[..., 1]  # [L*A, n]
        old_flat = P[..., 0] * W + P[..., 1]
        free_wait = (old_flat == goal_flat) & (new_flat == goal_flat)  # [L*A, n]
        cost = n - free_wait.sum(axis=1)
        codes = (new_flat * powers).sum(axis=1)
        rows = np.column_stack([codes, np.tile(masks, len(layer)), cost]).reshape(len(layer), len(acts), 3)
        okr = ok.reshape(len(layer), len(acts))
        fresh = set()
        for k, pos in enumerate(layer):
            outs = [tuple(r) for r in rows[k][okr[k]].tolist()]
            table[pos] = outs
            fresh.update(r[0] for r in outs)
        layer = [q for q in fresh if q not in table]
    return start, table


def _goal_code(sc: Scenario) -> int:
    H, W = sc.shape
    powers = (H * W) ** np.arange(sc.num_agents, dtype=np.int64)
    return int(((sc.goals[:, 0] * W + sc.goals[:, 1]) * powers).sum())


def optimal_soc(sc: Scenario, _table=None) -> int | None:
    """Minimum standard sum of costs (each agent's last arrival at its goal); None if unsolvable.

    Dijkstra over (joint position, agents declared finished): every step costs one per
    unfinished agent; an agent on its goal may be declared finished (free) and never moves again.
    """
    start, table = _table or transitions(sc)
    n = sc.num_agents
    H, W = sc.shape
    C = H * W
    goal_flat = (sc.goals[:, 0] * W + sc.goals[:, 1]).tolist()
    everyone = (1 << n) - 1
    best = {(start, 0): 0}
    heap = [(0, start, 0)]
    while heap:
        c, pos, done = heapq.heappop(heap)
        if c > best[(pos, done)]:
            continue
        if done == everyone:
            return c
        succ = []
        for i in range(n):
            if not done >> i & 1 and (pos // C**i) % C == goal_flat[i]:
                succ.append((pos, done | 1 << i, 0))
        live = n - bin(done).count("1")
        succ.extend((q, done, live) for q, moving, _ in table[pos] if not moving & done)
        for q, d, w in succ:
            if c + w < best.get((q, d), 1 << 30):
                best[(q, d)] = c + w
                heapq.heappush(heap, (c + w, q, d))
    return None


def optimal_own_cost(sc: Scenario, _table=None) -> int | None:
    """Minimum of ODrM*'s objective: every move and wait costs 1, a wait on the own goal is free."""
    start, table = _table or transitions(sc)
    goal = _goal_code(sc)
    best = {start: 0}
    heap = [(0, start)]
    while heap:
        c, pos = heapq.heappop(heap)
        if c > best[pos]:
            continue
        if pos == goal:
            return c
        for q, _, w in table[pos]:
            if c + w < best.get(q, 1 << 30):
                best[q] = c + w
                heapq.heappush(heap, (c + w, q))
    return None


def optima(sc: Scenario) -> tuple[int | None, int | None]:
    """(optimal standard sum of costs, optimal ODrM* objective) from one transition table."""
    table = transitions(sc)
    return optimal_soc(sc, table), optimal_own_cost(sc, table)


def own_cost(plan, goals) -> int:
    """ODrM*'s objective evaluated on a plan."""
    pos = plan.positions
    g = np.asarray(goals)
    free_wait = np.all(pos[:-1] == g, axis=-1) & np.all(pos[1:] == g, axis=-1)  # [T, N]
    return int((~free_wait).sum())


def tiny_cases(count: int, seed: int = 0) -> list[Scenario]:
    """Seeded tiny instances (3x3 to 4x5 maps, 2-3 agents) that the brute force handles in milliseconds."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        size = (int(rng.integers(3, 5)), int(rng.integers(3, 6)))
        n = int(rng.integers(2, 4))
        try:
            sc = random_scenario(rng, size, n, float(rng.choice([0.0, 0.15, 0.25])))
        except ScenarioError:  # too few free cells for the agents: draw again
            continue
        out.append(sc)
    return out


# --------------------------------------------------------------------------- the references themselves


def _corridor(n_cells: int, starts, goals) -> Scenario:
    grid = np.zeros((1, n_cells), dtype=bool)
    return Scenario(grid, np.array(starts), np.array(goals), 1.0, "corridor")


def test_brute_force_soc_on_hand_cases():
    # one agent: its distance; a head-on swap in a 1-wide corridor: impossible
    assert optimal_soc(_corridor(4, [[0, 0]], [[0, 3]])) == 3
    assert optimal_soc(_corridor(4, [[0, 0], [0, 3]], [[0, 3], [0, 0]])) is None
    # a passing bay: the 2x3 map lets agents swap ends of the top row, at a cost
    sc = Scenario(np.array([[0, 0, 0], [1, 0, 1]], dtype=bool), np.array([[0, 0], [0, 2]]), np.array([[0, 2], [0, 0]]))
    # one agent ducks into the bay (4 moves), the other waits once for it to get there (1 + 2)
    assert optimal_soc(sc) == 7
    assert optimal_own_cost(sc) == 7


def test_brute_force_last_arrival_counts_waits_before_leaving_the_goal():
    # agent 0 starts on its goal but must step aside for agent 1 to pass: SOC counts its return
    sc = Scenario(np.array([[0, 0, 0], [1, 0, 1]], dtype=bool), np.array([[0, 1], [0, 0]]), np.array([[0, 1], [0, 2]]))
    assert optimal_soc(sc) == 2 + 2  # agent 0 down and back (arrives at 2), agent 1 across (arrives at 2)
    assert optimal_own_cost(sc) == 4
