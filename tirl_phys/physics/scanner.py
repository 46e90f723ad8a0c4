"""A simulated 2D safety laser scanner on every robot: MuJoCo ray casting against the whole scene.

Each robot carries a scan plane ``height`` m above the floor at its centre; ``beams`` rays spread evenly
over ``fov`` (centred on the robot's forward axis) are cast against every geom of the model except the
robot's own body (``mj_multiRay``'s ``bodyexclude``), so shelves, walls, other robots and obstacles dropped
into the scene later (:mod:`.obstacles`) are all seen the same way, from the *true* poses: the scanner is a
physical sensor, not the localisation's belief.  A scan is taken every ``scan_time`` s (the scanner's scan
cycle); between two scans the last one is held, as a real scanner's outputs are.  Ranges beyond
``max_range`` read ``inf`` (nothing seen); ``range_noise`` adds Gaussian noise (m, sigma) to each hit.

The defaults follow a common compact safety laser scanner's data sheet (SICK nanoScan3; figures and
the decimation argument in ``assets/agv/README.md``, section "Safety scanner"): protective-field range 3 m,
scan cycle 30 ms, response time 70 ms.  Two scanners on opposite corners of a bidirectional AGV cover the
full circle, which this model folds into one 360-degree scan plane at the robot's centre.

One :meth:`Scanner.scan` call per control period scans the whole fleet; the installed MuJoCo's batched
ray API is ``mj_multiRay`` (many rays from one origin), so the call casts one ``mj_multiRay`` per robot,
with the ray length cut off at ``max_range`` so geoms farther away are skipped by MuJoCo's bounding test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class ScannerSpec:
    """Scanner settings (SI units).  beams: rays per scan; fov: scanning angle (rad, <= 2 pi); max_range (m);
    scan_time: scan cycle (s); response_time: from an object entering a field to the safety output
    switching (s; used by the field sizing in :mod:`.safety`); range_noise: sigma of each range (m);
    height: scan plane above the floor (m); tolerance: the scanner's measurement tolerance TZ (m), a
    supplement of every protective field."""

    beams: int = 120
    fov: float = 2 * math.pi
    max_range: float = 3.0
    scan_time: float = 0.030
    response_time: float = 0.070
    range_noise: float = 0.005
    height: float = 0.10
    tolerance: float = 0.065

    def __post_init__(self) -> None:
        if not (isinstance(self.beams, int) and not isinstance(self.beams, bool) and self.beams >= 1):
            raise InputError(f"scanner beams must be a whole number >= 1, got {self.beams!r}")
        for name in ("fov", "max_range", "scan_time", "response_time", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"scanner {name} must be a positive number, got {v!r}")
        if self.fov > 2 * math.pi + 1e-9:
            raise InputError(f"scanner fov must be <= 2 pi rad, got {self.fov!r}")
        for name in ("range_noise", "tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"scanner {name} must be a number >= 0, got {v!r}")

    def angles(self) -> np.ndarray:
        """Beam angles float[B] in the robot frame (rad, 0 = forward, counter-clockwise)."""
        B = self.beams
        if self.fov >= 2 * math.pi - 1e-9:
            return -math.pi + (np.arange(B) + 0.5) * (2 * math.pi / B)
        return -self.fov / 2 + np.arange(B) * (self.fov / max(B - 1, 1))

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


_BOX, _CYL, _SPHERE = (
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
)
METHODS = ("batched", "mujoco")


class Scanner:
    """Scans every robot of a scene; ``ranges`` float[N, B] is the latest scan (inf: no return).

    ``robot_geom`` int[ngeom] (the scene's ``geom_robot``: robot index or -1) tells each robot's own geoms,
    which its rays do not see.  ``method``: ``batched`` (default: every robot's rays against MuJoCo's live
    geom poses in one vectorised pass; boxes, cylinders and spheres, the primitives a scene holds) or
    ``mujoco`` (one ``mj_multiRay`` per robot, the reference the batched caster is tested against).
    Only solid geoms are seen (``contype`` or ``conaffinity`` set: what the physics collides with), so grid
    lines and goal markers are not.
    """

    def __init__(self, model: mujoco.MjModel, robot_body: np.ndarray, robot_geom: np.ndarray,
                 spec: ScannerSpec | None = None, rng: np.random.Generator | None = None,
                 method: str = "batched"):  # fmt: skip
        if method not in METHODS:
            raise InputError(f"scanner method must be one of {', '.join(METHODS)}, got {method!r}")
        self.spec = spec or ScannerSpec()
        self.method = method
        self.model = model
        self.body = np.asarray(robot_body, dtype=np.int64)  # [N] each robot's base body (excluded from its rays)
        self.angles = self.spec.angles()  # [B]
        self.cos, self.sin = np.cos(self.angles), np.sin(self.angles)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        N, B = len(self.body), self.spec.beams
        self.ranges = np.full((N, B), np.inf)
        self.hit_geom = np.full((N, B), -1, dtype=np.int64)
        self.refresh(robot_geom)
        self.reset()

    def refresh(self, robot_geom: np.ndarray) -> None:
        """Re-read the model's solid geoms (after obstacles were added to a recompiled model)."""
        m = self.model
        solid = (m.geom_contype | m.geom_conaffinity) != 0
        kind = np.isin(m.geom_type, (_BOX, _CYL, _SPHERE))
        self._geoms = np.flatnonzero(solid & kind)  # [G] candidates of the batched caster
        self._type = m.geom_type[self._geoms]
        self._size = m.geom_size[self._geoms]  # [G, 3]
        self._rbound = m.geom_rbound[self._geoms]
        self._owner = np.asarray(robot_geom)[self._geoms]  # [G] robot index or -1
        body = m.geom_bodyid[self._geoms]
        # geoms welded to the world (shelves, walls) never move: their poses are read once per run
        self._moving = (m.body_weldid[body] != 0) | (m.body_mocapid[body] >= 0)  # robots, mocap obstacles
        self._pose_cache = None
        # the mj_multiRay reference sees the same geoms: solid ones in group 0-5 (all), minus non-solid by group
        self._groups = None

    def reset(self) -> None:
        self._pose_cache = None
        self.ranges[:] = np.inf
        self.hit_geom[:] = -1
        self._next = 0.0
        self.scans = 0  # scans taken (fleet-wide)

    def due(self, time: float) -> bool:
        """True when a new scan cycle starts at ``time`` (s)."""
        return time >= self._next - 1e-9

    def scan(self, data: mujoco.MjData, pose: np.ndarray, time: float | None = None,
             cutoff: float | np.ndarray | None = None, active: np.ndarray | None = None,
             sector: np.ndarray | None = None, half_angle: float = math.pi,
             lane: float | None = None) -> np.ndarray:  # fmt: skip
        """Scan from the true poses float[N, 3] (x, y, yaw); returns ranges float[N, B] (m, inf: nothing).

        With ``time`` given, a scan is only taken when its cycle is due (otherwise the last scan is returned).
        ``cutoff`` (m, <= max_range; one number or float[N], per robot): returns farther than this are not needed
        (the largest field) and read inf.
        ``active`` bool[N]: only these robots scan (the others' fields are off: standing robots); all by default.
        ``sector`` float[N] (+1 forward, -1 backward, 0 all around) with ``half_angle`` (rad): the beams outside
        +-half_angle of that direction read inf: a travel field only uses the beams that can reach it, so a
        moving robot's rays are only tested against the geoms in its sector (the batched caster only).
        ``lane`` (m, with ``sector``): those beams only see the geoms that reach into the lane ``|y| <= lane`` of
        the robot's frame (its travel field's width): a return there, and anything in front of one, lies in that
        lane (the ray from the centre to it does), so the field's returns are the full scan's; beams that would
        only hit a geom beside the lane read inf.
        ``data`` must hold the current kinematics (after mj_step / mj_forward)."""
        if time is not None:
            if not self.due(time):
                return self.ranges
            self._next = time + self.spec.scan_time
        on = np.ones(len(pose), dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if self.method == "mujoco":
            reach = self.spec.max_range if cutoff is None else min(float(np.max(cutoff)), self.spec.max_range)
            self._scan_mujoco(data, pose, reach, on)
        else:
            reach = np.full(len(pose), self.spec.max_range)  # [N] per robot
            if cutoff is not None:
                reach = np.minimum(np.broadcast_to(np.asarray(cutoff, dtype=np.float64), reach.shape), reach)
            self._scan_batched(data, pose, reach, on, sector, half_angle, lane)
        sp = self.spec
        if sp.range_noise > 0:
            hit = np.isfinite(self.ranges)
            self.ranges[hit] += sp.range_noise * self._rng.standard_normal(int(hit.sum()))
            np.maximum(self.ranges, 0.0, out=self.ranges)
        self.scans += 1
        return self.ranges

    def _directions(self, pose: np.ndarray) -> np.ndarray:
        """World beam directions float[N, B, 3] (horizontal)."""
        th = pose[:, 2:3]  # [N, 1]
        c, s = np.cos(th), np.sin(th)
        out = np.zeros((len(pose), self.spec.beams, 3))
        out[:, :, 0] = c * self.cos - s * self.sin
        out[:, :, 1] = s * self.cos + c * self.sin
        return out

    def _scan_mujoco(self, data: mujoco.MjData, pose: np.ndarray, reach: float, on: np.ndarray) -> None:
        B = self.spec.beams
        vec = self._directions(pose)
        gid = np.zeros(B, dtype=np.int32)
        dist = np.zeros(B)
        m = self.model
        solid = np.zeros(m.ngeom, dtype=bool)
        solid[self._geoms] = True
        self.ranges[:] = np.inf
        self.hit_geom[:] = -1
        for i in np.flatnonzero(on):
            pnt = np.array([pose[i, 0], pose[i, 1], self.spec.height])
            mujoco.mj_multiRay(m, data, pnt, vec[i].reshape(-1), None, 1, int(self.body[i]), gid, dist, None, B, reach)
            r = dist.copy()
            # grid lines / markers are not solid: a ray that only hits those sees nothing
            bad = (gid < 0) | (r < 0) | (r > reach)
            bad |= ~solid[np.maximum(gid, 0)]
            r[bad] = np.inf
            self.ranges[i] = r
            self.hit_geom[i] = np.where(bad, -1, gid)

    def _scan_batched(self, data: mujoco.MjData, pose: np.ndarray, reach: np.ndarray, on: np.ndarray,
                      sector: np.ndarray | None, half_angle: float, lane: float | None = None) -> None:  # fmt: skip
        N, h = len(pose), self.spec.height
        if self._pose_cache is None:
            # the geoms that can cross the scan plane: all but those on the robots (which stay upright, body
            # origin on the floor) that lie wholly above or below it, such as wheels and casters
            G0 = self._geoms
            z = data.geom_xpos[G0, 2]
            keep = (self._owner < 0) | (np.abs(z - h) <= self._rbound + 0.02)
            self._live = np.flatnonzero(keep)  # indices into self._geoms
            live = self._live
            G = G0[live]
            mv = np.flatnonzero(self._moving[live])
            self._pose_cache = (data.geom_xpos[G].copy(), data.geom_xmat[G].reshape(-1, 3, 3).copy())
            # what does not change during a run, gathered once
            self._live_static = (G, mv, G[mv], self._rbound[live], self._size[live], self._owner[live],
                                 self._type[live])  # fmt: skip
        G, mv, G_mv, rbound, size, owner, typ = self._live_static
        gpos, gmat = self._pose_cache  # [G, 3], [G, 3, 3] (columns: the geom's axes in the world)
        gpos[mv] = data.geom_xpos[G_mv]
        gmat[mv] = data.geom_xmat[G_mv].reshape(-1, 3, 3)
        # geoms that cross the scan plane (bounding sphere) and lie within reach of the robot, not its own
        near_plane = np.abs(gpos[:, 2] - h) <= rbound
        self.ranges[:] = np.inf
        self.hit_geom[:] = -1
        act = np.flatnonzero(on)  # [A] the scanning robots (standing ones have no field)
        if len(act) == 0:
            return
        rx = pose[act, None, 0] - gpos[None, :, 0]  # [A, G]
        ry = pose[act, None, 1] - gpos[None, :, 1]
        # the bounding circle within reach (squared distances: no square root over every robot-geom pair)
        cand = rx * rx + ry * ry < (reach[act, None] + rbound[None]) ** 2
        cand &= near_plane[None] & (owner[None] != act[:, None])
        ai, gi = np.nonzero(cand)  # pairs, sorted by robot
        ri = act[ai]
        # boxes: the distance to their footprint in the plane (the bounding circle of a long shelf or the border
        # wall is far too loose); a box tilted out of the plane keeps its bounding circle
        box = (typ[gi] == _BOX) & (np.abs(gmat[gi, 2, 2]) > 1.0 - 1e-6)
        if box.any():
            k, g = ai[box], gi[box]
            ex, ey = rx[k, g], ry[k, g]
            lx = np.abs(ex * gmat[g, 0, 0] + ey * gmat[g, 1, 0]) - size[g, 0]
            ly = np.abs(ex * gmat[g, 0, 1] + ey * gmat[g, 1, 1]) - size[g, 1]
            ok = np.ones(len(ri), dtype=bool)
            ok[box] = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)) < reach[ri[box]]
            ai, ri, gi = ai[ok], ri[ok], gi[ok]
        if len(ri) == 0:
            return
        sec = np.zeros(N) if sector is None or half_angle >= math.pi else np.asarray(sector, dtype=np.float64)
        full = sec[ri] == 0
        use, allowed = np.ones(len(ri), dtype=bool), None  # pairs to cast; beams each pair may use (None: all)
        if not full.all():
            # beams within +-half_angle of the travel direction, and geoms whose bounding circle reaches that sector
            pa, pr, pg = ai[~full], ri[~full], gi[~full]
            sign = sec[pr]
            bearing = np.arctan2(-ry[pa, pg], -rx[pa, pg]) - pose[pr, 2] - np.where(sign > 0, 0.0, math.pi)
            off = np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)
            dist = np.hypot(rx[pa, pg], ry[pa, pg])
            spread = np.where(
                dist <= rbound[pg], math.pi, np.arcsin(np.clip(rbound[pg] / np.maximum(dist, 1e-9), 0, 1))
            )
            keep = off <= half_angle + spread + 1e-9
            if lane is not None:
                # only geoms that reach into the travel lane |y| <= lane (robot frame): an upright box by its
                # footprint's extent across the lane, anything else by its bounding radius
                th = pose[pr, 2]
                ux, uy = -np.sin(th), np.cos(th)  # [Q] the robot's left axis
                across = np.abs(-rx[pa, pg] * ux - ry[pa, pg] * uy)  # the geom centre's distance from the lane axis
                ext = rbound[pg].copy()
                upright = (typ[pg] == _BOX) & (np.abs(gmat[pg, 2, 2]) > 1.0 - 1e-6)
                if upright.any():
                    g = pg[upright]
                    ext[upright] = (
                        np.abs(ux[upright] * gmat[g, 0, 0] + uy[upright] * gmat[g, 1, 0]) * size[g, 0]
                        + np.abs(ux[upright] * gmat[g, 0, 1] + uy[upright] * gmat[g, 1, 1]) * size[g, 1]
                    )
                keep &= across - ext <= lane + 1e-9
            use[~full] = keep
            fwd, rev = (
                np.abs((self.angles - c + math.pi) % (2 * math.pi) - math.pi) <= half_angle for c in (0, math.pi)
            )
            allowed = np.ones((len(ri), self.spec.beams), dtype=bool)  # [P, B]
            allowed[~full] = np.where((sign > 0)[:, None], fwd[None], rev[None])
            allowed = allowed[use]
        # one cast for every pair (the beam sets differ per robot: the sizes are small, the calls are what costs)
        self._cast(pose, gpos, gmat, G, size, typ, ri[use], gi[use], np.arange(self.spec.beams), reach, allowed)

    def _cast(self, pose, gpos, gmat, G, size_all, typ_all, ri, gi, beams: np.ndarray, reach: np.ndarray,
              allowed: np.ndarray | None = None) -> None:  # fmt: skip
        """Cast beams int[K] of the pairs (robot ri, geom gi: sorted by robot) and write the robots' ranges;
        ``allowed`` bool[P, K]: the beams each pair may use (the others read inf), None: all."""
        if len(ri) == 0:
            return
        h = self.spec.height
        K = len(beams)
        cb, sb = self.cos[beams], self.sin[beams]
        th = pose[:, 2:3]
        c, s = np.cos(th), np.sin(th)
        vx = (c * cb - s * sb)[ri]  # [P, K] world beam directions (horizontal: z = 0)
        vy = (s * cb + c * sb)[ri]
        R = gmat[gi]  # [P, 3, 3]
        rel = np.empty((len(ri), 3))  # [P, 3] the scan origin (robot centre at the scan height) from the geom
        rel[:, :2] = pose[ri, :2] - gpos[gi, :2]
        rel[:, 2] = h - gpos[gi, 2]
        lo = np.einsum("pij,pi->pj", R, rel)  # [P, 3] origin in the geom frame
        # directions in the geom frame, one component at a time: ld_j = R[0, j] vx + R[1, j] vy
        ld = [R[:, 0, j, None] * vx + R[:, 1, j, None] * vy for j in range(3)]  # 3 x [P, K]
        size = size_all[gi]  # [P, 3]
        t = np.full((len(ri), K), np.inf)
        typ = typ_all[gi]
        with np.errstate(divide="ignore", invalid="ignore"):
            for kind, fn in ((_BOX, _slab), (_CYL, _cylinder), (_SPHERE, _sphere)):
                sel = np.flatnonzero(typ == kind)
                if len(sel) == len(typ):
                    t = fn(lo, ld, size)
                elif len(sel):
                    t[sel] = fn(lo[sel], [x[sel] for x in ld], size[sel])
        t[~(t <= reach[ri, None])] = np.inf
        if allowed is not None:
            t[~allowed] = np.inf
        starts = np.concatenate(([0], np.flatnonzero(ri[1:] != ri[:-1]) + 1))  # first pair of each robot
        robots = ri[starts]
        best = np.minimum.reduceat(t, starts, axis=0)  # [n, K]
        self.ranges[robots[:, None], beams[None, :]] = best
        arg = _argmin_segments(t, starts, best)  # [n, K] pair index of each beam's nearest hit
        geom = G[gi[arg]]
        self.hit_geom[robots[:, None], beams[None, :]] = np.where(np.isfinite(best), geom, -1)

    def points(self, ranges: np.ndarray | None = None) -> np.ndarray:
        """Returns float[N, B, 2] in each robot's own frame (x forward, y left); no return: inf."""
        r = self.ranges if ranges is None else ranges
        with np.errstate(invalid="ignore"):
            pts = np.stack([r * self.cos, r * self.sin], axis=-1)
        pts[~np.isfinite(r)] = np.inf
        return pts


