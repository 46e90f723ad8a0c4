"""Continuous safety monitor: footprint clearances at EVERY physics step, tilt and wheel slip every control period.

Sampling at the 30 Hz record rate overestimates the minimum clearance of a near miss by several mm
(measured: 5.3 mm sampled against a true 0.33 mm), so the executor calls :meth:`Monitor.physics_step`
after every ``mj_step`` and the trace keeps, per record interval, the minimum seen since the previous
sample (``clearance``, ``obstacle_clearance``), the robots / obstacle cell involved, and the largest
tilt (rad) and wheel slip (m/s).  Footprint distances are exact rectangle distances in numpy
(:mod:`tirl_phys.physics.footprint`; robot to square: vertex-to-shape distances, exact for
disjoint convex polygons), computed exactly at every physics step whenever a pair could be within
``EXACT_BELOW`` and at every sample otherwise; obstacles (and the border wall) are the obstacle cells and the
cells outside the map within one cell of a robot.

Everything is numpy over all robots, linear in their number: beyond ``ALL_PAIRS_UPTO`` robots (below it the
all-pairs triangle is cheaper) robot pairs come from a uniform hash of the robot centres into buckets of side
``h`` (the cell size, at least twice the circumradius plus twice ``EXACT_BELOW``): only robots in the same or
neighbouring buckets can be closer than ``h``, and every other pair is at least ``h - 2 R`` apart, above the
exact band.  A sample (``exact``) whose nearest hashed pair is not provably the nearest of all doubles the
bucket side until it is, so the recorded minimum is the all-pairs minimum (same pair, same value) as before;
obstacles come from the map's own cells (the 3 x 3 block around each robot).
"""

from __future__ import annotations

import math

import numpy as np

from .control import yaw_from_quat
from .footprint import box_distance

#: pairs that could be closer than this (m) are measured exactly at every physics step
EXACT_BELOW = 0.05
#: fleets up to this size list every robot pair (2,016 pairs at 64); larger ones hash (O(N))
ALL_PAIRS_UPTO = 64
_SX = np.array([1.0, -1.0, -1.0, 1.0])
_SY = np.array([1.0, 1.0, -1.0, -1.0])
_NEIGHBOURS = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])  # [9, 2] (own cell too: a crash)
#: bucket offsets that pair each bucket with itself and its 8 neighbours exactly once
_HALF_NEIGHBOURS = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))


