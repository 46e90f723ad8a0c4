"""The one plan judge and the one planner-status vocabulary.

A plan is valid iff the shared step rules (:func:`tirl_phys.rules.step_batch`, all time steps
as one batch) replay it exactly, with no bounce, and it ends with every agent on its goal.
The direct checks below only name *why* a step fails (wrong start, a jump, off the map, into
an obstacle, a vertex or swap conflict, not all on goals at the end).

Everything that judges a plan uses this module: the experts' tests and ``tirl-phys plan``
(:func:`validate`), evaluation (:func:`first_violation`), training demos (:func:`is_valid`),
the physics executor (:func:`executable_violations`: the faults a robot cannot even try) and
the physics audit (:func:`conflicts` and :func:`rule_replay`).

Statuses: a planner reports ``solved``, ``timeout`` or ``no_solution``
(:data:`PLANNER_STATUSES`); whoever judges the plan adds ``invalid``, and ``error`` is a
planner that raised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .plan import Plan
from .rules import NUM_ACTIONS, action_between, step_batch
from .scenario import Scenario

# ---------------------------------------------------------------- statuses
SOLVED = "solved"  # a plan that ends with every agent on its goal
TIMEOUT = "timeout"  # no plan within the time (or search) budget
NO_SOLUTION = "no_solution"  # the planner proved that none exists (or its search ran empty)
INVALID = "invalid"  # a plan came back but the judge refuses it
ERROR = "error"  # the planner raised
PLANNER_STATUSES = (SOLVED, TIMEOUT, NO_SOLUTION)  # what a planner itself reports
STATUSES = PLANNER_STATUSES + (INVALID, ERROR)

# ---------------------------------------------------------------- violations
KINDS = ("wrong_start", "not_adjacent", "off_map", "obstacle", "vertex_conflict", "swap_conflict", "not_at_goal")
EXECUTABLE = ("wrong_start", "not_adjacent", "off_map")  # faults that make a plan impossible to drive at all


@dataclass(frozen=True)
class Violation:
    """One fault of a plan: ``agent`` index, ``time`` index into plan.positions, ``kind`` (see KINDS)."""

    agent: int
    time: int
    kind: str
    message: str

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True)
class Conflict:
    """A conflict found in the cells alone: ``time`` index into positions, ``kind``, the agents, the cell.

    kind: "off_map" | "obstacle" (one agent, its cell), "vertex" (all agents on the cell, ascending),
    "jump" (one agent, the cell it jumped to), "swap" (agents [i, j], i < j, the cell i enters).
    A jump or swap at ``time`` t is the move t-1 -> t.
    """

    time: int
    kind: str
    agents: tuple[int, ...]
    cell: tuple[int, int]


def _cell(p) -> str:
    return f"({int(p[0])}, {int(p[1])})"


def _inside(pos: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    H, W = shape
    return (pos[..., 0] >= 0) & (pos[..., 0] < H) & (pos[..., 1] >= 0) & (pos[..., 1] < W)


def conflicts(positions: np.ndarray, obstacles: np.ndarray) -> list[Conflict]:
    """Every conflict in a cell sequence int[T+1, N, 2] on the map ``obstacles`` bool[H, W], by (time, kind)."""
    pos = np.asarray(positions, dtype=np.int64)  # [T+1, N, 2]
    inside = _inside(pos, obstacles.shape)  # [T+1, N]
    blocked = np.zeros_like(inside)
    blocked[inside] = obstacles[pos[..., 0][inside], pos[..., 1][inside]]
    jumps = np.zeros_like(inside)
    jumps[1:] = action_between(pos[:-1], pos[1:]) < 0
    flat = [list(map(tuple, step)) for step in pos.tolist()]  # [T+1][N] (row, col)
    out: list[Conflict] = []
    for t in range(pos.shape[0]):
        for i in np.flatnonzero(jumps[t]):
            out.append(Conflict(t, "jump", (int(i),), flat[t][i]))
        for i in np.flatnonzero(~inside[t] | blocked[t]):
            out.append(Conflict(t, "off_map" if not inside[t, i] else "obstacle", (int(i),), flat[t][i]))
        groups: dict[tuple[int, int], list[int]] = {}
        for i, c in enumerate(flat[t]):
            groups.setdefault(c, []).append(i)
        for c in sorted(c for c, g in groups.items() if len(g) > 1):
            out.append(Conflict(t, "vertex", tuple(groups[c]), c))
        if t == 0:
            continue
        prev = {c: i for i, c in enumerate(flat[t - 1])}
        for i in range(pos.shape[1]):
            a, b = flat[t - 1][i], flat[t][i]
            j = prev.get(b)
            if a != b and j is not None and j > i and flat[t][j] == a:
                out.append(Conflict(t, "swap", (i, j), b))
    return out


def rule_replay(
    positions: np.ndarray, actions: np.ndarray, obstacles: np.ndarray, goals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replay every step of a cell sequence through the shared rules, all steps as one batch.

    Returns (steps int[R], differs bool[R, N], bounced bool[R, N]): the steps that could be replayed
    (all cells on the map, every action a valid index) and, per agent, whether the rules take it to
    another cell than the sequence's next one, and whether they refused its move.
    """
    pos = np.asarray(positions, dtype=np.int64)  # [T+1, N, 2]
    act = np.asarray(actions, dtype=np.int64)  # [T, N]
    inside = _inside(pos, obstacles.shape)  # [T+1, N]
    ok = inside[:-1].all(axis=1) & inside[1:].all(axis=1) & ((act >= 0) & (act < NUM_ACTIONS)).all(axis=1)  # [T]
    rows = np.flatnonzero(ok)  # [R]
    if not len(rows):
        none = np.zeros((0, pos.shape[1]), dtype=bool)
        return rows, none, none
    res = step_batch(obstacles, pos[rows], np.broadcast_to(goals, pos[rows].shape), act[rows])
    return rows, np.any(res.positions != pos[rows + 1], axis=-1), res.bounced  # [R], [R, N], [R, N]