def _entry(tmin: np.ndarray, tmax: np.ndarray) -> np.ndarray:
    """Distance along the ray of the first surface crossed (the exit when the origin is inside), inf: none."""
    hit = (tmax >= tmin) & (tmax >= 0)
    return np.where(hit, np.where(tmin >= 0, tmin, tmax), np.inf)


def _interval(o: np.ndarray, d: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters [lo, hi] float[P, B] inside the slab |o + t d| <= half (o, half float[P], d float[P, B])."""
    o, half = o[:, None], half[:, None]
    t1 = (-half - o) / d
    t2 = (half - o) / d
    inside = np.abs(o) <= half  # a direction parallel to the slab: all of the ray or none of it
    par = d == 0
    lo = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return lo, hi


def _slab(lo: np.ndarray, ld: list, size: np.ndarray) -> np.ndarray:
    """Ray-box distances float[P, B]: origins lo float[P, 3] and directions ld (3 x float[P, B]) in the box frame."""
    a0, b0 = _interval(lo[:, 0], ld[0], size[:, 0])
    a1, b1 = _interval(lo[:, 1], ld[1], size[:, 1])
    lo_t, hi_t = np.maximum(a0, a1), np.minimum(b0, b1)
    flat = np.abs(ld[2]).max(axis=1) < 1e-3  # [P] (nearly) upright: a horizontal ray stays at its height
    if flat.all():  # within the box's height for its whole length in the box, or never: no z interval needed
        inside = np.abs(lo[:, 2]) <= size[:, 2]
        return np.where(inside[:, None], _entry(lo_t, hi_t), np.inf)
    a2, b2 = _interval(lo[:, 2], ld[2], size[:, 2])
    return _entry(np.maximum(lo_t, a2), np.minimum(hi_t, b2))


def _cylinder(lo: np.ndarray, ld: list, size: np.ndarray) -> np.ndarray:
    """Ray-cylinder (axis z, radius size[0], half height size[1]) distances float[P, B]."""
    ox, oy = lo[:, 0, None], lo[:, 1, None]
    dx, dy = ld[0], ld[1]
    r = size[:, 0, None]
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r * r
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    side = disc >= 0
    moving = a > 0
    t0 = np.where(moving, (-b - sq) / a, np.where(c <= 0, -np.inf, np.inf))
    t1 = np.where(moving, (-b + sq) / a, np.where(c <= 0, np.inf, -np.inf))
    t0 = np.where(side | ~moving, t0, np.inf)
    t1 = np.where(side | ~moving, t1, -np.inf)
    z0, z1 = _interval(lo[:, 2], ld[2], size[:, 1])
    return _entry(np.maximum(t0, z0), np.minimum(t1, z1))


def _sphere(lo: np.ndarray, ld: list, size: np.ndarray) -> np.ndarray:
    """Ray-sphere distances float[P, B] (directions are unit vectors)."""
    b = lo[:, 0, None] * ld[0] + lo[:, 1, None] * ld[1] + lo[:, 2, None] * ld[2]
    c = (lo * lo).sum(axis=1)[:, None] - (size[:, 0] ** 2)[:, None]
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    return np.where(disc >= 0, _entry(-b - sq, -b + sq), np.inf)


def _argmin_segments(t: np.ndarray, starts: np.ndarray, best: np.ndarray) -> np.ndarray:
    """Per segment of rows (starting at ``starts``) and column, the row index of the minimum: int[n, B] (the first
    one on a tie, as ``argmin``).  ``best`` float[n, B]: the segments' minima (``np.minimum.reduceat``)."""
    seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(t)]))  # [P] segment of each row
    rows = np.where(t == best[seg], np.arange(len(t))[:, None], len(t))  # [P, B] rows holding their minimum
    return np.minimum.reduceat(rows, starts, axis=0)


__all__ = ["METHODS", "Scanner", "ScannerSpec"]
