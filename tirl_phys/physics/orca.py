"""ORCA (optimal reciprocal collision avoidance, van den Berg, Guy, Lin, Manocha 2011) for a team of discs.

The velocity selection is the reference RVO2 library (C++, by the ORCA authors) through its maintained
Python binding ``pyrvo`` (PyPI; see the README's ORCA section for the bindings we checked and why this one):
per agent, one half-plane of permitted velocities per neighbouring agent (reciprocal: each takes half
of the avoidance) and per nearby obstacle edge, then the velocity closest to the preferred one inside
all half-planes and the speed disc (a 2-D linear program), or, when they have no common point, the
velocity that violates the agent half-planes least while keeping the obstacle ones (the 3-D fallback).

This module only *chooses* velocities.  It never moves anything: the caller sets every agent's
measured position and velocity before each :meth:`Orca.step` (RVO2's own position update is
overwritten on the next call), so the robots' true motion comes from the physics.

Frames: world metres (x, y), velocities m/s.  A half-plane is returned as (point, direction): the
permitted side is on the left of the directed line, i.e. velocity ``v`` satisfies it when
``det(direction, point - v) <= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class OrcaParams:
    """ORCA settings shared by all agents (SI units).

    radius: disc radius of every agent (m); max_speed: speed limit (m/s; per agent overridable in
    :meth:`Orca.step`); time_horizon / time_horizon_obst: how far ahead (s) collisions with agents /
    obstacles are avoided; neighbor_dist: agents farther than this (m) are ignored; max_neighbors:
    at most this many nearest agents are considered; time_step: how long (s) a chosen velocity is
    held before the next step (the half-planes of agents already overlapping are built from it).
    """

    radius: float
    max_speed: float
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    neighbor_dist: float = 2.0
    max_neighbors: int = 10
    time_step: float = 0.05

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "time_horizon", "time_horizon_obst", "neighbor_dist", "time_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"ORCA setting {name} must be a positive number, got {v!r}")
        if not (isinstance(self.max_neighbors, int) and self.max_neighbors >= 1):
            raise InputError(f"ORCA setting max_neighbors must be a positive integer, got {self.max_neighbors!r}")


def rectangle_polygons(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Axis-aligned boxes (corners lo, hi float[M, 2]) -> counter-clockwise polygons float[M, 4, 2] (RVO2's order)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return np.stack(
        [lo, np.stack([hi[:, 0], lo[:, 1]], -1), hi, np.stack([lo[:, 0], hi[:, 1]], -1)], axis=1
    )  # [M, 4, 2]


class Orca:
    """ORCA velocity selection for ``num_agents`` discs among static polygonal obstacles.

    ``obstacles``: polygons, each float[V, 2] with its vertices counter-clockwise (a solid obstacle).
    """

    def __init__(self, num_agents: int, params: OrcaParams, obstacles=()) -> None:
        import pyrvo  # lazy: the RVO2 binding, needed by ORCA runs only

        self.params = params
        self.num_agents = int(num_agents)
        p = params
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(float(p.time_step))
        sim.set_agent_defaults(
            float(p.neighbor_dist),
            int(p.max_neighbors),
            float(p.time_horizon),
            float(p.time_horizon_obst),
            float(p.radius),
            float(p.max_speed),
        )
        for _ in range(self.num_agents):
            sim.add_agent((0.0, 0.0))
        n_obst = 0
        for poly in obstacles:
            poly = np.asarray(poly, dtype=np.float64)
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 2:
                raise ValueError(f"an obstacle must be float[V >= 2, 2], got shape {poly.shape}")
            sim.add_obstacle([(float(x), float(y)) for x, y in poly])
            n_obst += 1
        if n_obst:
            sim.process_obstacles()  # builds RVO2's obstacle k-d tree
        self._sim = sim
        self.num_obstacles = n_obst

    def step(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        preferred: np.ndarray,
        max_speed: np.ndarray | None = None,
    ) -> np.ndarray:
        """New velocities float[N, 2] from the measured positions / velocities and preferred velocities (all [N, 2]).

        ``max_speed`` float[N] (optional): per-agent speed limits for this step (default: the params').
        """
        sim, N = self._sim, self.num_agents
        pos = np.asarray(positions, dtype=np.float64).reshape(N, 2)
        vel = np.asarray(velocities, dtype=np.float64).reshape(N, 2)
        pref = np.asarray(preferred, dtype=np.float64).reshape(N, 2)
        speed = None if max_speed is None else np.broadcast_to(np.asarray(max_speed, dtype=np.float64), (N,))
        for i, (p, v, w) in enumerate(zip(pos.tolist(), vel.tolist(), pref.tolist())):
            sim.set_agent_position(i, p)
            sim.set_agent_velocity(i, v)
            sim.set_agent_pref_velocity(i, w)
            if speed is not None:
                sim.set_agent_max_speed(i, float(speed[i]))
        sim.do_step()
        out = np.empty((N, 2))
        for i in range(N):
            v = sim.get_agent_velocity(i)
            out[i] = (v.x, v.y)
        return out

    def half_planes(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Agent i's half-planes of the last :meth:`step`: (points float[K, 2], directions float[K, 2]).

        Obstacle half-planes come first, then one per neighbouring agent (RVO2's order).
        """
        sim = self._sim
        k = sim.get_agent_num_orca_lines(i)
        pts, dirs = np.empty((k, 2)), np.empty((k, 2))
        for j in range(k):
            d, p = sim.get_agent_orca_line(i, j)
            dirs[j], pts[j] = d, p
        return pts, dirs

    def num_agent_neighbors(self, i: int) -> int:
        """How many agents agent i took into account in the last step (its last half-planes)."""
        return int(self._sim.get_agent_num_agent_neighbors(i))


def violations(velocity: np.ndarray, points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """How far (m/s) ``velocity`` float[2] lies outside each half-plane (<= 0 inside): float[K]."""
    d = np.asarray(points) - np.asarray(velocity)[None, :]  # [K, 2]
    return directions[:, 0] * d[:, 1] - directions[:, 1] * d[:, 0]  # det(direction, point - v)
