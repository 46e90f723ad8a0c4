"""Reference rollout of a decentralized policy on one scenario: rules + observations, nothing else.

The batched grid env is the fast path; this loop is the plain reference that the
physics audit compares against and the tests check the env with.
"""

from __future__ import annotations

import numpy as np

from .observation import BatchObserver, make_observation
from .plan import Plan
from .rules import step_batch
from .scenario import Scenario


def rollout(scenario: Scenario, policy, max_steps: int, rng: np.random.Generator | None = None) -> tuple[Plan, bool]:
    """Run ``policy`` (PolicyLike) until all agents are on their goals or ``max_steps``.

    Returns (the executed Plan, success).  A policy that needs randomness gets ``rng``.
    """
    observer = BatchObserver(getattr(policy, "border", "wall"))
    observer.reset(scenario.obstacles[None], scenario.goals[None])
    pos = scenario.starts[None].astype(np.int64)
    prev = np.zeros((1, scenario.num_agents), dtype=np.int64)
    goals = scenario.goals[None]
    history, actions = [pos[0]], []
    done = bool(np.all(pos == goals))
    while not done and len(actions) < max_steps:
        obs = make_observation(observer, pos, prev).flat()
        a = np.asarray(policy.act(obs, rng), dtype=np.int64).reshape(1, -1)
        res = step_batch(scenario.obstacles[None], pos, goals, a)
        pos, prev, done = res.positions, a, bool(res.done[0])
        history.append(pos[0])
        actions.append(a[0])
    acts = np.array(actions, dtype=np.int64).reshape(len(actions), scenario.num_agents)
    return Plan(np.array(history), acts, solver=type(policy).__name__), done
