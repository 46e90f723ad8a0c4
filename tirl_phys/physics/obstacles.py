"""Obstacles nobody planned for: static objects dropped into free cells during a run.

The planner, the grid reference and the audit's grid checks never hear of them; only the physics (MuJoCo
contacts), the true clearance and the robots' safety scanners (:mod:`.scanner`) do.  Two kinds, sized
with the cells (the fleet is a small-scale warehouse: 0.24 m robots on 0.5 m cells):

- ``pallet``: a box filling 80% of a cell (0.4 x 0.4 m on 0.5 m cells), 0.15 m high;
- ``person``: a standing cylinder of radius 0.2 cells (0.1 m), 0.6 m high.

An :class:`ObstacleSpec` lists drops (kind, cell or random, time or random) and how many random ones to add;
``spec.sample(scenario, seed)`` fixes them (:class:`Drop`).  :func:`add_obstacles` adds one mocap body per
drop to a scene (parked out of the map until its time: the compiled model never changes during a run) and
:class:`ObstacleDropper` moves each into its cell at its time, or as soon after it as no robot stands there
(nobody drops a pallet onto a robot).  A JSON obstacles file::

    {"drops": [{"kind": "pallet", "cell": [1, 3], "time": 4.0}, {"kind": "person"}],
     "random": 2, "time": [2.0, 20.0], "kinds": ["pallet", "person"]}

Bad values raise :class:`~tirl_phys.errors.InputError` naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import InputError
from ..frames import cell_to_world, world_to_cell
from ..json_config import check_keys, read_json
from . import consts
from .footprint import corners, rectangle_distance

KINDS = ("pallet", "person")
PALLET_HALF = 0.4  # half the box side, in cells (0.4 -> 80% of a cell)
PALLET_HEIGHT = 0.15  # m
PERSON_RADIUS = 0.2  # cells
PERSON_HEIGHT = 0.6  # m
PARK = -50.0  # m: where obstacles wait, far outside every map
PREFIX = "unplanned/"


@dataclass(frozen=True)
class Drop:
    """One obstacle: ``kind``, its ``cell`` (row, col) and the ``time`` (s) it appears."""

    kind: str
    cell: tuple[int, int]
    time: float

    def to_dict(self) -> dict:
        return {"kind": self.kind, "cell": list(self.cell), "time": self.time}


@dataclass(frozen=True)
class ObstacleSpec:
    """drops: entries {kind, cell?, time?} (missing: random); random: extra random drops; time: [lo, hi] s of
    random times; kinds: the kinds random drops draw from."""

    drops: tuple[dict, ...] = ()
    random: int = 0
    time: tuple[float, float] = (1.0, 20.0)
    kinds: tuple[str, ...] = KINDS
    source: str = ""

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        if not isinstance(self.drops, (list, tuple)) or not all(isinstance(d, dict) for d in self.drops):
            raise InputError(f"{where}obstacles field drops must be a list of objects")
        for k, d in enumerate(self.drops):
            for key in d:
                if key not in ("kind", "cell", "time"):
                    raise InputError(f"{where}obstacles field drops[{k}].{key} is unknown (known: kind, cell, time)")
            if d.get("kind", "pallet") not in KINDS:
                raise InputError(f"{where}obstacles field drops[{k}].kind must be one of {', '.join(KINDS)}")
            cell = d.get("cell")
            if cell is not None and not (
                isinstance(cell, (list, tuple)) and len(cell) == 2 and all(isinstance(v, int) for v in cell)
            ):
                raise InputError(f"{where}obstacles field drops[{k}].cell must be [row, col], got {cell!r}")
            t = d.get("time")
            if t is not None and not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
                raise InputError(f"{where}obstacles field drops[{k}].time must be a number >= 0 s, got {t!r}")
        if not (isinstance(self.random, int) and self.random >= 0):
            raise InputError(f"{where}obstacles field random must be a whole number >= 0, got {self.random!r}")
        tm = self.time
        if not (isinstance(tm, (list, tuple)) and len(tm) == 2 and 0 <= tm[0] <= tm[1]):
            raise InputError(f"{where}obstacles field time must be [lo, hi] s with 0 <= lo <= hi, got {tm!r}")
        if not self.kinds or any(k not in KINDS for k in self.kinds):
            raise InputError(f"{where}obstacles field kinds must be a non-empty list of {', '.join(KINDS)}")
        object.__setattr__(self, "drops", tuple(dict(d) for d in self.drops))
        object.__setattr__(self, "time", (float(tm[0]), float(tm[1])))
        object.__setattr__(self, "kinds", tuple(self.kinds))

    @classmethod
    def load(cls, path: str | Path) -> ObstacleSpec:
        p = Path(path)
        d = read_json(p, "obstacles file", obj=True)
        check_keys(d, {f.name for f in dataclasses.fields(cls)} - {"source"}, p, "obstacles field")
        return cls(**d, source=str(p))

    def sample(self, scenario, seed: int) -> tuple[Drop, ...]:
        """The run's drops (seeded); random cells are free cells that are not any robot's start or goal."""
        where = f"{self.source}: " if self.source else ""
        rng = np.random.default_rng([int(seed), 0x0B57])
        H, W = scenario.shape
        taken = {tuple(c) for c in np.asarray(scenario.starts).tolist()} | {
            tuple(c) for c in np.asarray(scenario.goals).tolist()
        }
        free = [(r, c) for r in range(H) for c in range(W) if not scenario.obstacles[r, c] and (r, c) not in taken]
        out = []
        entries = list(self.drops) + [{"kind": str(rng.choice(self.kinds))} for _ in range(self.random)]
        for k, d in enumerate(entries):
            cell = d.get("cell")
            if cell is None:
                if not free:
                    raise InputError(f"{where}no free cell for a random obstacle in {scenario.name}")
                cell = free.pop(int(rng.integers(len(free))))
            else:
                r, c = cell
                if not (0 <= r < H and 0 <= c < W) or scenario.obstacles[r, c]:
                    raise InputError(
                        f"{where}obstacles drops[{k}].cell {list(cell)} is not a free cell of {scenario.name}"
                    )
            t = d.get("time")
            t = float(rng.uniform(*self.time)) if t is None else float(t)
            out.append(Drop(d.get("kind", "pallet"), (int(cell[0]), int(cell[1])), t))
        return tuple(out)


def add_obstacles(scene, drops) -> object:
    """A new :class:`~.scene.Scene` with one parked mocap obstacle per drop (geom ids of the old scene kept).

    The obstacles touch robot chassis (``BODY_BIT``) and count as obstacles in contact reports (a row of
    ``rects`` each: their cell)."""
    if not drops:
        return scene
    spec = _add_drops(scene.spec.copy(), drops, scene.scenario.cell_size)  # the scene's own spec stays as it was
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    old = scene.model.ngeom
    extra = model.ngeom - old
    geom_robot = np.concatenate([scene.geom_robot, np.full(extra, -1, dtype=np.int64)])
    geom_rect = np.concatenate([scene.geom_rect, np.full(extra, -1, dtype=np.int64)])
    rects = np.asarray(scene.rects)
    for k in range(len(drops)):
        geom_rect[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{PREFIX}{k}")] = len(rects) + k
    cells = np.array([[d.cell[0], d.cell[0], d.cell[1], d.cell[1]] for d in drops], dtype=np.int64)
    full = lambda: _add_drops(scene.render_spec().copy(), drops, scene.scenario.cell_size)  # noqa: E731
    return dataclasses.replace(scene, spec=spec, model=model, data=data, geom_robot=geom_robot, geom_rect=geom_rect,
                               rects=np.concatenate([rects, cells]), full_spec=full, _render={})  # fmt: skip


def _add_drops(spec, drops, c: float):
    """``spec`` with one parked mocap body per drop (appended to the world body, in drop order) -> ``spec``."""
    for k, d in enumerate(drops):
        body = spec.worldbody.add_body(name=f"{PREFIX}{k}_{d.kind}", mocap=True, pos=[PARK - 2 * k, PARK, 0.0])
        if d.kind == "pallet":
            body.add_geom(name=f"{PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[PALLET_HALF * c, PALLET_HALF * c, PALLET_HEIGHT / 2], pos=[0, 0, PALLET_HEIGHT / 2],
                          rgba=[0.72, 0.52, 0.3, 1.0], contype=0, conaffinity=consts.BODY_BIT,
                          group=consts.GROUP_SCENE)  # fmt: skip
        else:
            body.add_geom(name=f"{PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[PERSON_RADIUS * c, PERSON_HEIGHT / 2, 0], pos=[0, 0, PERSON_HEIGHT / 2],
                          rgba=[0.95, 0.75, 0.1, 1.0], contype=0, conaffinity=consts.BODY_BIT,
                          group=consts.GROUP_SCENE)  # fmt: skip
    return spec


class ObstacleDropper:
    """Moves each parked obstacle into its cell at its time (once no robot's footprint reaches into it)."""

    def __init__(self, model: mujoco.MjModel, drops, scenario, circumradius: float):
        self.drops = tuple(drops)
        self.sc = scenario
        self._R = float(circumradius)
        self._mocap = np.array(
            [model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{PREFIX}{k}_{d.kind}")]
             for k, d in enumerate(self.drops)], dtype=np.int64)  # fmt: skip
        c = scenario.cell_size
        self.xy = cell_to_world(np.array([d.cell for d in self.drops]).reshape(-1, 2), scenario.shape, c)  # [K, 2]
        self.extent = np.array([PALLET_HALF * c * math.sqrt(2) if d.kind == "pallet" else PERSON_RADIUS * c
                                for d in self.drops])  # fmt: skip
        self.reset()

    def reset(self) -> None:
        self.placed = np.full(len(self.drops), np.nan)  # time each one appeared (nan: not yet)
        self.events: list[dict] = []

    def update(self, data: mujoco.MjData, t: float, robot_xy: np.ndarray) -> bool:
        """Place the obstacles that are due; True when one was placed (the caller re-runs kinematics)."""
        moved = False
        for k, d in enumerate(self.drops):
            if not np.isnan(self.placed[k]) or t + 1e-9 < d.time:
                continue
            gap = np.hypot(*(robot_xy - self.xy[k]).T) - self._R - self.extent[k]
            if np.any(gap < 0.0):
                continue  # a robot stands there: drop it once the cell is clear
            data.mocap_pos[self._mocap[k]] = [self.xy[k, 0], self.xy[k, 1], 0.0]
            self.placed[k] = t
            self.events.append({"time": round(float(t), 4), "robot": -1, "kind": "obstacle_dropped",
                                "cause": d.kind, "cell": list(d.cell), "planned_time": d.time})  # fmt: skip
            moved = True
        return moved

    def clearance(self, pose: np.ndarray, half_length: float, half_width: float) -> tuple[float, int]:
        """Smallest footprint-to-obstacle distance (m) over the placed obstacles, and the robot (-1: none)."""
        best, who = np.inf, -1
        if not np.any(np.isfinite(self.placed)):
            return best, who
        c = self.sc.cell_size
        for k, d in enumerate(self.drops):
            if np.isnan(self.placed[k]):
                continue
            rel = self.xy[k][None] - pose[:, :2]  # [N, 2] obstacle centre from each robot
            cth, sth = np.cos(pose[:, 2]), np.sin(pose[:, 2])
            lx = np.abs(cth * rel[:, 0] + sth * rel[:, 1])
            ly = np.abs(-sth * rel[:, 0] + cth * rel[:, 1])
            if d.kind == "person":
                gap = np.hypot(np.maximum(lx - half_length, 0), np.maximum(ly - half_width, 0)) - PERSON_RADIUS * c
            else:
                gap = _box_gap(pose, self.xy[k], PALLET_HALF * c, half_length, half_width)
            i = int(np.argmin(gap))
            if gap[i] < best:
                best, who = float(gap[i]), i
        return best, who


def _box_gap(pose: np.ndarray, centre: np.ndarray, half: float, hl: float, hw: float) -> np.ndarray:
    """Distance float[N] between each robot's footprint and an axis-aligned square (centre, half side)."""
    N = len(pose)
    sq = np.array([[centre[0] + sx * half, centre[1] + sy * half] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    ca = corners(pose, hl, hw)  # [N, 4, 2]
    return rectangle_distance(ca, np.repeat(sq[None], N, axis=0))


def robot_cells(pose: np.ndarray, scenario) -> np.ndarray:
    """Cells int[N, 2] the robots stand on (for picking drops ahead of them in tests and demos)."""
    return world_to_cell(pose[:, :2], scenario.shape, scenario.cell_size)[0]


__all__ = ["Drop", "KINDS", "ObstacleDropper", "ObstacleSpec", "add_obstacles", "robot_cells"]
