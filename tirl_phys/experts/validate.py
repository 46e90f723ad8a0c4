"""Plan validation: a plan is valid iff the shared step rules replay it exactly, with no bounce.

The replay goes through :func:`tirl_phys.rules.step_batch` (all time steps as one batch);
the direct checks below only name *why* a step fails (wrong start, a jump, off the map,
into an obstacle, a vertex or swap conflict, not all on goals at the end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..plan import Plan
from ..rules import NUM_ACTIONS, action_between, step_batch
from ..scenario import Scenario

KINDS = ("wrong_start", "not_adjacent", "off_map", "obstacle", "vertex_conflict", "swap_conflict", "not_at_goal")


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


def validate(scenario: Scenario, plan: Plan) -> list[Violation]:
    """All violations of ``plan`` on ``scenario``, sorted by (time, agent, kind); [] iff the plan is valid."""
    pos = np.asarray(plan.positions, dtype=np.int64)  # [T+1, N, 2]
    act = np.asarray(plan.actions, dtype=np.int64)  # [T, N]
    N = scenario.num_agents
    if pos.shape[1] != N:
        raise InputError(f"the plan has {pos.shape[1]} agents but scenario {scenario.name!r} has {N}")
    H, W = scenario.shape
    obstacles = scenario.obstacles
    out: list[Violation] = []
    cell = lambda p: f"({int(p[0])}, {int(p[1])})"  # noqa: E731

    for i in np.flatnonzero(np.any(pos[0] != scenario.starts, axis=-1)):
        out.append(
            Violation(
                int(i), 0, "wrong_start", f"agent {i} starts at {cell(pos[0, i])}, not {cell(scenario.starts[i])}"
            )
        )

    # Cells: off the map / in an obstacle, at every time index.
    inside = (pos[..., 0] >= 0) & (pos[..., 0] < H) & (pos[..., 1] >= 0) & (pos[..., 1] < W)  # [T+1, N]
    blocked = np.zeros_like(inside)
    blocked[inside] = obstacles[pos[..., 0][inside], pos[..., 1][inside]]
    for t, i in zip(*np.nonzero(~inside)):
        msg = f"agent {i} at t={t} is at {cell(pos[t, i])}, off the {H}x{W} map"
        out.append(Violation(int(i), int(t), "off_map", msg))
    for t, i in zip(*np.nonzero(blocked)):
        out.append(Violation(int(i), int(t), "obstacle", f"agent {i} at t={t} is at {cell(pos[t, i])}, an obstacle"))

    # Moves: each step must be the stated action, and the action a wait or a 4-neighbour move.
    derived = action_between(pos[:-1], pos[1:])  # [T, N], -1 for a jump
    bad_move = (derived < 0) | (act != derived) | (act < 0) | (act >= NUM_ACTIONS)
    for t, i in zip(*np.nonzero(bad_move)):
        a, b = pos[t, i], pos[t + 1, i]
        what = "is not a wait or a 4-neighbour move" if derived[t, i] < 0 else f"does not match action {act[t, i]}"
        out.append(
            Violation(int(i), int(t + 1), "not_adjacent", f"agent {i} moves {cell(a)} -> {cell(b)} at t={t}: {what}")
        )

    # Conflicts named directly from the positions.
    flat = [list(map(tuple, step)) for step in pos.tolist()]  # [T+1][N] (row, col), off-map cells included
    named: set[tuple[int, int]] = set()
    for t in range(pos.shape[0]):
        first: dict[tuple[int, int], int] = {}
        for i, c in enumerate(flat[t]):
            j = first.setdefault(c, i)
            if j != i:
                for a in (j, i):
                    named.add((t, a))
                out.append(
                    Violation(i, t, "vertex_conflict", f"agents {j} and {i} are both at {cell(pos[t, i])} at t={t}")
                )
        if t == 0:
            continue
        prev = {c: i for i, c in enumerate(flat[t - 1])}
        for i in range(N):
            a, b = flat[t - 1][i], flat[t][i]
            j = prev.get(b)
            if a != b and j is not None and j > i and flat[t][j] == a:
                named.update({(t, i), (t, j)})
                out.append(
                    Violation(
                        i,
                        t,
                        "swap_conflict",
                        f"agents {i} and {j} swap {cell(pos[t - 1, i])} <-> {cell(pos[t - 1, j])} at t={t - 1}->{t}",
                    )
                )

    # The replay through the shared rules decides validity.  Steps whose cells or moves are
    # already faulty cannot be fed to the rules; on the others, anything the rules bounce
    # that the checks above did not name is the vertex conflict the rules resolved.
    T = pos.shape[0] - 1
    cells_ok = inside & ~blocked  # [T+1, N]
    rows = np.flatnonzero(cells_ok[:-1].all(axis=1) & cells_ok[1:].all(axis=1) & ~bad_move.any(axis=1))  # [R]
    if len(rows):
        res = step_batch(obstacles, pos[rows], np.broadcast_to(scenario.goals, pos[rows].shape), act[rows])
        differs = np.any(res.positions != pos[rows + 1], axis=-1) | res.bounced  # [R, N]
        for r, i in zip(*np.nonzero(differs)):
            t = int(rows[r])
            if (t + 1, int(i)) not in named:
                out.append(
                    Violation(
                        int(i),
                        t + 1,
                        "vertex_conflict",
                        f"agent {i} is bounced by the step rules at t={t}->{t + 1} (moving {cell(pos[t, i])} -> "
                        f"{cell(pos[t + 1, i])})",
                    )
                )

    for i in np.flatnonzero(np.any(pos[-1] != scenario.goals, axis=-1)):
        out.append(
            Violation(
                int(i),
                T,
                "not_at_goal",
                f"agent {i} ends at {cell(pos[-1, i])}, not on its goal {cell(scenario.goals[i])}",
            )
        )
    out.sort(key=lambda v: (v.time, v.agent, KINDS.index(v.kind)))
    return out


def is_valid(scenario: Scenario, plan: Plan) -> bool:
    return not validate(scenario, plan)


__all__ = ["KINDS", "Violation", "is_valid", "validate"]
