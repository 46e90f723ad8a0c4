"""Evaluation episodes: a batch of cases under a policy, or one case under a planner.

Policies: all cases of a task are stepped together in :class:`~tirl_phys.grid.BatchGridEnv`
with ONE ``policy.act`` call per step on the active cases only (:class:`~.streams.BatchActor`
gives each case its own random stream).  A deterministic policy whose joint state (all
positions + all previous actions, which is everything its observations depend on) repeats is
in a cycle it can never leave: the episode is stopped there and counted as a failure at the
step limit, with its bounces extrapolated over the cycle to the limit, so the record equals
what running to the limit would give.

Planners: :func:`tirl_phys.experts.solve` under the time limit; the plan is judged by
:func:`tirl_phys.judge.first_violation` (the shared step rules replay it) and counts as
solved only if it is valid (rule-valid, every agent on its goal at the end) and fits the step limit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .. import experts
from ..grid.env import BatchGridEnv
from ..judge import ERROR, SOLVED, TIMEOUT, first_violation
from ..plan import Plan
from ..rollout import RepeatDetector, new_decision_state
from ..scenario import Scenario
from . import records as R
from .records import CaseRecord
from .streams import BatchActor, case_rng


def policy_episodes(
    scenarios: Sequence[Scenario],
    cases: Sequence[int],
    policy,
    max_steps: int,
    *,
    run: str = "main",
    seed: int | None = None,
    deterministic: bool = False,
    map_size: int | str | None = None,
    on_record: Callable[[CaseRecord], None] | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> list[CaseRecord]:
    """Evaluate ``policy`` on a batch of cases of one setting; records in the order cases finish.

    ``seed`` None: the policy gets ``rng=None``; otherwise case k draws from
    ``case_rng(seed, shape, N, k)``.  ``on_progress(x)`` receives progress in cases (fractions
    while episodes run: each case contributes 1 in total).
    """
    env = BatchGridEnv(list(scenarios), max_steps=max_steps, border=policy.border)
    B, N, L = env.batch_size, env.num_agents, env.max_steps
    cases = np.asarray(cases, dtype=np.int64)
    label = (
        map_size
        if map_size is not None
        else (env.shape[0] if env.shape[0] == env.shape[1] else f"{env.shape[0]}x{env.shape[1]}")
    )
    gens = None if seed is None else [case_rng(seed, env.shape, N, int(k)) for k in cases]
    actor = BatchActor(policy, gens, N)
    obs = env.reset()
    shield_state = new_decision_state(policy, B, N)  # the collision shield's priorities (None without one)

    bounces = np.zeros(B, dtype=np.int64)
    # arrival[b, i]: 1 + the last time index at which agent i was off its goal (0 if never): its cost
    arrival = np.where(np.all(env.positions == env.goals, axis=-1), 0, 1).astype(np.int64)  # [B, N]
    recorded = np.zeros(B, dtype=bool)
    repeat: dict[int, tuple[int, int, int]] = {}  # b -> (repeat_at, period, bounces at the limit)
    stuck: RepeatDetector | None = None
    step_bounces: list[list[int]] | None = None
    if deterministic:
        stuck = RepeatDetector(B)
        for b in range(B):
            stuck.visit(b, env.positions[b], env.prev_actions[b], 0)
        step_bounces = [[] for _ in range(B)]
    out: list[CaseRecord] = []
    progress = 0.0

    def emit(b: int) -> None:
        rec = _case_record(env, b, run, seed, label, int(cases[b]), scenarios[b].name, arrival, bounces, repeat)
        recorded[b] = True
        out.append(rec)
        if on_record is not None:
            on_record(rec)

    for b in np.flatnonzero(~env.active):  # solved at t = 0
        emit(int(b))
    while env.active.any():
        act = np.flatnonzero(env.active)  # [A]
        sub = obs.take(act).flat()  # [A*N, ...]
        actions = np.zeros((B, N), dtype=np.int64)
        joint = None
        if shield_state is not None:  # the collision shield decides from the joint state of the active cases
            joint = (env.positions[act], env.goals[act], env.obstacles[act], shield_state)
        actions[act] = actor.act(sub, act, joint).reshape(len(act), N)
        obs, _, _, bounced = env.step(actions)
        nb = bounced.sum(axis=1)  # [B], zero for frozen cases
        bounces += nb
        off = np.any(env.positions != env.goals, axis=-1)  # [B, N]
        moved = np.zeros(B, dtype=bool)
        moved[act] = True
        arrival = np.where(off & moved[:, None], env.steps[:, None] + 1, arrival)
        if deterministic:
            _stop_repeats(env, act, nb, stuck, step_bounces, bounces, repeat)
        finished = ~env.active & ~recorded
        for b in np.flatnonzero(finished):
            emit(int(b))
        if on_progress is not None:
            now = float(np.where(recorded, 1.0, env.steps / L).sum())
            on_progress(now - progress)
            progress = now
    return out


def _case_record(env, b: int, run, seed, label, case: int, name: str, arrival, bounces, repeat) -> CaseRecord:
    """How case ``b`` of the batch ended: solved (its steps and sum of costs), repeating, or at the step limit."""
    N, L = env.num_agents, env.max_steps
    if env.done[b]:
        steps, soc = int(env.steps[b]), int(arrival[b].sum())
        return CaseRecord(run, seed, label, N, case, name, True, steps, L, soc, int(bounces[b]), R.SOLVED)
    if b in repeat:
        at, period, total = repeat[b]
        return CaseRecord(
            run, seed, label, N, case, name, False, L, L, None, total, R.REPEAT, repeat_at=at, period=period
        )
    return CaseRecord(run, seed, label, N, case, name, False, L, L, None, int(bounces[b]), R.LIMIT)


def _stop_repeats(env, act, nb, stuck: RepeatDetector, step_bounces, bounces, repeat: dict) -> None:
    """A deterministic policy whose joint state repeats never succeeds: freeze the case, and count its bounces
    up to the step limit as the cycle would repeat them (``repeat[b] = (repeat_at, period, bounces)``)."""
    L = env.max_steps
    for b in act.tolist():
        if not env.active[b]:
            continue
        step_bounces[b].append(int(nb[b]))
        t1 = int(env.steps[b])
        t0 = stuck.visit(b, env.positions[b], env.prev_actions[b], t1)
        if t0 is not None:  # the joint state at t1 equals the one at t0: a cycle of t1 - t0 steps
            cycle = step_bounces[b][t0:t1]  # bounces of steps t0+1 .. t1
            rest = L - t1
            total = int(bounces[b]) + (rest // len(cycle)) * sum(cycle) + sum(cycle[: rest % len(cycle)])
            repeat[b] = (t1, t1 - t0, total)
            env.stop(np.arange(env.batch_size) == b)  # freeze it: the env steps only active cases


def call_planner(scenario: Scenario, solver: str, epsilon: float | None, time_limit: float, **options):
    """(plan or None, status, reason) from :mod:`tirl_phys.experts` (``solve_detailed`` where it exists).

    ``options`` (``max_steps``, ``refine``) go to ``solve_detailed``; None values are left out.
    """
    eps = 10.0 if epsilon is None else float(epsilon)
    options = {k: v for k, v in options.items() if v is not None}
    detailed = getattr(experts, "solve_detailed", None)
    if detailed is not None:
        res = detailed(scenario, solver, eps, float(time_limit), **options)
        return res.plan, res.status, res.reason
    plan = experts.solve(scenario, solver, eps, float(time_limit))
    return plan, (SOLVED if plan is not None else TIMEOUT), None


def planner_case(
    scenario: Scenario,
    case: int,
    solver: str,
    epsilon: float | None,
    time_limit: float,
    max_steps: int,
    map_size: int | str,
    planner: Callable = call_planner,
    refine: float | None = None,
) -> CaseRecord:
    """Solve one case with a planner and judge the plan (see the module docstring).

    ``planner(scenario, solver, epsilon, time_limit, **options) -> (plan | None, status, reason)``;
    options: ``max_steps`` for PIBT (its livelock limit is the evaluation's step limit), ``refine``
    for LaCAM* when given.
    """
    t0 = time.perf_counter()
    options = {}
    if solver == "pibt":
        options["max_steps"] = int(max_steps)
    if refine is not None:
        options["refine"] = float(refine)
    try:
        plan, status, reason = planner(scenario, solver, epsilon, time_limit, **options)
    except Exception as exc:  # a planner bug must not end the whole evaluation; it is recorded
        plan, status, reason = None, ERROR, f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    base = dict(
        run="main",
        seed=None,
        map_size=map_size,
        agents=scenario.num_agents,
        case=int(case),
        name=scenario.name,
        limit=int(max_steps),
        wall_s=round(wall, 4),
    )
    fail = dict(success=False, steps=int(max_steps), soc=None, bounces=0)
    if plan is None:
        end = R.TIMEOUT if status == TIMEOUT else R.NO_SOLUTION
        return CaseRecord(**fail, end=end, detail=reason, **base)
    why = first_violation(scenario, plan)
    if why is not None:
        return CaseRecord(**fail, end=R.INVALID, detail=why, **base)
    at_goal = np.all(plan.positions == scenario.goals[None], axis=(1, 2))  # [T+1]
    T = int(np.argmax(at_goal))  # the env would end the episode at the first all-on-goal time
    if T > max_steps:
        return CaseRecord(**fail, end=R.OVER_LIMIT, detail=f"the plan needs {T} steps", **base)
    soc = Plan(plan.positions[: T + 1]).sum_of_costs(scenario.goals)
    return CaseRecord(success=True, steps=T, soc=int(soc), bounces=0, end=R.SOLVED, **base)