def validate(scenario: Scenario, plan: Plan) -> list[Violation]:
    """All violations of ``plan`` on ``scenario``, sorted by (time, agent, kind); [] iff the plan is valid."""
    pos = np.asarray(plan.positions, dtype=np.int64)  # [T+1, N, 2]
    act = np.asarray(plan.actions, dtype=np.int64)  # [T, N]
    N = scenario.num_agents
    if pos.shape[1] != N:
        raise InputError(f"the plan has {pos.shape[1]} agents but scenario {scenario.name!r} has {N}")
    H, W = scenario.shape
    T = pos.shape[0] - 1
    out: list[Violation] = []

    for i in np.flatnonzero(np.any(pos[0] != scenario.starts, axis=-1)):
        msg = f"agent {i} starts on {_cell(pos[0, i])}, not on its start {_cell(scenario.starts[i])}"
        out.append(Violation(int(i), 0, "wrong_start", msg))

    # Moves: each step must be the stated action, and the action a wait or a 4-neighbour move.
    derived = action_between(pos[:-1], pos[1:])  # [T, N], -1 for a jump
    bad_move = (derived < 0) | (act != derived) | (act < 0) | (act >= NUM_ACTIONS)
    for t, i in zip(*np.nonzero(bad_move)):
        a, b = pos[t, i], pos[t + 1, i]
        what = "is not a wait or a 4-neighbour move" if derived[t, i] < 0 else f"does not match action {act[t, i]}"
        msg = f"agent {i} moves {_cell(a)} -> {_cell(b)} at t={t}: {what}"
        out.append(Violation(int(i), int(t + 1), "not_adjacent", msg))

    named: set[tuple[int, int]] = set()  # (time, agent) already blamed on a conflict
    faulty_cells = np.zeros(pos.shape[:2], dtype=bool)  # [T+1, N]
    for c in conflicts(pos, scenario.obstacles):
        t = c.time
        if c.kind == "off_map":
            faulty_cells[t, c.agents[0]] = True
            msg = f"agent {c.agents[0]} at t={t} is at {_cell(c.cell)}, off the {H}x{W} map"
            out.append(Violation(c.agents[0], t, "off_map", msg))
        elif c.kind == "obstacle":
            faulty_cells[t, c.agents[0]] = True
            msg = f"agent {c.agents[0]} at t={t} is at {_cell(c.cell)}, an obstacle"
            out.append(Violation(c.agents[0], t, "obstacle", msg))
        elif c.kind == "vertex":
            named.update((t, a) for a in c.agents)
            j = c.agents[0]
            for i in c.agents[1:]:
                msg = f"agents {j} and {i} are both at {_cell(c.cell)} at t={t}"
                out.append(Violation(i, t, "vertex_conflict", msg))
        elif c.kind == "swap":
            i, j = c.agents
            named.update({(t, i), (t, j)})
            msg = f"agents {i} and {j} swap {_cell(pos[t - 1, i])} <-> {_cell(pos[t - 1, j])} at t={t - 1}->{t}"
            out.append(Violation(i, t, "swap_conflict", msg))
        # jumps are the not_adjacent violations above

    # The replay through the shared rules decides validity.  Steps whose cells or moves are
    # already faulty are not fed to the rules; on the others, anything the rules bounce that the
    # checks above did not name is the vertex conflict the rules resolved.
    rows, differs, bounced = rule_replay(pos, act, scenario.obstacles, scenario.goals)
    for r, i in zip(*np.nonzero(differs | bounced)):
        t = int(rows[r])
        if faulty_cells[t].any() or faulty_cells[t + 1].any() or bad_move[t].any() or (t + 1, int(i)) in named:
            continue
        msg = (
            f"agent {i} is bounced by the step rules at t={t}->{t + 1} "
            f"(moving {_cell(pos[t, i])} -> {_cell(pos[t + 1, i])})"
        )
        out.append(Violation(int(i), t + 1, "vertex_conflict", msg))

    for i in np.flatnonzero(np.any(pos[-1] != scenario.goals, axis=-1)):
        msg = f"agent {i} ends at {_cell(pos[-1, i])}, not on its goal {_cell(scenario.goals[i])}"
        out.append(Violation(int(i), T, "not_at_goal", msg))
    out.sort(key=lambda v: (v.time, v.agent, KINDS.index(v.kind)))
    return out


