"""AgvParams: the robot's geometry and drive limits, read from its MJCF (the one source of truth).

The executor needs the wheel radius and track (to map (v, omega) to wheel speeds), the footprint
(clearance, fit-in-cell check) and the actuator limits; all are read from the compiled asset so a
different robot is a different XML file, never a second set of numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import consts


@lru_cache(maxsize=8)
def _read(xml: str) -> dict:
    import mujoco  # lazy: heavy; AgvParams is built by commands that check a footprint before any physics

    p = Path(xml)
    if not p.is_file():
        raise InputError(f"{p}: AGV model not found")
    try:
        model = mujoco.MjModel.from_xml_path(str(p))
    except ValueError as exc:
        raise InputError(f"{p}: MuJoCo cannot compile the AGV model ({str(exc).splitlines()[0]})") from None

    def need(kind, name):
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise InputError(f"{p}: the AGV model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
        return i

    base = need(mujoco.mjtObj.mjOBJ_BODY, consts.BASE_BODY)
    box = need(mujoco.mjtObj.mjOBJ_GEOM, consts.BODY_GEOM)
    if model.geom_type[box] != mujoco.mjtGeom.mjGEOM_BOX:
        raise InputError(f"{p}: geom {consts.BODY_GEOM!r} must be a box (the robot's footprint)")
    wheels = [need(mujoco.mjtObj.mjOBJ_JOINT, n) for n in consts.WHEEL_JOINTS]
    acts = [need(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in consts.WHEEL_ACTUATORS]
    wgeoms = [need(mujoco.mjtObj.mjOBJ_GEOM, n) for n in consts.WHEEL_GEOMS]
    wheel_bodies = [model.jnt_bodyid[j] for j in wheels]
    ys = [float(model.body_pos[b][1]) for b in wheel_bodies]
    if not (ys[0] > 0 > ys[1]):
        raise InputError(f"{p}: the left wheel must sit at +y and the right wheel at -y")
    radius = float(model.geom_size[wgeoms[0]][0])
    return {
        "half_length": float(model.geom_size[box][0]),
        "half_width": float(model.geom_size[box][1]),
        "height": float(model.geom_pos[box][2] + model.geom_size[box][2]),
        "wheel_radius": radius,
        "track": ys[0] - ys[1],
        "mass": float(model.body_subtreemass[base]),
        "max_wheel_speed": float(min(abs(model.actuator_ctrlrange[a]).min() for a in acts)),
        "max_wheel_torque": float(min(abs(model.actuator_forcerange[a]).min() for a in acts)),
    }


@dataclass(frozen=True)
class AgvParams:
    """A differential-drive AGV: ``xml`` is its MJCF; the other fields are read from it (metres, kg, rad/s, N m).

    half_length (along x, forward) and half_width: the footprint box that contains the whole robot;
    height: top of that box; wheel_radius; track: distance between the wheel contact points;
    mass: robot total; max_wheel_speed: actuator ctrlrange; max_wheel_torque: actuator forcerange.
    """

    xml: str = str(consts.AGV_XML)
    half_length: float = field(init=False)
    half_width: float = field(init=False)
    height: float = field(init=False)
    wheel_radius: float = field(init=False)
    track: float = field(init=False)
    mass: float = field(init=False)
    max_wheel_speed: float = field(init=False)
    max_wheel_torque: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "xml", str(Path(self.xml).resolve()))
        for k, v in _read(self.xml).items():
            object.__setattr__(self, k, v)

    @property
    def circumradius(self) -> float:
        """Radius of the circle an in-place turn sweeps (m)."""
        return float(np.hypot(self.half_length, self.half_width))

    def max_speed(self) -> float:
        """Top straight-line speed the wheel actuators allow (m/s)."""
        return self.max_wheel_speed * self.wheel_radius

    def check_fits(self, cell_size: float, margin: float = 0.02) -> None:
        """InputError unless the footprint is safe on cells of ``cell_size`` with ``margin`` (m) to spare.

        Two conditions (see README "Footprint"): an in-place turn stays inside the cell
        (circumradius + margin <= c/2) and a follower entering a cell its leader leaves at a right
        angle keeps clear (half_length + half_width + margin <= c/2, lockstep profiles).
        """
        c = float(cell_size)
        if self.circumradius + margin > c / 2 or self.half_length + self.half_width + margin > c / 2:
            raise InputError(
                f"cell_size {c:g} m is too small for the AGV {Path(self.xml).name} "
                f"({2 * self.half_length:.3f} x {2 * self.half_width:.3f} m): it needs at least "
                f"{2 * (max(self.circumradius, self.half_length + self.half_width) + margin):.3f} m"
            )
