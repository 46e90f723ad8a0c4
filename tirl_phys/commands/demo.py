"""``tirl-phys demo``: a grid-world demo (greedy shortest-path agents on a DHC case), printed as a summary."""

from __future__ import annotations

import numpy as np

from ..baselines import GreedyPolicy
from ..benchmarks import load_dhc
from ..errors import InputError
from ..rollout import rollout
from ..rules import default_max_steps

NAME = "demo"
HELP = (
    "show the grid world: greedy shortest-path agents on one DHC case, printed as a summary (not to be confused "
    "with demos, which writes training data)"
)


def add_arguments(p) -> None:
    p.add_argument("--size", type=int, default=40, choices=(40, 80))
    p.add_argument("--agents", type=int, default=8, choices=(4, 8, 16, 32, 64))
    p.add_argument("--case", type=int, default=0, help="case index in the setting, 0..199 (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the agents' random tie-breaks (default 0)")


def run(args) -> int:
    cases = load_dhc(args.size, args.agents)
    if not 0 <= args.case < len(cases):
        raise InputError(
            f"--case {args.case}: the DHC {args.size}x{args.size}/{args.agents} setting has cases 0..{len(cases) - 1}"
        )
    sc = cases[args.case]
    # each robot steps to a neighbour closer to its goal, ties broken at random: the decision step of rollout.py
    plan, solved = rollout(sc, GreedyPolicy("random"), default_max_steps(sc.shape), np.random.default_rng(args.seed))
    on_goal = int(np.all(plan.positions[-1] == sc.goals, axis=-1).sum())
    verdict = "solved" if solved else "not solved"
    print(f"{sc.summary()}\n{verdict} after {plan.horizon} steps; {on_goal}/{sc.num_agents} agents on their goals")
    return 0 if solved else 1
