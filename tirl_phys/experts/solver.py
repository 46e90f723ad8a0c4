"""The planner registry and the one entry point for all planners: ``solve`` (Plan or None), ``solve_detailed``.

A new planner is one module in ``experts/`` with a ``solve_NAME(scenario, ...) -> SolveResult`` and one
:class:`Planner` entry in :data:`PLANNERS` below (plus its test): every command's ``--solver`` choices, the
``eval`` spec syntax (``NAME[:OPTION]``) and the docs read this table.

Names a ``--solver`` takes beside the planners: the hand-written baselines (``greedy``, ``random``:
:data:`tirl_phys.baselines.BASELINES`, policies without learning) and :data:`EXECUTOR_ALIASES` (``orca``: no
plan, the robots avoid each other on the AGVs, so it names a physics executor, not a planner).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from ..baselines import BASELINES
from ..errors import InputError
from ..plan import Plan
from ..scenario import Scenario
from .cbs import solve_cbs
from .lacam import solve_lacam
from .odrmstar import solve_odrmstar
from .pibt import solve_pibt
from .priority import solve_priority
from .result import CLOCKS, SolveResult

PORTFOLIO_SHARE = 0.5  # of the time limit that the portfolio gives ODrM* before it turns to LaCAM
DEFAULT_EPSILON = 10.0  # ODrM*'s inflation when ``odrmstar`` / ``portfolio`` come without ``:EPS``

#: ``--solver`` names that select a physics executor rather than a planner (simulate, validate, eval-physics)
EXECUTOR_ALIASES = ("orca",)


@dataclass(frozen=True)
class Request:
    """What every planner may use; each takes the fields it understands (see :func:`solve_detailed`)."""

    epsilon: float
    time_limit: float
    clock: str
    max_steps: int | None
    refine: float
    seed: int


@dataclass(frozen=True)
class Planner:
    """One registry entry: the name ``--solver`` takes, what ``NAME:X`` sets, and the call that plans."""

    name: str
    summary: str  # one line for help texts and the docs
    #: what the text after ``NAME:`` sets: "EPS" (ODrM*'s inflation, >= 1), "REFINE" (seconds of LaCAM*
    #: refinement after the first solution, >= 0) or None (the planner takes no option)
    option: str | None
    complete: bool  # finds a plan whenever one exists (given time)
    run: Callable[[Scenario, Request], SolveResult]

    @property
    def syntax(self) -> str:
        """``odrmstar[:EPS]``, ``cbs``, ...: how the spec is written."""
        return f"{self.name}[:{self.option}]" if self.option else self.name


@dataclass(frozen=True)
class PlannerSpec:
    """A parsed ``NAME[:OPTION]`` spec: the planner and the option it sets (None where it has none)."""

    name: str
    epsilon: float | None = None  # "EPS" planners (odrmstar, portfolio): always set, default DEFAULT_EPSILON
    refine: float | None = None  # "REFINE" planners (lacam): None when 0

    @property
    def label(self) -> str:
        """The spec as reports name it: ``odrmstar:10``, ``lacam:2``, ``cbs``."""
        if self.epsilon is not None:
            return f"{self.name}:{self.epsilon:g}"
        if self.refine:
            return f"{self.name}:{self.refine:g}"
        return self.name


def _portfolio(scenario: Scenario, r: Request) -> SolveResult:
    """ODrM* first (near-optimal plans); LaCAM on the rest of the time when ODrM* runs out of it."""
    first = solve_odrmstar(scenario, epsilon=r.epsilon, time_limit=PORTFOLIO_SHARE * r.time_limit, clock=r.clock)
    if first.status != "timeout":
        return replace(first, solver="portfolio", reason=f"odrmstar: {first.reason}")
    spent = first.cpu if r.clock == "cpu" else first.elapsed
    second = solve_lacam(
        scenario, time_limit=max(r.time_limit - spent, 1e-3), clock=r.clock, refine=r.refine, seed=r.seed
    )
    return replace(
        second,
        solver="portfolio",
        reason=f"odrmstar timed out after {spent:.2f} s; lacam: {second.reason}",
        elapsed=first.elapsed + second.elapsed,
        cpu=first.cpu + second.cpu,
        expanded=first.expanded + second.expanded,
    )


#: the planners, in the order help texts list them
PLANNERS: dict[str, Planner] = {
    p.name: p
    for p in (
        Planner(
            "odrmstar",
            "ODrM*, bounded-suboptimal with inflation EPS (default 10): the imitation expert",
            "EPS",
            True,
            lambda s, r: solve_odrmstar(s, epsilon=r.epsilon, time_limit=r.time_limit, clock=r.clock),
        ),
        Planner("cbs", "optimal CBS", None, True, lambda s, r: solve_cbs(s, time_limit=r.time_limit, clock=r.clock)),
        Planner(
            "pibt",
            "PIBT as a planner (not complete: a livelock past the step limit is a timeout)",
            None,
            False,
            lambda s, r: solve_pibt(s, time_limit=r.time_limit, max_steps=r.max_steps, clock=r.clock, seed=r.seed),
        ),
        Planner(
            "lacam",
            "LaCAM with PIBT (complete); REFINE seconds of LaCAM* refinement after the first solution",
            "REFINE",
            True,
            lambda s, r: solve_lacam(s, time_limit=r.time_limit, clock=r.clock, refine=r.refine, seed=r.seed),
        ),
        Planner(
            "portfolio",
            f"ODrM* for {PORTFOLIO_SHARE:g} of the time limit, then LaCAM for the rest",
            "EPS",
            True,
            _portfolio,
        ),
        Planner(
            "priority",
            "prioritised planning in index order (agent 0 first; not complete), the labeller of tirl_p",
            None,
            False,
            lambda s, r: solve_priority(s, time_limit=r.time_limit, clock=r.clock, max_steps=r.max_steps),
        ),
    )
}
SOLVERS = tuple(PLANNERS)  # the planner names (the 0.1 name of this list)


def solver_choices(*, baselines: bool = False, executors: bool = False) -> tuple[str, ...]:
    """The ``--solver`` choices of a command: every planner, plus the baselines and/or the executor aliases."""
    return SOLVERS + (tuple(BASELINES) if baselines else ()) + (EXECUTOR_ALIASES if executors else ())


def planner_syntax() -> list[str]:
    """``["odrmstar[:EPS]", "cbs", ...]``: the spec of every planner, for help texts and errors."""
    return [p.syntax for p in PLANNERS.values()]


def parse_planner(text: str) -> PlannerSpec | None:
    """``NAME[:OPTION]`` -> :class:`PlannerSpec`; None when NAME is no planner; InputError on a bad option."""
    head, _, arg = str(text).strip().partition(":")
    planner = PLANNERS.get(head)
    if planner is None:
        return None
    if planner.option is None:
        if arg:
            raise InputError(f"{head} takes no parameter, got {text!r}")
        return PlannerSpec(head)
    if planner.option == "REFINE":
        try:
            refine = float(arg) if arg else 0.0
        except ValueError:
            raise InputError(f"{head}:REFINE needs a number of seconds, got {arg!r}") from None
        if not (refine >= 0.0 and refine != float("inf")):
            raise InputError(f"{head}'s refinement time must be >= 0 seconds, got {refine}")
        return PlannerSpec(head, refine=refine or None)
    try:
        eps = float(arg) if arg else DEFAULT_EPSILON
    except ValueError:
        raise InputError(f"{head}:EPS needs a number, got {arg!r}") from None
    if not eps >= 1.0:
        raise InputError(f"ODrM*'s inflation must be >= 1, got {eps}")
    return PlannerSpec(head, epsilon=eps)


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
    """Plan ``scenario`` with ``solver`` (a name in :data:`PLANNERS`).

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
    planner = PLANNERS.get(solver)
    if planner is not None and planner.option == "EPS" and not (math.isfinite(epsilon) and epsilon >= 1.0):
        raise InputError(f"epsilon must be a finite number >= 1, got {epsilon}")
    if max_steps is not None and not (isinstance(max_steps, int) and max_steps > 0):
        raise InputError(f"max_steps must be a positive integer, got {max_steps!r}")
    if not (math.isfinite(refine) and refine >= 0):
        raise InputError(f"refine must be a number of seconds >= 0, got {refine}")
    if planner is None:
        raise InputError(f"unknown solver {solver!r} (choose from {', '.join(SOLVERS)})")
    return planner.run(scenario, Request(epsilon, time_limit, clock, max_steps, refine, seed))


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
