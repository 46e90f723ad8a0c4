"""The planners' view of a scenario: flat cell ids, neighbours, per-agent distances and policies.

Cells are flat ids ``r * W + c`` so that a joint state is a tuple of ints (cheap to hash
and compare in pure-Python searches).  Distances come from :mod:`tirl_phys.distance`
(the project's one BFS); each agent's individually optimal policy is read off its table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..distance import UNREACHABLE, distance_tables
from ..rules import MOVES
from ..scenario import Scenario


def policy_tables(dist: np.ndarray) -> np.ndarray:
    """Next cell of each agent's individually optimal policy: int64[G, H*W] from dist int32[G, H, W].

    From every cell the policy steps to the first neighbour (rules order up, down, left,
    right) that is one step closer to the goal; at the goal, on obstacles and in cells cut
    off from the goal it stays.
    """
    G, H, W = dist.shape
    d = dist.astype(np.int64)
    pad = np.full((G, H + 2, W + 2), int(UNREACHABLE), dtype=np.int64)
    pad[:, 1:-1, 1:-1] = d
    idx = np.arange(H * W, dtype=np.int64).reshape(H, W)
    best = np.broadcast_to(idx, (G, H, W)).copy()  # [G, H, W] next cell, default: stay
    best_d = d.copy()  # distance of the chosen next cell
    for a in range(1, 5):
        dr, dc = (int(v) for v in MOVES[a])
        nd = pad[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]  # [G, H, W] neighbour distance
        better = nd < best_d  # strictly: the first of equally good neighbours wins
        best = np.where(better, idx + dr * W + dc, best)
        best_d = np.where(better, nd, best_d)
    best[dist >= UNREACHABLE] = np.broadcast_to(idx, (G, H, W))[dist >= UNREACHABLE]
    return best.reshape(G, H * W)


@dataclass
class Lattice:
    """Flat-cell facts of one scenario, shared by all sub-searches of one planner call.

    dist[i][cell] is agent i's BFS distance to its goal; policy[i][cell] its next cell.
    """

    height: int
    width: int
    free: list[bool]
    starts: tuple[int, ...]
    goals: tuple[int, ...]
    dist: list[list[int]]
    policy: list[list[int]]
    _nbrs: dict[int, tuple[int, ...]] = field(default_factory=dict, repr=False)

    @classmethod
    def build(cls, scenario: Scenario) -> Lattice:
        H, W = scenario.shape
        goals = np.asarray(scenario.goals, dtype=np.int64)
        dist = distance_tables(scenario.obstacles, goals)  # int32[N, H, W]
        pol = policy_tables(dist)  # [N, H*W]
        flat = lambda rc: tuple((rc[:, 0] * W + rc[:, 1]).tolist())  # noqa: E731
        return cls(
            height=H,
            width=W,
            free=(~scenario.obstacles).ravel().tolist(),
            starts=flat(np.asarray(scenario.starts, dtype=np.int64)),
            goals=flat(goals),
            dist=dist.reshape(len(goals), H * W).tolist(),
            policy=pol.tolist(),
        )

    def neighbours(self, cell: int) -> tuple[int, ...]:
        """The cell itself (wait) followed by its free 4-neighbours in rules order (memoised)."""
        out = self._nbrs.get(cell)
        if out is None:
            W, H = self.width, self.height
            r, c = divmod(cell, W)
            cand = [cell]
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < H and 0 <= cc < W and self.free[rr * W + cc]:
                    cand.append(rr * W + cc)
            out = self._nbrs[cell] = tuple(cand)
        return out

    def neighbour_table(self) -> list[tuple[int, ...]]:
        """``neighbours`` for every cell at once (obstacle cells get an empty tuple)."""
        return [self.neighbours(c) if f else () for c, f in enumerate(self.free)]

    def cell(self, flat: int) -> tuple[int, int]:
        return divmod(flat, self.width)
