"""``tirl-phys demo``: a grid-world demo (greedy shortest-path agents on a DHC case), printed as ASCII."""

from __future__ import annotations

import numpy as np

from ..benchmarks import load_dhc
from ..distance import distance_tables
from ..grid import BatchGridEnv
from ..rules import MOVES, NUM_ACTIONS

NAME = "demo"
HELP = "run a grid-world demo on a DHC benchmark case with greedy shortest-path agents"


def add_arguments(p) -> None:
    p.add_argument("--size", type=int, default=40, choices=(40, 80))
    p.add_argument("--agents", type=int, default=8, choices=(4, 8, 16, 32, 64))
    p.add_argument("--case", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)


def greedy_actions(env: BatchGridEnv, dist: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each agent steps to a neighbour that is closer to its goal (random tie-break, 10% random)."""
    N = env.num_agents
    H, W = env.shape
    pos = env.positions[0]
    best = np.zeros(N, dtype=np.int64)
    for i in range(N):
        cand = []
        for a in range(1, NUM_ACTIONS):
            r, c = pos[i] + MOVES[a]
            if 0 <= r < H and 0 <= c < W and dist[i, r, c] < dist[i, pos[i, 0], pos[i, 1]]:
                cand.append(a)
        best[i] = rng.choice(cand) if cand else 0
    explore = rng.random(N) < 0.1
    best[explore] = rng.integers(0, NUM_ACTIONS, explore.sum())
    return best[None]


def run(args) -> int:
    sc = load_dhc(args.size, args.agents)[args.case]
    env = BatchGridEnv([sc])
    dist = distance_tables(sc.obstacles, sc.goals)
    rng = np.random.default_rng(args.seed)
    while env.active[0]:
        env.step(greedy_actions(env, dist, rng))
    on_goal = int(np.all(env.positions[0] == sc.goals, axis=-1).sum())
    verdict = "solved" if env.done[0] else "not solved"
    print(f"{sc.summary()}\n{verdict} after {env.steps[0]} steps; {on_goal}/{sc.num_agents} agents on their goals")
    return 0 if env.done[0] else 1
