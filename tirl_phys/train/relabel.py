"""On-policy relabels where the policy loses time (the DDG idea of MAPF-GPT-DDG, on our grid world).

One round (:func:`relabel_round`), top to bottom:

1. roll the current policy out at its deployment selection (softmax at ``temperature``, each robot samples
   locally) on scenarios of the stream's mix;
2. every ``check_every`` steps (k) solve the remaining problem from the current joint state with LaCAM and keep
   its plan; the remaining makespan M_i should drop by k per window if the policy lost no time, so the window's
   *growth* is ``M_i - (M_{i-1} - k)`` (ties broken by the same growth of the sum of costs);
3. in the window where it grew most (growth > 0), label the first ``steps`` steps of the expert's joint plan from
   the window's start (the plan already computed at check i-1), and wherever the policy revisits a joint state
   (a cycle: the time it loses for sure), LaCAM's plan from that state;
4. every (time, robot) of those plan pieces is an expert sample (the first step carries the policy's own previous
   actions); the trainer serves them, once each, as up to ``relabel_fraction`` of an expert minibatch.

The stats count what was labelled: samples, waits, off-goal waits and yields (off goal, 'stay', a robot within
two cells moves: ``scripts/yield_accuracy.py``'s definition).
"""

from __future__ import annotations

import numpy as np

from ..grid import BatchGridEnv
from ..plan import Plan
from ..rollout import decide
from ..rules import STAY
from ..scenario import Scenario
from . import dataset as ds


def _lacam(sc: Scenario, time_limit: float) -> Plan | None:
    from ..experts.lacam import solve_lacam  # lazy: the planners are heavy to import for the numpy-only callers

    res = solve_lacam(sc, time_limit=time_limit)
    return res.plan.trimmed() if res.plan is not None else None


def _cost(plan: Plan, goals: np.ndarray) -> tuple[int, int]:
    """(makespan, sum of costs) of a trimmed plan: SOC counts every step an agent is not yet at rest on its goal."""
    pos = plan.positions  # [T+1, N, 2]
    at = np.all(pos == goals[None], axis=-1)  # [T+1, N]
    # an agent's cost is the last time it is off its goal (+1), 0 if it never is
    off = ~at
    last = np.where(off.any(0), off.shape[0] - np.argmax(off[::-1], axis=0), 0)
    return plan.horizon, int(last.sum())


