"""Safety margins of the audit: one config of thresholds (with defaults), checked against a run's measurements.

Verdicts: ``COLLISION`` (a MuJoCo contact robot-robot or robot-obstacle, or overlapping footprints),
``MARGIN`` (no contact, but a threshold below is broken, or a discrete check failed: cells different
from the grid reference, a rules conflict, a run stopped early), ``CLEAN`` (none of these).

- ``min_clearance`` 0.030 m: robot-robot footprint gap at every physics step, no lower than the ADG
  executor's own entry gate (``AdgSettings.safety_distance``, 30 mm: a follower enters a cell only when the
  leader is that clear; a run that comes closer than its executor's gate is not CLEAN);
- ``min_obstacle_clearance`` 0.010 m: the same to obstacle cells and the border wall;
- ``max_tracking_error`` 0.050 m: distance to the reference, = the cell tolerance of the localisation;
- ``max_unsettled_fraction`` 0.20: share of steps (lockstep, policies) or moves (adg plans) that ended
  at the settle timeout instead of settled;
- ``max_tilt`` 0.087 rad (5 deg): body tilt, a robot lifting a wheel (collision, too hard a stop);
- ``max_wheel_slip`` 0.10 m/s: wheel rim speed minus ground speed at the contact (traction lost).

``Thresholds.load(path)`` reads a JSON object with any of these keys (unknown keys are an InputError).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..json_config import check_keys, read_json

VERDICTS = ("CLEAN", "MARGIN", "COLLISION")


@dataclass(frozen=True)
class Thresholds:
    min_clearance: float = 0.030  # = AdgSettings.safety_distance (a test keeps it no lower)
    min_obstacle_clearance: float = 0.010
    max_tracking_error: float = 0.050
    max_unsettled_fraction: float = 0.20
    max_tilt: float = math.radians(5.0)
    max_wheel_slip: float = 0.10

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise InputError(f"threshold {f.name} must be a number >= 0, got {v!r}")
        if self.max_unsettled_fraction > 1:
            raise InputError(f"threshold max_unsettled_fraction must be in [0, 1], got {self.max_unsettled_fraction}")

    @classmethod
    def from_dict(cls, d: dict, source: str = "") -> Thresholds:
        where = f"{source}: " if source else ""
        if not isinstance(d, dict):
            raise InputError(f"{where}thresholds must be a JSON object")
        names = {f.name for f in dataclasses.fields(cls)}
        check_keys(d, names, source, "threshold")
        try:
            return cls(**d)
        except InputError as exc:
            raise InputError(f"{where}{exc}") from None

    @classmethod
    def load(cls, path: str | Path | None) -> Thresholds:
        if path is None:
            return cls()
        p = Path(path)
        return cls.from_dict(read_json(p, "thresholds file"), str(p))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: (threshold, measured key, unit, kind of comparison, display scale, display unit)
CHECKS = (
    ("min_clearance", "min_clearance", "m", "min", 1000.0, "mm"),
    ("min_obstacle_clearance", "min_obstacle_clearance", "m", "min", 1000.0, "mm"),
    ("max_tracking_error", "max_tracking_error", "m", "max", 1000.0, "mm"),
    ("max_unsettled_fraction", "unsettled_fraction", "", "max", 100.0, "%"),
    ("max_tilt", "max_tilt", "rad", "max", 180.0 / math.pi, "deg"),
    ("max_wheel_slip", "max_wheel_slip", "m/s", "max", 1000.0, "mm/s"),
)


def check(thresholds: Thresholds, measured: dict) -> list[dict]:
    """One record per threshold: {name, limit, measured, ok, unit}; a measurement of None (n/a) passes."""
    out = []
    for name, key, unit, kind, _, _ in CHECKS:
        limit = getattr(thresholds, name)
        v = measured.get(key)
        ok = v is None or (v >= limit if kind == "min" else v <= limit)
        out.append({"name": name, "limit": limit, "measured": v, "ok": bool(ok), "unit": unit})
    return out


def describe(records: list[dict]) -> list[str]:
    """'min_clearance 42.4 mm >= 10.0 mm ok' lines: every threshold beside the measured value."""
    lines = []
    for rec, (name, _, _, kind, scale, shown) in zip(records, CHECKS):
        v = rec["measured"]
        op = ">=" if kind == "min" else "<="
        value = "n/a" if v is None else f"{v * scale:.1f}"
        lines.append(f"{name} {value} {op} {rec['limit'] * scale:.1f} {shown} {'ok' if rec['ok'] else 'BROKEN'}")
    return lines


def limits_text(thresholds: Thresholds) -> str:
    """'min_clearance 10.0 mm, ..., max_tilt 5.0 deg': every limit in the units the tables show."""
    return ", ".join(
        f"{name} {getattr(thresholds, name) * scale:.1f} {shown}" for name, _, _, _, scale, shown in CHECKS
    )