def is_valid(scenario: Scenario, plan: Plan) -> bool:
    """Whether ``plan`` is rule-valid from the scenario's starts and ends on its goals (agent count must match)."""
    return plan.num_agents == scenario.num_agents and not validate(scenario, plan)


def first_violation(scenario: Scenario, plan: Plan) -> str | None:
    """None for a valid plan, else its first fault as one line (a wrong agent count included)."""
    if plan.num_agents != scenario.num_agents:
        return f"the plan has {plan.num_agents} agents, the scenario {scenario.num_agents}"
    bad = validate(scenario, plan)
    return bad[0].message if bad else None


def executable_violations(scenario: Scenario, plan: Plan) -> list[Violation]:
    """The faults that make a plan impossible to drive (wrong start, a jump, off the map): a robot can try the rest.

    An executor drives conflicting plans literally (so that an illegal plan really collides), but not these.
    """
    if plan.num_agents != scenario.num_agents:
        raise InputError(f"the plan has {plan.num_agents} agents, the scenario {scenario.num_agents}")
    return [v for v in validate(scenario, plan) if v.kind in EXECUTABLE]


__all__ = [
    "ERROR",
    "EXECUTABLE",
    "INVALID",
    "KINDS",
    "NO_SOLUTION",
    "PLANNER_STATUSES",
    "SOLVED",
    "STATUSES",
    "TIMEOUT",
    "Conflict",
    "Violation",
    "conflicts",
    "executable_violations",
    "first_violation",
    "is_valid",
    "rule_replay",
    "validate",
]