def yield_mask(positions: np.ndarray, actions: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """bool[T, N]: off goal, 'stay', and a robot within 2 cells (Chebyshev) moves (positions [T, N, 2])."""
    off = np.any(positions != goals[None], axis=-1)
    moving = actions != STAY
    cheb = np.abs(positions[:, :, None, :] - positions[:, None, :, :]).max(-1)  # [T, N, N]
    near = (cheb <= 2) & (cheb > 0)
    return off & (actions == STAY) & (near & moving[:, None, :]).any(-1)


def _piece(sc: Scenario, positions: np.ndarray, prev: np.ndarray, plan: Plan, steps: int) -> Plan | None:
    """The first ``steps`` steps of ``plan`` (from ``positions``), or None if it has none."""
    T = min(steps, plan.horizon)
    if T == 0:
        return None
    return Plan(plan.positions[: T + 1], plan.actions[:T], solver=plan.solver)


def relabel_round(
    policy,
    scenarios: list[Scenario],
    rng: np.random.Generator,
    border: str,
    channels: int,
    check_every: int = 16,
    steps: int = 32,
    time_limit: float = 2.0,
    max_steps: int | None = None,
) -> tuple[ds.ExpertSamples, dict]:
    """Roll ``policy`` (an inference Policy with its selection set) out on ``scenarios``; label where it loses time.

    Returns (expert samples, stats).  Scenarios of one call must share a map shape and team size (one batched env).
    """
    env = BatchGridEnv(scenarios, max_steps=max_steps, border=border)
    B, N = env.batch_size, env.num_agents
    checks: list[list[tuple[int, np.ndarray, np.ndarray, Plan | None, tuple[int, int] | None]]] = [[] for _ in range(B)]
    seen: list[dict[bytes, int]] = [{} for _ in range(B)]
    revisits: list[tuple[int, np.ndarray, np.ndarray]] = []  # (b, positions, prev actions), first revisit per run

    def check(b: int) -> None:
        pos, prev = env.positions[b].copy(), env.prev_actions[b].copy()
        sc = scenarios[b].with_agents(pos, scenarios[b].goals, name=f"{scenarios[b].name}-t{int(env.steps[b])}")
        plan = _lacam(sc, time_limit)
        checks[b].append((int(env.steps[b]), pos, prev, plan, _cost(plan, sc.goals) if plan is not None else None))

    for b in range(B):
        check(b)
        seen[b][env.positions[b].tobytes()] = 0
    revisited = np.zeros(B, bool)
    while env.active.any():
        env.step(decide(policy, env.observe().flat(), rng, B * N).reshape(B, N))
        for b in np.flatnonzero(env.active):
            key = env.positions[b].tobytes()
            if key in seen[b] and not revisited[b]:
                revisited[b] = True
                revisits.append((int(b), env.positions[b].copy(), env.prev_actions[b].copy()))
            seen[b][key] = int(env.steps[b])
            if env.steps[b] % check_every == 0:
                check(b)
    stats = {"rollouts": B, "solved": int(env.done.sum()), "windows": 0, "revisits": len(revisits), "samples": 0}
    stats.update(waits=0, off_goal_waits=0, yields=0, growth=[])
    parts: list[ds.ExpertSamples] = []

    def label(b: int, pos: np.ndarray, prev: np.ndarray, plan: Plan | None) -> None:
        if plan is None:
            return
        piece = _piece(scenarios[b], pos, prev, plan, steps)
        if piece is None:
            return
        sc = scenarios[b].with_agents(pos, scenarios[b].goals, name=f"{scenarios[b].name}-ddg")
        s = ds.demo_samples(ds.Demo(sc, piece, 0), border, 1.0, rng, channels)  # keep all: the first N are t = 0
        s.prev[:N] = prev  # the policy's own previous actions at the relabelled state
        y = yield_mask(piece.positions[: piece.horizon], piece.actions, sc.goals)  # [T, N]
        off = np.any(piece.positions[: piece.horizon] != sc.goals[None], axis=-1)
        stats["waits"] += int((piece.actions == STAY).sum())
        stats["off_goal_waits"] += int(((piece.actions == STAY) & off).sum())
        stats["yields"] += int(y.sum())
        stats["samples"] += len(s)
        parts.append(s)

    for b in range(B):
        best = None
        cs = checks[b]
        for i in range(1, len(cs)):
            t0, _, _, _, c0 = cs[i - 1]
            t1, _, _, _, c1 = cs[i]
            if c0 is None or c1 is None:
                continue
            growth = (c1[0] - (c0[0] - (t1 - t0)), c1[1] - c0[1])
            stats["growth"].append(int(growth[0]))
            if growth[0] > 0 and (best is None or growth > best[0]):
                best = (growth, i - 1)
        if best is not None:
            stats["windows"] += 1
            _, pos, prev, plan, _ = cs[best[1]]
            label(b, pos, prev, plan)
    for b, pos, prev in revisits:
        sc = scenarios[b].with_agents(pos, scenarios[b].goals, name=f"{scenarios[b].name}-revisit")
        label(b, pos, prev, _lacam(sc, time_limit))
    out = ds.ExpertSamples.empty(channels)
    if parts:
        out = ds.ExpertSamples(
            *(np.concatenate([getattr(p, n) for p in parts]) for n in ds.ExpertSamples.__annotations__)
        )
    g = stats.pop("growth")
    stats["max_growth"] = max(g) if g else 0
    stats["mean_growth"] = round(float(np.mean(g)), 2) if g else 0.0
    return out, stats
