"""The ``orca`` executor, ORCA on the AGVs: decentralised continuous collision avoidance, the paper's Fig. 6b baseline.

Each robot follows its own BFS shortest path (:mod:`tirl_phys.distance`, the one BFS) as waypoints
in continuous space; every ``orca_dt`` ORCA (:mod:`.orca`, the RVO2 library) turns each robot's
preferred velocity into a collision-free one, and every ``control_dt`` that velocity becomes wheel
speeds of the same differential-drive model the grid executor drives (MuJoCo velocity servos, no
qpos writes; contacts scanned at every physics step by the same code, so the same audit applies).

- **Unicycle -> ORCA**: ORCA assumes holonomic discs; a differential-drive robot is not.  The ORCA
  agent is the point ``p = c + offset * heading`` ahead of the axle midpoint ``c`` (feedback
  linearisation): any velocity ``u`` of ``p`` is realised exactly by ``v = u . h`` and
  ``omega = u . h_perp / offset``, so the velocity ORCA certifies is the one the robot drives.  The
  disc about ``p`` encloses the whole footprint (radius = distance from ``p`` to the farthest
  footprint corner + ``margin``), and the ORCA speed limit is the largest speed realisable in every
  direction within the wheel limit (``v_max`` at most).
- **Waypoints**: from the cell under ``c`` the BFS descent (ties: up, down, left, right) gives the next
  ``lookahead`` cells; the target is the farthest of their centres that the disc can reach along a
  straight line without coming closer than its radius to an obstacle (a clearance raster), so
  robots cut corners in open space and stay on the corridor centre line in narrow ones.  Preferred
  velocity: ``v_max`` towards the target; near the goal ``goal_gain * (goal - c)``, which brings the
  axle midpoint (not just ``p``) onto the goal.
- **Ends**: success when every robot's centre is within ``goal_tolerance`` of its goal at the same
  time; failure at the time limit that corresponds to the grid step limit (``max_steps`` x the
  nominal duration of one cell move, :func:`.motion.min_duration`), or earlier on a **deadlock**:
  no progress for ``deadlock_time`` seconds (progress = a new minimum of the summed BFS distances of
  the robots' cells, or a new maximum of robots within the goal tolerance).

The trace is a :class:`~.trace.PhysicsTrace` with ``mode="orca"``: ``step`` counts nominal cell-move
periods ("step equivalents", the grid's clock), ``ref_pose`` is where the commanded velocity of the
last control instant would have put each robot (so ``track_error`` measures how well the wheels realise
ORCA's velocity), and the plan is the start cells only (ORCA has no discrete steps; the grid checks of
the audit do not apply); ``info["orca"]`` holds the end, arrival times and the settings.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from ...distance import UNREACHABLE, distance_tables
from ...errors import InputError
from ...frames import cell_to_world, world_to_cell
from ...plan import Plan
from ...scenario import Scenario
from ..agv import AgvParams
from ..control import wheel_speeds
from ..motion import min_duration
from ..orca import Orca, OrcaParams, rectangle_polygons
from ..trace import PhysicsTrace
from .base import Executor, ExecutorConfig

SUCCESS, DEADLOCK, TIME_LIMIT = "success", "deadlock", "time-limit"
ENDS = (SUCCESS, DEADLOCK, TIME_LIMIT)
RASTER = 0.025  # m: resolution of the obstacle clearance raster used for line-of-sight waypoints
_NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))  # up, down, left, right (the rules' move order)


@dataclass(frozen=True)
class OrcaConfig:
    """Settings of an ORCA run (SI units: m, s, m/s); the physics/controller periods come from ExecutorConfig.

    offset: distance of the ORCA point ahead of the axle midpoint; margin: added to the footprint's
    radius about that point; v_max: cruise speed; time_horizon / time_horizon_obst: ORCA look-ahead
    for robots / walls; neighbor_dist, max_neighbors: which robots each one considers; orca_dt: how
    often velocities are re-chosen (a whole multiple of control_dt); lookahead: path cells considered
    for the line-of-sight target; goal_gain: 1/s, approach gain near the goal; turn_speed: fraction of the
    speed limit left to a robot whose preferred direction is at 90 degrees or more from its heading (the
    limit grows with the cosine up to 1 when aligned); goal_tolerance: a robot
    is on its goal when its centre is this close; deadlock_time: no progress for this long ends the
    run; max_steps: grid step limit the time limit is derived from (None: 256 up to 40x40, else 386).
    """

    offset: float = 0.06
    margin: float = 0.02
    v_max: float = 0.5
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0  # 0.5 s let the torque-limited wheels overshoot into a wall (0.5 mm contact)
    neighbor_dist: float = 2.0
    max_neighbors: int = 10
    orca_dt: float = 0.05
    lookahead: int = 4
    goal_gain: float = 2.0
    turn_speed: float = 0.2
    goal_tolerance: float = 0.05
    deadlock_time: float = 30.0
    max_steps: int | None = None

    def __post_init__(self) -> None:
        for name in ("offset", "v_max", "time_horizon", "time_horizon_obst", "neighbor_dist", "orca_dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"ORCA setting {name} must be a positive number, got {v!r}")
        for name in ("goal_gain", "goal_tolerance", "deadlock_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"ORCA setting {name} must be a positive number, got {v!r}")
        if not (isinstance(self.turn_speed, (int, float)) and 0 < self.turn_speed <= 1):
            raise InputError(f"ORCA setting turn_speed must lie in (0, 1], got {self.turn_speed!r}")
        if not (isinstance(self.margin, (int, float)) and self.margin >= 0):
            raise InputError(f"ORCA setting margin must be >= 0, got {self.margin!r}")
        if not (isinstance(self.lookahead, int) and self.lookahead >= 1):
            raise InputError(f"ORCA setting lookahead must be a positive integer, got {self.lookahead!r}")
        if self.max_steps is not None and self.max_steps < 0:
            raise InputError(f"ORCA setting max_steps must be >= 0, got {self.max_steps!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def agent_radius(agv: AgvParams, offset: float, margin: float) -> float:
    """Radius of the disc about the ORCA point (``offset`` ahead of the axle) that holds the whole footprint."""
    return float(math.hypot(agv.half_length + offset, agv.half_width) + margin)


def realisable_speed(agv: AgvParams, offset: float) -> float:
    """Largest speed of the ORCA point reachable in every direction without exceeding the wheel limit.

    A velocity u at angle phi to the heading needs wheel rim speeds |u| (|cos phi| + (track/2) / offset
    |sin phi|) at most, whose maximum over phi is |u| sqrt(1 + (track / (2 offset))^2).
    """
    return float(agv.max_speed() / math.hypot(1.0, agv.track / (2.0 * offset)))


def next_cells(obstacles: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BFS descent: (next flat cell int[N, H*W] towards each robot's goal, distances int32[N, H, W]).

    The goal maps to itself; unreachable and obstacle cells map to themselves.  Ties: up, down, left, right.
    """
    dist = distance_tables(obstacles, goals)  # [N, H, W]
    N, H, W = dist.shape
    pad = np.full((N, H + 2, W + 2), UNREACHABLE, dtype=np.int64)
    pad[:, 1:-1, 1:-1] = dist
    cand = np.stack([pad[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in _NEIGHBOURS], axis=-1)  # [N,H,W,4]
    best = np.argmin(cand, axis=-1)  # first minimum: the rules' order
    ok = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0] < dist  # a strictly closer neighbour exists
    r, c = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    dr = np.array([d[0] for d in _NEIGHBOURS])[best]
    dc = np.array([d[1] for d in _NEIGHBOURS])[best]
    flat = np.where(ok, (r + dr) * W + (c + dc), r * W + c)  # [N, H, W]
    return flat.reshape(N, H * W), dist


