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
#: the neighbour lists' skin (m): a list holds the geoms within a robot's reach plus this when it was made, and is
#: made again once the robot and the moving geoms have moved (or its reach has grown) by more than that
_SKIN = 0.5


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
        self._hit_geom = np.full((N, B), -1, dtype=np.int64)
        self._casts: list = []  # the batched casts of the last scan whose geoms are not yet in _hit_geom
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
        self._pose_cache = None  # (its rebuild also drops the neighbour lists, which index the live geoms)
        self._sectors = None
        # the mj_multiRay reference sees the same geoms: solid ones in group 0-5 (all), minus non-solid by group
        self._groups = None

    def reset(self) -> None:
        self._pose_cache = None
        self.rebuilds = 0  # neighbour-list builds (batched caster)
        self.ranges[:] = np.inf
        self._hit_geom[:] = -1
        self._casts = []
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
            with np.errstate(divide="ignore", invalid="ignore"):  # (rays parallel to a slab: once per scan)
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
        self._hit_geom[:] = -1
        self._casts = []
        for i in np.flatnonzero(on):
            pnt = np.array([pose[i, 0], pose[i, 1], self.spec.height])
            mujoco.mj_multiRay(m, data, pnt, vec[i].reshape(-1), None, 1, int(self.body[i]), gid, dist, None, B, reach)
            r = dist.copy()
            # grid lines / markers are not solid: a ray that only hits those sees nothing
            bad = (gid < 0) | (r < 0) | (r > reach)
            bad |= ~solid[np.maximum(gid, 0)]
            r[bad] = np.inf
            self.ranges[i] = r
            self._hit_geom[i] = np.where(bad, -1, gid)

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
            self._nlist = None  # the neighbour lists (_neighbours) index the live geoms: made again
        G, mv, G_mv, rbound, size, owner, typ = self._live_static
        gpos, gmat = self._pose_cache  # [G, 3], [G, 3, 3] (columns: the geom's axes in the world)
        gpos[mv] = data.geom_xpos[G_mv]
        gmat[mv] = data.geom_xmat[G_mv].reshape(-1, 3, 3)
        # geoms that cross the scan plane (bounding sphere) and lie within reach of the robot, not its own
        near_plane = np.abs(gpos[:, 2] - h) <= rbound
        self.ranges[:] = np.inf
        self._hit_geom[:] = -1
        self._casts = []
        act = np.flatnonzero(on)  # [A] the scanning robots (standing ones have no field)
        if len(act) == 0:
            return
        ri, gi = self._candidates(pose, act, reach, gpos, rbound, near_plane, owner)  # sorted by robot, then geom
        rx = pose[ri, 0] - gpos[gi, 0]  # [P] the robot's centre from the geom's
        ry = pose[ri, 1] - gpos[gi, 1]
        # boxes: the distance to their footprint in the plane (the bounding circle of a long shelf or the border
        # wall is far too loose); a box tilted out of the plane keeps its bounding circle
        box = (typ[gi] == _BOX) & (np.abs(gmat[gi, 2, 2]) > 1.0 - 1e-6)
        if box.any():
            g = gi[box]
            ex, ey = rx[box], ry[box]
            lx = np.abs(ex * gmat[g, 0, 0] + ey * gmat[g, 1, 0]) - size[g, 0]
            ly = np.abs(ex * gmat[g, 0, 1] + ey * gmat[g, 1, 1]) - size[g, 1]
            ok = np.ones(len(ri), dtype=bool)
            ok[box] = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)) < reach[ri[box]]
            ri, gi, rx, ry = ri[ok], gi[ok], rx[ok], ry[ok]
        if len(ri) == 0:
            return
        sec = np.zeros(N) if sector is None or half_angle >= math.pi else np.asarray(sector, dtype=np.float64)
        full = sec[ri] == 0
        use = np.ones(len(ri), dtype=bool)  # the pairs to cast
        if not full.all():
            # beams within +-half_angle of the travel direction, and geoms whose bounding circle reaches that sector
            pr, pg, px, py = ri[~full], gi[~full], rx[~full], ry[~full]
            sign = sec[pr]
            bearing = np.arctan2(-py, -px) - pose[pr, 2] - np.where(sign > 0, 0.0, math.pi)
            off = np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)
            dist = np.hypot(px, py)
            spread = np.where(
                dist <= rbound[pg], math.pi, np.arcsin(np.clip(rbound[pg] / np.maximum(dist, 1e-9), 0, 1))
            )
            keep = off <= half_angle + spread + 1e-9
            if lane is not None:
                # only geoms that reach into the travel lane |y| <= lane (robot frame): an upright box by its
                # footprint's extent across the lane, anything else by its bounding radius
                th = pose[pr, 2]
                ux, uy = -np.sin(th), np.cos(th)  # [Q] the robot's left axis
                across = np.abs(-px * ux - py * uy)  # the geom centre's distance from the lane axis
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
        ri, gi = ri[use], gi[use]
        B = self.spec.beams
        sectors = self._sector_beams(half_angle)
        sign = sec[ri]
        whole = sign == 0 if sectors is not None else np.ones(len(ri), dtype=bool)
        if whole.any():  # robots scanning all around (a turn's disc field, or no sector given)
            self._cast(pose, gpos, gmat, G, size, typ, ri[whole], gi[whole], np.arange(B)[None], reach)
        if not whole.all():
            # each travel-field pair casts only its sector's beams (a quarter of the circle or less: the array
            # sizes are what costs), forward and backward ones in one cast with a row of beam indices per pair
            fwd, rev = sectors
            part = ~whole
            beams = np.where((sign[part] > 0)[:, None], fwd[None], rev[None])  # [P, K]
            self._cast(pose, gpos, gmat, G, size, typ, ri[part], gi[part], beams, reach)

    def _candidates(self, pose: np.ndarray, act: np.ndarray, reach: np.ndarray, gpos: np.ndarray, rbound: np.ndarray,
                    near_plane: np.ndarray, owner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The (robot, live geom) pairs whose bounding circle lies within the robot's reach and that cross the scan
        plane, not the robot's own: int[P] each, sorted by robot, then geom.  Only the pairs on each robot's
        neighbour list are tested (a Verlet list: the geoms within its reach plus a skin when the list was made,
        made again once the robot and the geoms have moved, or its reach has grown, by more than the skin), so
        the exact test runs on a few pairs instead of every robot-geom pair, and gives the same pairs."""
        ptr, nb = self._neighbours(pose, act, reach, gpos, rbound)
        lens = ptr[act + 1] - ptr[act]  # [A]
        ri = np.repeat(act, lens)
        gi = nb[np.repeat(ptr[act] - np.cumsum(lens) + lens, lens) + np.arange(int(lens.sum()))]
        rx, ry = pose[ri, 0] - gpos[gi, 0], pose[ri, 1] - gpos[gi, 1]
        # the bounding circle within reach (squared distances: no square root over every robot-geom pair)
        ok = rx * rx + ry * ry < (reach[ri] + rbound[gi]) ** 2
        ok &= near_plane[gi] & (owner[gi] != ri)
        return ri[ok], gi[ok]

    def _neighbours(self, pose: np.ndarray, act: np.ndarray, reach: np.ndarray, gpos: np.ndarray,
                    rbound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Each robot's neighbour list as CSR (ptr int[N + 1], live geom indices in order), made again when a
        scanning robot's displacement since it was made, plus the farthest any moving geom has moved, plus its
        reach exceed the radius it was made for (then no geom within its reach can be missing)."""
        nl = self._nlist
        mv = self._live_static[1]  # the moving live geoms
        if nl is not None:
            ptr, nb, origin, radius, mv_origin = nl
            moved = np.hypot(pose[act, 0] - origin[act, 0], pose[act, 1] - origin[act, 1])  # [A]
            dg = gpos[mv, :2] - mv_origin  # [M]
            drift = float(np.sqrt((dg * dg).sum(axis=1).max())) if len(mv) else 0.0
            if np.all(moved + drift + reach[act] <= radius[act]):
                return ptr, nb
        origin = pose[:, :2].copy()
        radius = reach + _SKIN  # [N]
        rx = origin[:, None, 0] - gpos[None, :, 0]  # [N, G]
        ry = origin[:, None, 1] - gpos[None, :, 1]
        rows, cols = np.nonzero(rx * rx + ry * ry < (radius[:, None] + rbound[None]) ** 2 + 1e-9)
        ptr = np.concatenate(([0], np.cumsum(np.bincount(rows, minlength=len(pose)))))
        self._nlist = (ptr, cols, origin, radius, gpos[mv, :2].copy())
        self.rebuilds += 1
        return ptr, cols

    def _sector_beams(self, half_angle: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The beams within +-half_angle of forward and of backward, int[K] each (the shorter padded with its
        last beam, so both have K; None: every beam, a full circle); made once per half angle."""
        if half_angle >= math.pi:
            return None
        if self._sectors is None or self._sectors[0] != half_angle:
            fwd, rev = (
                np.flatnonzero(np.abs((self.angles - c + math.pi) % (2 * math.pi) - math.pi) <= half_angle)
                for c in (0, math.pi)
            )
            K = max(len(fwd), len(rev))
            fwd, rev = (np.concatenate((b, np.full(K - len(b), b[-1]))) for b in (fwd, rev))
            self._sectors = (half_angle, (fwd, rev))
        return self._sectors[1]

    def _cast(self, pose, gpos, gmat, G, size_all, typ_all, ri, gi, beams: np.ndarray, reach: np.ndarray) -> None:
        """Cast the pairs (robot ri, geom gi: sorted by robot; a robot's pairs share one beam row) and write the
        robots' ranges; ``beams`` int[P, K] (or [1, K] for all pairs): each pair's beam indices (a repeated index
        casts the same ray twice)."""
        if len(ri) == 0:
            return
        h = self.spec.height
        K = beams.shape[1]
        cb, sb = self.cos[beams], self.sin[beams]  # [P, K] or [1, K]
        th = pose[ri, 2:3]  # [P, 1]
        c, s = np.cos(th), np.sin(th)
        vx = c * cb - s * sb  # [P, K] world beam directions (horizontal: z = 0)
        vy = s * cb + c * sb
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
        if typ.min() == typ.max():  # one kind of geom (mostly boxes: shelves, walls, hulls)
            t = _SHAPES[int(typ[0])](lo, ld, size)
        else:
            for kind, fn in _SHAPES.items():
                sel = np.flatnonzero(typ == kind)
                if len(sel):
                    t[sel] = fn(lo[sel], [x[sel] for x in ld], size[sel])
        t[~(t <= reach[ri, None])] = np.inf
        starts = np.concatenate(([0], np.flatnonzero(ri[1:] != ri[:-1]) + 1))  # first pair of each robot
        robots = ri[starts]
        # [n, K] each robot's beams
        rows = np.broadcast_to(beams, (len(starts), K)) if len(beams) == 1 else beams[starts]
        best = np.minimum.reduceat(t, starts, axis=0)  # [n, K]
        self.ranges[robots[:, None], rows] = best
        # which geom each beam hit is only read for a few robots (what is in a field, a group's partners): kept
        # to be resolved when asked for (hit_geom, hit)
        self._casts.append((t, starts, robots, rows, G[gi], best))

    @property
    def hit_geom(self) -> np.ndarray:
        """The geom each beam of the last scan hit, int[N, B] (-1: none)."""
        for t, starts, robots, rows, geoms, best in self._casts:
            arg = _argmin_segments(t, starts, best)  # [n, K] pair index of each beam's nearest hit
            self._hit_geom[robots[:, None], rows] = np.where(np.isfinite(best), geoms[arg], -1)
        self._casts = []
        return self._hit_geom

    def hit(self, robot: int, beam: int) -> int:
        """The geom robot's beam hit in the last scan (-1: none): ``hit_geom[robot, beam]`` without resolving
        the whole scan."""
        for t, starts, robots, rows, geoms, best in self._casts:
            k = np.searchsorted(robots, robot)
            if k < len(robots) and robots[k] == robot:
                row = rows[k]
                b = beam if len(row) == self.spec.beams and row[beam] == beam else int(np.argmax(row == beam))
                if row[b] != beam or not best[k, b] < np.inf:
                    return -1
                end = starts[k + 1] if k + 1 < len(starts) else len(t)
                return int(geoms[starts[k] + int(t[starts[k] : end, b].argmin())])
        return int(self._hit_geom[robot, beam])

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


_SHAPES = {_BOX: _slab, _CYL: _cylinder, _SPHERE: _sphere}  # the ray casters by geom type


def _argmin_segments(t: np.ndarray, starts: np.ndarray, best: np.ndarray) -> np.ndarray:
    """Per segment of rows (starting at ``starts``) and column, the row index of the minimum: int[n, B] (the first
    one on a tie, as ``argmin``).  ``best`` float[n, B]: the segments' minima (``np.minimum.reduceat``)."""
    seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(t)]))  # [P] segment of each row
    rows = np.where(t == best[seg], np.arange(len(t))[:, None], len(t))  # [P, B] rows holding their minimum
    return np.minimum.reduceat(rows, starts, axis=0)


__all__ = ["METHODS", "Scanner", "ScannerSpec"]
