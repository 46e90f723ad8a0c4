"""What a planner hands back: the plan (or None) with its status, reason and effort."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..judge import PLANNER_STATUSES as STATUSES
from ..plan import Plan

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}  # what a time limit is measured in


class SearchTimeout(Exception):
    """Raised inside a search when the wall-clock deadline (or the vertex budget) is exhausted."""


class NoSolution(Exception):
    """Raised inside a search when its open list runs empty: the (sub)problem has no solution."""


@dataclass(frozen=True)
class SolveResult:
    """Outcome of one planner call.

    plan: the collision-free plan ending with every agent on its goal, or None;
    status: "solved" | "timeout" | "no_solution"; reason: one human-readable line;
    elapsed: wall-clock seconds; expanded: search vertices (ODrM*, all levels) or constraint-tree
    nodes (CBS) expanded; cost: the solver's own objective (ODrM*: moves + off-goal waits; CBS:
    sum of costs), None when unsolved; cpu: CPU seconds of this process during the call (what
    the call costs on a dedicated core when the machine is shared).
    """

    plan: Plan | None
    status: str
    reason: str
    elapsed: float
    expanded: int
    solver: str
    cost: float | None = None
    cpu: float = 0.0

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if (self.plan is None) != (self.status != "solved"):
            raise ValueError("a plan is given exactly when the status is 'solved'")

    @property
    def solved(self) -> bool:
        return self.status == "solved"


def plan_from_cells(cells: list[tuple[int, ...]], width: int, solver: str, info: dict) -> Plan:
    """Joint states as flat cell ids (r * W + c), one tuple per time step -> Plan (positions int[T+1, N, 2])."""
    flat = np.asarray(cells, dtype=np.int64)  # [T+1, N]
    positions = np.stack([flat // width, flat % width], axis=-1)  # [T+1, N, 2]
    return Plan(positions, None, solver, info)