def clearance_raster(obstacles: np.ndarray, cell_size: float, res: float = RASTER) -> np.ndarray:
    """Distance (m) from each raster point to the nearest obstacle or map border: float32[H*k, W*k], row 0 on top."""
    H, W = obstacles.shape
    k = max(1, int(round(cell_size / res)))
    free = ~np.kron(np.asarray(obstacles, dtype=bool), np.ones((k, k), dtype=bool))
    free = np.pad(free, 1, constant_values=False)  # the border wall
    d = distance_transform_edt(free) * (cell_size / k)
    return d[1:-1, 1:-1].astype(np.float32)


class OrcaExecutor(Executor):
    """One scenario's robots under ORCA in MuJoCo (scene, sensing, contact scan and trace of :class:`Executor`).

    ORCA plans its own paths: :meth:`run` takes no plan or policy (a campaign's plan for the grid executors
    is ignored) and a run has no grid reference."""

    kind = "orca"

    def __init__(
        self,
        scenario: Scenario,
        orca: OrcaConfig | None = None,
        config: ExecutorConfig | None = None,
        agv: AgvParams | None = None,
        fleet=None,
    ):
        super().__init__(scenario, config, agv, fleet)
        self.orca_config = oc = orca or OrcaConfig()
        cfg = self.config
        ratio = oc.orca_dt / cfg.control_dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise InputError(
                f"orca_dt {oc.orca_dt:g} s is not a whole multiple of control_dt {cfg.control_dt:g} s "
                f"(ratio {ratio:.6g})"
            )
        self._orca_every = int(round(ratio))
        sc, a = scenario, self.agv
        self.radius = agent_radius(a, oc.offset, oc.margin)
        self.speed = min(oc.v_max, realisable_speed(a, oc.offset))
        if 2 * self.radius >= sc.cell_size:
            raise InputError(
                f"the ORCA disc of the AGV (radius {self.radius:.3f} m) does not fit a {sc.cell_size:g} m corridor"
            )
        rects = self.scene.rects  # obstacle boxes and the border wall, cells (r0, r1, c0, c1) inclusive
        c = sc.cell_size
        lo = cell_to_world(rects[:, [1, 2]], sc.shape, c) - c / 2  # bottom-left corners (x, y)
        hi = cell_to_world(rects[:, [0, 3]], sc.shape, c) + c / 2
        self.params = OrcaParams(
            radius=self.radius,
            max_speed=self.speed,
            time_horizon=oc.time_horizon,
            time_horizon_obst=oc.time_horizon_obst,
            neighbor_dist=oc.neighbor_dist,
            max_neighbors=oc.max_neighbors,
            time_step=oc.orca_dt,
        )
        self._polygons = rectangle_polygons(lo, hi)
        self._next, self._dist = next_cells(sc.obstacles, sc.goals)
        self._clear = clearance_raster(sc.obstacles, c)
        self._goal_xy = cell_to_world(sc.goals, sc.shape, c)
        self.cell_time = min_duration(c, cfg.linear_limits())  # s: one nominal cell move (the grid's step)

    # ------------------------------------------------------------------ guidance
    def _cells(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index int[N] under each point (clipped to the map)."""
        H, W = self.scenario.shape
        cells, _ = world_to_cell(xy, (H, W), self.scenario.cell_size)
        return np.clip(cells[:, 0], 0, H - 1) * W + np.clip(cells[:, 1], 0, W - 1)

    def _clear_along(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether the segments a -> b (float[..., 2]) keep the disc radius from every obstacle: bool[...]."""
        H, W = self.scenario.shape
        c = self.scenario.cell_size
        res = c / max(1, int(round(c / RASTER)))
        length = np.linalg.norm(b - a, axis=-1)  # [...]
        S = int(np.ceil(self.orca_config.lookahead * c * 1.5 / res / 2)) + 2  # samples: every ~2 raster cells
        s = np.linspace(0.0, 1.0, S)
        pts = a[..., None, :] + (b - a)[..., None, :] * s[:, None]  # [..., S, 2]
        col = np.clip((pts[..., 0] / res).astype(np.int64), 0, self._clear.shape[1] - 1)
        row = np.clip(((H * c - pts[..., 1]) / res).astype(np.int64), 0, self._clear.shape[0] - 1)
        ok = (self._clear[row, col] >= self.radius - res).all(axis=-1)
        return ok | (length < 1e-9)

    def _preferred(self, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Preferred velocities float[N, 2] and BFS distances int[N] of the robots' cells."""
        oc, sc = self.orca_config, self.scenario
        N = self._N
        H, W = sc.shape
        cell = self._cells(centre)  # [N]
        rows = np.arange(N)
        dist = self._dist.reshape(N, -1)[rows, cell]
        path = [cell]
        for _ in range(oc.lookahead):
            path.append(self._next[rows, path[-1]])
        path = np.stack(path, axis=1)  # [N, L+1] flat cells, the first one the robot's own
        pts = cell_to_world(np.stack([path // W, path % W], axis=-1), (H, W), sc.cell_size)  # [N, L+1, 2]
        visible = self._clear_along(np.repeat(centre[:, None, :], oc.lookahead + 1, axis=1), pts)  # [N, L+1]
        visible[:, :2] = True  # the own cell centre and the next cell are always allowed
        k = (oc.lookahead - np.argmax(visible[:, ::-1], axis=1)).astype(np.int64)  # farthest visible
        target = pts[rows, k]  # [N, 2]
        at_goal_cell = self._dist.reshape(N, -1)[rows, path[rows, k]] == 0
        e = target - centre
        norm = np.linalg.norm(e, axis=1)
        speed = np.where(at_goal_cell, np.minimum(self.speed, oc.goal_gain * norm), self.speed)
        pref = e * (speed / np.maximum(norm, 1e-9))[:, None]
        return pref, dist

    @staticmethod
    def _steer(pref: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Preferred velocities float[N, 2] within 25 degrees of straight behind a robot, turned 45 degrees left.

        With the ORCA point ahead of the axle, a velocity exactly behind gives omega = 0: the robot would back
        all the way instead of turning round (an unstable balance only noise breaks, measured: 14.6 s instead
        of 7.4 s for three cells).  Turned, it comes round while it slows (see :meth:`_speed_limits`).
        """
        norm = np.linalg.norm(pref, axis=1)
        cos = np.einsum("nk,nk->n", pref, h) / np.maximum(norm, 1e-9)
        back = (cos < -math.cos(math.radians(25))) & (norm > 1e-9)
        if not back.any():
            return pref
        c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
        out = pref.copy()
        out[back] = np.stack([c * pref[back, 0] - s * pref[back, 1], s * pref[back, 0] + c * pref[back, 1]], -1)
        return out

    def _speed_limits(self, pref: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Per-robot ORCA speed limits float[N]: full speed when the preferred velocity is ahead, less when not.

        With the ORCA point ahead of the axle, a velocity behind the robot is realised by spinning it round at
        up to |u| / offset rad/s (8 rad/s at 0.5 m/s): the torque-limited wheels then lag, the robot's true
        velocity leaves ORCA's and it can touch a wall (measured on DHC 40x40).  Slowing down while the heading
        is off keeps every chosen velocity realisable; ORCA itself picks the velocity within the smaller disc.
        """
        f = self.orca_config.turn_speed
        norm = np.linalg.norm(pref, axis=1)
        cos = np.where(norm > 1e-9, np.einsum("nk,nk->n", pref, h) / np.maximum(norm, 1e-9), 1.0)
        return self.speed * (f + (1.0 - f) * np.clip(cos, 0.0, 1.0))

    # ------------------------------------------------------------------ run
    def run(self, *, policy=None, plan: Plan | None = None, seed: int = 0, max_steps: int | None = None,
            progress: bool = False) -> PhysicsTrace:  # fmt: skip
        """ORCA's run (:meth:`run_orca`); ``policy`` / ``plan`` / ``seed`` are not used, ``max_steps`` overrides
        the configured grid step limit the time limit is derived from."""
        if max_steps is not None:
            self.orca_config = dataclasses.replace(self.orca_config, max_steps=int(max_steps))
        return self.run_orca(progress=progress)

    def run_orca(self, progress: bool = False) -> PhysicsTrace:
        """Drive every robot from its start to its goal under ORCA; see the module docstring for the ends."""
        cfg, oc, sc, agv = self.config, self.orca_config, self.scenario, self.agv
        N = self._N
        limit = self._limit(oc.max_steps)
        time_limit = limit * self.cell_time
        orca = Orca(N, self.params, self._polygons)
        self._reset(progress, limit, estimate=True)  # in nominal cell-move periods
        qvel = self.scene.qvel_adr[:, None] + np.arange(6)  # [N, 6] free-joint qvel (world linear, local angular)
        d = oc.offset
        sub = cfg.substeps
        best_sum, best_goal, last_progress = np.inf, -1, 0.0
        arrival = np.full(N, np.nan)  # first time within the goal tolerance (s)
        last_arrival = np.full(N, np.nan)  # latest time a robot came within it (a robot pushed off its goal re-arrives)
        was_near = np.zeros(N, dtype=bool)
        u = np.zeros((N, 2))
        end, k = TIME_LIMIT, 0
        verr_max, verr_sq, verr_n = 0.0, 0.0, 0
        limits = self.speed if self.fleet is None else self.speed * self.fleet.limit_scale  # [N] or scalar
        data = self.data
        while True:
            t = float(data.time)
            # the judge (goals, progress) sees the truth; the controller sees the estimate when the fleet has one
            near = np.linalg.norm(self._pose()[:, :2] - self._goal_xy, axis=1) <= oc.goal_tolerance
            arrival[near & np.isnan(arrival)] = t
            last_arrival[near & ~was_near] = t
            was_near = near
            if near.all():
                end = SUCCESS
                break
            if t >= time_limit - 1e-9:
                end = TIME_LIMIT
                break
            if self._estimator is not None:
                self._estimator.update(self._pose(), data.qpos[self._wheel_qadr])
            self.monitor.control_step(data.qpos[self._qidx], data.qvel[self._vidx], data.qvel[self._wheel_vadr])
            pose = self._sensed()
            c, th = pose[:, :2], pose[:, 2]
            h = np.stack([np.cos(th), np.sin(th)], axis=1)  # [N, 2] heading
            hp = np.stack([-h[:, 1], h[:, 0]], axis=1)  # [N, 2] left normal
            if k % self._orca_every == 0:
                qv = data.qvel[qvel]  # [N, 6]: body velocities (what wheel encoders and a gyro give)
                p = c + d * h
                pdot = qv[:, :2] + (qv[:, 5] * d)[:, None] * hp  # velocity of the ORCA point (planar: omega_z)
                pref, dist = self._preferred(c)
                pref = self._steer(pref, h)
                if k:  # how well the wheels realised the velocity held since the last ORCA step
                    verr = np.linalg.norm(pdot - u, axis=1)
                    verr_max = max(verr_max, float(verr.max()))
                    verr_sq, verr_n = verr_sq + float((verr**2).sum()), verr_n + N
                u = orca.step(p, pdot, pref, self._speed_limits(pref, h) * limits / self.speed)
                total, count = int(dist.sum()), int(near.sum())
                if total < best_sum or count > best_goal:
                    best_sum, best_goal, last_progress = min(best_sum, total), max(best_goal, count), t
                elif t - last_progress >= oc.deadlock_time:
                    end = DEADLOCK
                    break
            v = np.einsum("nk,nk->n", u, h)
            w = np.einsum("nk,nk->n", u, hp) / d
            cmd = np.stack([v, w], axis=1)
            self._drive(wheel_speeds(cmd, agv.wheel_radius, agv.track, agv.max_wheel_speed))
            dt = cfg.sim_dt
            for s in range(1, sub + 1):
                ref = np.concatenate([c + h * (v * s * dt)[:, None], (th + w * s * dt)[:, None]], axis=1)
                self._physics_step(ref)
            k += 1
            step = int(float(self.data.time) // self.cell_time)
            while step > self._step:  # a new nominal cell-move period (the grid clock) begins
                self._step += 1
                if self._bar is not None:
                    self._advance_bar(1)
                    self._bar.set_postfix(sim=f"{self.data.time:.0f}s", home=int(near.sum()), refresh=False)
        if self._rec["time"][-1] < t:
            self._record()
        # a deadlock or the time limit is an outcome, not a broken run: like a policy that times out,
        # it leaves trace.failure empty (the audit judges the physics) and success False
        outcome = "" if end == SUCCESS else self._end_text(end, t, near, last_progress, time_limit)
        plan = Plan(sc.starts[None].copy(), np.zeros((0, N), dtype=np.int64), "orca")
        info = {
            "solver": "orca",
            "max_steps": int(limit),
            "orca": {
                "end": end,
                "outcome": outcome,
                "time_s": t,
                "time_limit_s": time_limit,
                "cell_time_s": self.cell_time,
                "step_equivalents": t / self.cell_time,
                "arrival_s": [None if np.isnan(a) else float(a) for a in arrival],
                "last_arrival_s": [None if np.isnan(a) or not n else float(a) for a, n in zip(last_arrival, near)],
                "on_goal": int(near.sum()),
                "last_progress_s": last_progress,
                "velocity_error_max_mps": verr_max,
                "velocity_error_rms_mps": math.sqrt(verr_sq / verr_n) if verr_n else 0.0,
                "radius_m": self.radius,
                "speed_limit_mps": self.speed,
                "obstacle_polygons": int(len(self._polygons)),
                "config": oc.to_dict(),
            },
        }
        trace = self._finish(plan, "orca", info)
        return dataclasses.replace(trace, success=end == SUCCESS and not trace.failure)

    def video_view(self, trace: PhysicsTrace) -> PhysicsTrace:
        return video_view(trace)

    def _end_text(self, end: str, t: float, near: np.ndarray, last: float, limit: float) -> str:
        waiting = np.flatnonzero(~near)
        who = ", ".join(str(i) for i in waiting[:8]) + (" ..." if len(waiting) > 8 else "")
        if end == DEADLOCK:
            return (
                f"ORCA deadlock: no progress for {t - last:.1f} s (since t={last:.1f} s); "
                f"{len(waiting)} of {self._N} robots off their goals ({who})"
            )
        return f"ORCA time limit {limit:.1f} s reached; {len(waiting)} of {self._N} robots off their goals ({who})"


def video_view(trace: PhysicsTrace) -> PhysicsTrace:
    """The trace as the renderer should caption it: "step k/K" counts nominal cell moves (ORCA has no decision steps).

    Only the plan is replaced (by the start cells held for K periods); the poses, contacts and times are the run's.
    """
    K = int(trace.step.max(initial=0)) + 1
    starts = trace.scenario.starts
    plan = Plan(np.repeat(starts[None], K + 1, axis=0), np.zeros((K, len(starts)), dtype=np.int64), "orca")
    return dataclasses.replace(trace, plan=plan)
