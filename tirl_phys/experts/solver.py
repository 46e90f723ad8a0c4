"""One entry point for all planners: ``solve`` (Plan or None) and ``solve_detailed`` (with the reason)."""

from __future__ import annotations

import math
from dataclasses import replace

from ..errors import InputError
from ..plan import Plan
from ..scenario import Scenario
from .result import CLOCKS, SolveResult

SOLVERS = ("odrmstar", "cbs", "pibt", "lacam", "portfolio", "priority")
PORTFOLIO_SHARE = 0.5  # of the time limit that the portfolio gives ODrM* before it turns to LaCAM


def solve_detailed(
    scenario: Scenario,
    solver: str = "odrmstar",
    epsilon: float = 10.0,
    time_limit: float = 10.0,
    clock: str = "wall",
    *,
    max_steps: int | None = None,
    refine: float = 0.0,
    seed: int = 0,
) -> SolveResult:
    """Plan ``scenario`` with ``solver`` (one of :data:`SOLVERS`).

    - "odrmstar": ODrM* with inflation ``epsilon`` >= 1; "cbs": optimal CBS;
    - "pibt": PIBT as a planner (not complete: a livelock past ``max_steps``, default the map's
      step limit, is a ``timeout``); "lacam": LaCAM with PIBT (complete; ``refine`` > 0 seconds of
      LaCAM* refinement after the first solution); ``seed``: their random tie-breaks;
    - "priority": prioritised planning in index order (agent 0 first; not complete: an order without a
      plan is ``no_solution`` for that order), the labeller of the right-of-way policy ``tirl_p``;
    - "portfolio": ODrM* for :data:`PORTFOLIO_SHARE` of the time limit, then LaCAM for the rest
      when ODrM* ran out of time (an ODrM* proof of unsolvability is final).

    Returns within about ``time_limit`` seconds of ``clock`` ("wall", or "cpu": this
    process's CPU time, for benchmarks on a shared machine); a timeout or an unsolvable
    instance comes back as a status with a reason, never as an exception.  Bad arguments
    raise :class:`~tirl_phys.errors.InputError`.
    """
    if not isinstance(scenario, Scenario):
        raise InputError(f"expected a Scenario, got {type(scenario).__name__}")
    try:
        epsilon = float(epsilon)
        time_limit = float(time_limit)
    except (TypeError, ValueError):
        raise InputError("epsilon and time_limit must be numbers") from None
    if not (math.isfinite(time_limit) and time_limit > 0):
        raise InputError(f"time_limit must be a positive number of seconds, got {time_limit}")
    if clock not in CLOCKS:
        raise InputError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    if solver in ("odrmstar", "portfolio") and not (math.isfinite(epsilon) and epsilon >= 1.0):
        raise InputError(f"epsilon must be a finite number >= 1, got {epsilon}")
    if max_steps is not None and not (isinstance(max_steps, int) and max_steps > 0):
        raise InputError(f"max_steps must be a positive integer, got {max_steps!r}")
    if not (math.isfinite(refine) and refine >= 0):
        raise InputError(f"refine must be a number of seconds >= 0, got {refine}")
    if solver == "odrmstar":
        from .odrmstar import solve_odrmstar

        return solve_odrmstar(scenario, epsilon=epsilon, time_limit=time_limit, clock=clock)
    if solver == "cbs":
        from .cbs import solve_cbs

        return solve_cbs(scenario, time_limit=time_limit, clock=clock)
    if solver == "pibt":
        from .pibt import solve_pibt

        return solve_pibt(scenario, time_limit=time_limit, max_steps=max_steps, clock=clock, seed=seed)
    if solver == "lacam":
        from .lacam import solve_lacam

        return solve_lacam(scenario, time_limit=time_limit, clock=clock, refine=refine, seed=seed)
    if solver == "priority":
        from .priority import solve_priority

        return solve_priority(scenario, time_limit=time_limit, clock=clock, max_steps=max_steps)
    if solver == "portfolio":
        return _portfolio(scenario, epsilon, time_limit, clock, refine, seed)
    raise InputError(f"unknown solver {solver!r} (choose from {', '.join(SOLVERS)})")


def _portfolio(scenario: Scenario, epsilon: float, time_limit: float, clock: str, refine: float, seed: int):
    """ODrM* first (near-optimal plans); LaCAM on the rest of the time when ODrM* runs out of it."""
    from .lacam import solve_lacam
    from .odrmstar import solve_odrmstar

    first = solve_odrmstar(scenario, epsilon=epsilon, time_limit=PORTFOLIO_SHARE * time_limit, clock=clock)
    if first.status != "timeout":
        return replace(first, solver="portfolio", reason=f"odrmstar: {first.reason}")
    spent = first.cpu if clock == "cpu" else first.elapsed
    second = solve_lacam(scenario, time_limit=max(time_limit - spent, 1e-3), clock=clock, refine=refine, seed=seed)
    return replace(
        second,
        solver="portfolio",
        reason=f"odrmstar timed out after {spent:.2f} s; lacam: {second.reason}",
        elapsed=first.elapsed + second.elapsed,
        cpu=first.cpu + second.cpu,
        expanded=first.expanded + second.expanded,
    )


def solve(
    scenario: Scenario,
    solver: str = "odrmstar",
    epsilon: float = 10.0,
    time_limit: float = 10.0,
    **options,
) -> Plan | None:
    """A collision-free plan that ends with every agent on its goal, or None on timeout / no solution.

    ``options``: ``clock``, ``max_steps``, ``refine``, ``seed`` as in :func:`solve_detailed`.
    """
    return solve_detailed(scenario, solver, epsilon, time_limit, **options).plan
