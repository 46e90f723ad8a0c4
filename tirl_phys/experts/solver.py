"""One entry point for all planners: ``solve`` (Plan or None) and ``solve_detailed`` (with the reason)."""

from __future__ import annotations

import math

from ..errors import InputError
from ..plan import Plan
from ..scenario import Scenario
from .result import CLOCKS, SolveResult

SOLVERS = ("odrmstar", "cbs")


def solve_detailed(
    scenario: Scenario,
    solver: str = "odrmstar",
    epsilon: float = 10.0,
    time_limit: float = 10.0,
    clock: str = "wall",
) -> SolveResult:
    """Plan ``scenario`` with ``solver`` ("odrmstar" with inflation ``epsilon`` >= 1, or optimal "cbs").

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
    if solver == "odrmstar":
        if not (math.isfinite(epsilon) and epsilon >= 1.0):
            raise InputError(f"epsilon must be a finite number >= 1, got {epsilon}")
        from .odrmstar import solve_odrmstar

        return solve_odrmstar(scenario, epsilon=epsilon, time_limit=time_limit, clock=clock)
    if solver == "cbs":
        from .cbs import solve_cbs

        return solve_cbs(scenario, time_limit=time_limit, clock=clock)
    raise InputError(f"unknown solver {solver!r} (choose from {', '.join(SOLVERS)})")


def solve(
    scenario: Scenario,
    solver: str = "odrmstar",
    epsilon: float = 10.0,
    time_limit: float = 10.0,
) -> Plan | None:
    """A collision-free plan that ends with every agent on its goal, or None on timeout / no solution."""
    return solve_detailed(scenario, solver, epsilon, time_limit).plan
