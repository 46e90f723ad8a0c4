"""Expert and classical planners: ODrM* (the imitation expert), optimal CBS, and plan validation.

from tirl_phys.experts import solve, solve_detailed, validate
plan = solve(scenario, solver="odrmstar", epsilon=10.0, time_limit=10.0)  # Plan or None
assert validate(scenario, plan) == []
"""

from .result import SolveResult
from .solver import SOLVERS, solve, solve_detailed
from .validate import KINDS, Violation, is_valid, validate

__all__ = ["KINDS", "SOLVERS", "SolveResult", "Violation", "is_valid", "solve", "solve_detailed", "validate"]
