"""The stream's map-family mix: which map families, sides, team sizes and densities fresh instances come from.

Its own module (below the config and the stream) so that :mod:`tirl_phys.train.config` can check a config's
``stream_families`` without importing the stream, which imports the demos module, which imports the config.
"""

from __future__ import annotations

from dataclasses import dataclass

FAMILY_NAMES = ("random", "maze", "warehouse")
#: the default mix: DHC-style random maps at the benchmark's sides and crowds, small dense maps (many
#: interactions per CPU second), and the maze and warehouse families at their held-out sizes' neighbourhood
DEFAULT_MIX = (
    {"family": "random", "weight": 0.35, "sides": [40, 40], "agents": [16, 64], "density": [0.3, 0.3]},
    {"family": "random", "weight": 0.15, "sides": [80, 80], "agents": [16, 64], "density": [0.3, 0.3]},
    {"family": "random", "weight": 0.3, "sides": [16, 24], "agents": [16, 32], "density": [0.2, 0.35]},
    {"family": "maze", "weight": 0.1, "sides": [21, 33], "agents": [8, 24]},
    {"family": "warehouse", "weight": 0.1, "sides": [24, 40], "agents": [8, 32]},
)


@dataclass(frozen=True)
class FamilySpec:
    """One family of the stream's mix: map family, weight, side range, team-size range, obstacle density range."""

    family: str
    weight: float
    sides: tuple[int, int]
    agents: tuple[int, int]
    density: tuple[float, float] = (0.3, 0.3)


def parse_mix(mix) -> tuple[FamilySpec, ...]:
    """The config's ``stream_families`` (list of dicts) -> FamilySpecs; ValueError on a bad entry."""
    out = []
    for k, m in enumerate(mix):
        m = dict(m)
        fam = m.get("family")
        if fam not in FAMILY_NAMES:
            raise ValueError(f"stream_families[{k}]: family must be one of {', '.join(FAMILY_NAMES)}, got {fam!r}")
        unknown = sorted(set(m) - {"family", "weight", "sides", "agents", "density"})
        if unknown:
            raise ValueError(f"stream_families[{k}]: unknown key(s) {', '.join(unknown)}")
        try:
            spec = FamilySpec(
                fam,
                float(m.get("weight", 1.0)),
                tuple(int(v) for v in m["sides"]),
                tuple(int(v) for v in m["agents"]),
                tuple(float(v) for v in m.get("density", (0.3, 0.3))),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"stream_families[{k}]: needs sides [lo, hi] and agents [lo, hi] ({exc})") from None
        if spec.weight <= 0 or not (1 <= spec.sides[0] <= spec.sides[1]) or not (1 <= spec.agents[0] <= spec.agents[1]):
            raise ValueError(f"stream_families[{k}]: weight > 0 and ranges [lo, hi] with 1 <= lo <= hi")
        out.append(spec)
    if not out:
        raise ValueError("stream_families must list at least one family")
    return tuple(out)