def near_pairs(xy: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Robot pairs (i < j, int[P] each, in lexicographic order) whose centres xy float[N, 2] share a bucket of a
    uniform grid of side ``h`` or lie in neighbouring buckets: every pair closer than ``h`` is among them.

    O(N log N + P): centres sorted by bucket, then, per neighbour offset, each robot's run of robots in the
    offset bucket found by binary search and expanded.
    """
    N = len(xy)
    b = np.floor(xy / h).astype(np.int64)  # [N, 2] bucket coordinates
    b -= b.min(0) - 1  # >= 1, so that the offsets below stay >= 0
    span = int(b[:, 1].max()) + 2
    key = b[:, 0] * span + b[:, 1]  # [N] one integer per bucket
    order = np.argsort(key, kind="stable")
    skey = key[order]
    rank = np.empty(N, dtype=np.int64)
    rank[order] = np.arange(N)
    I, J = [], []
    for dx, dy in _HALF_NEIGHBOURS:
        target = key + dx * span + dy  # [N] the bucket each robot pairs with
        hi = np.searchsorted(skey, target, "right")
        # own bucket: each unordered pair once (partners after the robot in sorted order)
        lo = rank + 1 if (dx, dy) == (0, 0) else np.searchsorted(skey, target, "left")
        n = np.maximum(hi - lo, 0)
        total = int(n.sum())
        if total == 0:
            continue
        owner = np.repeat(np.arange(N), n)
        offset = np.arange(total) - np.repeat(np.cumsum(n) - n, n)  # position inside each robot's run
        I.append(owner)
        J.append(order[np.repeat(lo, n) + offset])
    if not I:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    i, j = np.concatenate(I), np.concatenate(J)
    k = np.unique(np.minimum(i, j) * N + np.maximum(i, j))  # sorted: the all-pairs (triu) order
    return k // N, k % N


class Monitor:
    """Running minima/maxima over the current record interval and over the whole run."""

    def __init__(
        self,
        scenario,
        half_length: float,
        half_width: float,
        wheel_radius: float,
        track: float,
        step_travel: float = 0.01,
    ):
        self._sc = scenario
        self._hl, self._hw = half_length, half_width
        self._r, self._track = wheel_radius, track
        H, W = scenario.shape
        pad = np.ones((H + 2, W + 2), dtype=bool)  # outside the map counts as an obstacle (the wall)
        pad[1:-1, 1:-1] = scenario.obstacles
        self._blocked = pad
        c = scenario.cell_size
        self._cell = c
        self._H = H
        self._R = float(np.hypot(half_length, half_width))
        # bucket side of the pair hash: a cell (robots on distinct cells rarely share a bucket), and wide enough
        # that every pair outside the hash is above the exact band
        self._h = max(c, 2 * self._R + 2 * EXACT_BELOW)
        self._triu = None  # np.triu_indices of the all-pairs list (small fleets)
        # the farthest a robot can move in one physics step (twice its top speed: margin for a knock); a lower
        # bound computed now stays a bound for the next k steps after subtracting k of these per robot
        self._travel = float(step_travel)
        self._squares_key: bytes | None = None
        self.reset()

    def reset(self) -> None:
        self._int = self._fresh()
        self._periods: list[tuple] = []  # control periods' inputs not yet in the tilt / slip maxima
        self._skip_pairs = 0  # physics steps during which no robot pair can come within EXACT_BELOW
        self._skip_obstacles = 0

    @staticmethod
    def _fresh() -> dict:
        return {
            "clearance": np.inf,
            "pair": (-1, -1),
            "obstacle": np.inf,
            "obstacle_robot": -1,
            "obstacle_cell": (-1, -1),
            "tilt": 0.0,
            "slip": 0.0,
        }

    # ------------------------------------------------------------------ per physics step
    def free_steps(self, num_robots: int) -> int:
        """How many of the coming physics steps :meth:`physics_step` would skip entirely (no pair and no obstacle
        check due): the executor may run them in one ``mj_step(nstep)`` call and then :meth:`skip` them.  During
        them every footprint stays more than ``EXACT_BELOW`` from every other and from every obstacle, so no
        chassis contact can begin either."""
        pairs = self._skip_pairs if num_robots > 1 else 1 << 30
        return max(0, min(pairs, self._skip_obstacles))

    def skip(self, steps: int) -> None:
        """``steps`` physics steps (at most :meth:`free_steps`) ran without calling :meth:`physics_step`."""
        self._skip_pairs -= steps
        self._skip_obstacles -= steps

    def physics_step(self, pose: np.ndarray, exact: bool = False) -> None:
        """pose float[N, 3] (true x, y, yaw) after one mj_step.

        Exact distances are computed whenever a pair could be within ``EXACT_BELOW`` (a cheap bound from
        the centre distances and the circumradius says otherwise), and always with ``exact`` (the samples):
        every clearance below ``EXACT_BELOW`` is therefore the exact per-physics-step minimum.
        """
        s = self._int
        N = len(pose)
        if N > 1 and (exact or self._skip_pairs <= 0):
            i, j, d2, lb = self._near(pose, self._h)
            if exact or lb < EXACT_BELOW:
                d, pair = self._pair_clearance(pose, i, j, d2, exact)
                if d < s["clearance"]:
                    s["clearance"], s["pair"] = d, pair
            # two robots close in at most 2 travels a step: skip until the bound could reach EXACT_BELOW
            self._skip_pairs = int((lb - EXACT_BELOW) / (2 * self._travel))
        else:
            self._skip_pairs -= 1
        if exact or self._skip_obstacles <= 0:
            d, i, cell, lb = self.obstacle_clearance(pose, None if exact else EXACT_BELOW, bound=True)
            if d < s["obstacle"]:
                s["obstacle"], s["obstacle_robot"], s["obstacle_cell"] = d, i, cell
            self._skip_obstacles = int((lb - EXACT_BELOW) / self._travel) if np.isfinite(lb) else 1 << 30
        else:
            self._skip_obstacles -= 1

    def _near(self, pose: np.ndarray, h: float):
        """Hashed pairs (i, j), their squared centre distances and a lower bound on every pair's clearance (m).

        Up to ``ALL_PAIRS_UPTO`` robots every pair is listed (fewer numpy calls than the hash, and the bound is
        the true nearest distance, so the skip between checks is as long as it can be)."""
        N = len(pose)
        if N <= ALL_PAIRS_UPTO:
            if self._triu is None or len(self._triu[0]) != N * (N - 1) // 2:
                self._triu = np.triu_indices(N, 1)
            i, j = self._triu
            d2 = (pose[i, 0] - pose[j, 0]) ** 2 + (pose[i, 1] - pose[j, 1]) ** 2
            return i, j, d2, math.sqrt(d2.min()) - 2 * self._R
        i, j = near_pairs(pose[:, :2], h)
        d2 = (pose[i, 0] - pose[j, 0]) ** 2 + (pose[i, 1] - pose[j, 1]) ** 2  # [P]
        nearest = min(math.sqrt(d2.min()), h) if len(i) else h  # pairs outside the hash are >= h apart
        return i, j, d2, nearest - 2 * self._R

    def _pair_clearance(self, pose: np.ndarray, i, j, d2, exact: bool) -> tuple[float, tuple[int, int]]:
        """Smallest footprint distance over all pairs -> (m, (i, j)): the all-pairs argmin, found in the hash.

        Only pairs whose lower bound (centre distance minus twice the circumradius) can beat the best upper
        bound (centre distance minus twice the inradius) are measured.  The hashed minimum is the global one
        when it is at most ``h - 2 R`` (no pair outside the hash comes closer); a sample that cannot show this
        (no robots near each other) widens the hash until it can.
        """
        h, N = self._h, len(pose)
        while True:
            if len(i):
                centre = np.sqrt(d2)
                upper = centre.min() - 2 * min(self._hl, self._hw)
                cand = np.flatnonzero(centre - 2 * self._R <= upper)
                d = box_distance(pose[i[cand]], pose[j[cand]], self._hl, self._hw)
                k = int(np.argmin(d))
                best = float(d[k]), (int(i[cand[k]]), int(j[cand[k]]))
                if not exact or best[0] <= h - 2 * self._R or len(i) == N * (N - 1) // 2:
                    return best
            h *= 2.0
            i, j, d2, _ = self._near(pose, h)

    def obstacle_clearance(self, pose: np.ndarray, below: float | None = None, bound: bool = False):
        """Smallest distance from any footprint to an obstacle or wall cell next to it -> (m, robot, (row, col)).

        With ``below``, only pairs whose lower bound (centre to square minus circumradius) is under it are
        measured (inf when none is).  Negative: the deepest footprint corner inside the other shape.
        ``bound``: also return the smallest lower bound over all robots (the distance to the cells beyond the
        3 x 3 neighbourhood is at least half a cell minus the circumradius).
        """
        c = self._cell
        far = c / 2 - self._R  # anything outside the 3 x 3 block is at least this far
        robot, cells, cx, cy = self._squares(np.floor(pose[:, :2] / c))
        if len(robot) == 0:
            return (np.inf, -1, (-1, -1), far) if bound else (np.inf, -1, (-1, -1))
        half = c / 2
        px, py = pose[robot, 0], pose[robot, 1]
        lb = np.hypot(np.maximum(np.abs(px - cx) - half, 0.0), np.maximum(np.abs(py - cy) - half, 0.0)) - self._R
        lb_min = min(float(lb.min()), far)
        if below is not None:
            keep = np.flatnonzero(lb < below)
            if len(keep) == 0:
                return (np.inf, -1, (-1, -1), lb_min) if bound else (np.inf, -1, (-1, -1))
        else:
            # all of them, but only squares whose lower bound can beat the best upper bound (centre distance minus
            # the inradius); exact while that bound is positive (a disjoint pair), so not pruned below it
            upper = float(lb.min()) + self._R - min(self._hl, self._hw)
            keep = np.flatnonzero(lb <= upper) if upper > 0 else np.arange(len(lb))
        robot, cells, cx, cy, px, py = robot[keep], cells[keep], cx[keep], cy[keep], px[keep], py[keep]
        yaw = pose[robot, 2]
        cth, sth = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        a, b = self._hl, self._hw
        lx = np.array([a, -a, -a, a])
        ly = np.array([b, b, -b, -b])
        # robot corners in the world, relative to the square's centre -> distance to the square (AABB)
        rx = px[:, None] + cth * lx - sth * ly - cx[:, None]  # [P, 4]
        ry = py[:, None] + sth * lx + cth * ly - cy[:, None]
        ox, oy = np.abs(rx) - half, np.abs(ry) - half
        d1 = np.hypot(np.maximum(ox, 0.0), np.maximum(oy, 0.0))  # [P, 4]
        in1 = np.minimum(np.maximum(ox, oy), 0.0)  # <= 0: depth of a corner inside the square
        # square corners in the robot frame -> distance to the footprint box
        qx = (cx[:, None] + half * _SX) - px[:, None]
        qy = (cy[:, None] + half * _SY) - py[:, None]
        ux, uy = np.abs(cth * qx + sth * qy) - a, np.abs(-sth * qx + cth * qy) - b
        d2 = np.hypot(np.maximum(ux, 0.0), np.maximum(uy, 0.0))
        in2 = np.minimum(np.maximum(ux, uy), 0.0)
        d = np.minimum(d1.min(1), d2.min(1))
        depth = np.minimum(in1.min(1), in2.min(1))
        d = np.where(d > 0, d, depth)
        k = int(np.argmin(d))
        out = float(d[k]), int(robot[k]), (int(cells[k, 0]), int(cells[k, 1]))
        return (*out, lb_min) if bound else out

    def _squares(self, floor_xy: np.ndarray) -> tuple:
        """The obstacle / wall squares of the 3 x 3 block around each robot (floor_xy float[N, 2]: floor of the
        centres over the cell size) -> (robot int[P], cells int[P, 2], square centres cx, cy float[P]), robot by
        robot and row-major in each block; kept while no robot changes cell (robots change cells rarely)."""
        key = floor_xy.tobytes()
        if key == self._squares_key:
            return self._squares_val
        H = self._H
        col = floor_xy[:, 0].astype(np.int64)
        row = H - 1 - floor_xy[:, 1].astype(np.int64)
        nb = np.stack([row, col], -1)[:, None, :] + _NEIGHBOURS  # [N, 9, 2]
        rr = np.clip(nb[..., 0] + 1, 0, self._blocked.shape[0] - 1)
        cc = np.clip(nb[..., 1] + 1, 0, self._blocked.shape[1] - 1)
        robot, slot = np.nonzero(self._blocked[rr, cc])
        cells = nb[robot, slot]  # [P, 2]
        c = self._cell
        cx = (cells[:, 1] + 0.5) * c  # square centres [P]
        cy = (H - cells[:, 0] - 0.5) * c
        self._squares_key, self._squares_val = key, (robot, cells, cx, cy)
        return self._squares_val

    # ------------------------------------------------------------------ per control period
    def control_step(self, qpos_base: np.ndarray, qvel_base: np.ndarray, wheel_vel: np.ndarray,
                     yaw: np.ndarray | None = None, cos_sin: tuple | None = None) -> tuple:  # fmt: skip
        """qpos_base float[N, 7] and qvel_base float[N, 6] of the free joints, wheel_vel float[N, 2] (rad/s);
        ``yaw`` float[N] (the heading of those quaternions) and ``cos_sin`` (its cosine and sine) when the caller
        has them.  Returns (cos, sin) of the yaw, for the caller's controller.

        Tilt and slip are maxima over the interval, so the periods' inputs are kept (the arrays are the caller's
        fresh gathers, not copied) and evaluated together when the interval is taken: the same numbers, in one
        pass of numpy calls per sample instead of one per control period."""
        if yaw is None:
            yaw = yaw_from_quat(qpos_base[:, 3:7])
        c, sn = cos_sin if cos_sin is not None else (np.cos(yaw), np.sin(yaw))
        self._periods.append((qpos_base, qvel_base, wheel_vel, c, sn))
        return c, sn

    def _flush_periods(self) -> None:
        """Tilt (rad) and wheel slip (m/s) of the control periods since the last flush, into the interval."""
        if not self._periods:
            return
        qpos, qvel, wheel, c, sn = (np.concatenate(a) for a in zip(*self._periods))  # [P * N, ...]
        self._periods = []
        s = self._int
        q = qpos[:, 3:7]
        # tilt: angle between the body's z axis and the world's (1 - 2 (qx^2 + qy^2) is z_body . z_world)
        cz = np.minimum(np.maximum(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0), 1.0)
        tilt = float(np.arccos(cz).max())
        # slip: wheel rim speed against the ground speed of the wheel's contact point (planar)
        v = qvel[:, 0] * c + qvel[:, 1] * sn  # forward speed (world linear vel)
        # free joint angular velocity is in the body frame: z is the yaw rate when flat
        half = qvel[:, 5] * self._track / 2
        rim = wheel * self._r  # [P * N, 2] minus the ground speeds (v -/+ omega track / 2)
        rim[:, 0] -= v - half
        rim[:, 1] -= v + half
        slip = float(np.abs(rim).max())
        if tilt > s["tilt"]:
            s["tilt"] = tilt
        if slip > s["slip"]:
            s["slip"] = slip

    # ------------------------------------------------------------------ record
    def take(self) -> dict:
        """The current interval's extremes; starts a new interval."""
        self._flush_periods()
        out, self._int = self._int, self._fresh()
        return out
