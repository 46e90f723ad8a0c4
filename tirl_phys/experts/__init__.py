"""Planners: ODrM* (the imitation expert), optimal CBS, PIBT, LaCAM (LaCAM*) and the portfolio.

from tirl_phys.experts import solve, solve_detailed
from tirl_phys.validate import validate
plan = solve(scenario, solver="odrmstar", epsilon=10.0, time_limit=10.0)  # Plan or None
assert validate(scenario, plan) == []
plan = solve(scenario, solver="portfolio")  # ODrM*, then LaCAM when ODrM* runs out of time

pibt_step(obstacles, positions, preferences, priorities) -> actions: one collision-free joint
step from given action preferences (e.g. a policy's), the core of a PIBT shield.

The plan judge lives in :mod:`tirl_phys.judge` (also importable as ``tirl_phys.validate``); ``KINDS``,
``Violation``, ``is_valid`` and ``validate`` are re-exported here for code written against 0.1
(``from tirl_phys.experts import validate``).
"""

from ..judge import KINDS, Violation, is_valid, validate
from .pibt import pibt_step
from .result import SolveResult
from .solver import SOLVERS, solve, solve_detailed

__all__ = [
    "KINDS",
    "SOLVERS",
    "SolveResult",
    "Violation",
    "is_valid",
    "pibt_step",
    "solve",
    "solve_detailed",
    "validate",
]
