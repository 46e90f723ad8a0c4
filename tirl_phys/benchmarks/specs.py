"""Generated-scenario specs: ``random:SIZE:AGENTS:DENSITY:SEED``, ``maze:SIZE:AGENTS:SEED``, ``warehouse:...``.

One parser for every command: ``eval`` and ``validate`` take a spec as a suite (SIZE and AGENTS may be
comma lists; :mod:`tirl_phys.evaluate.suites`), and ``check``, ``plan`` and ``simulate`` take it where a
scenario file goes, as one case (:func:`resolve_scenario`):

    random:40:16:0.3:7#5     case 5 of that suite (default case 0), the very scenario eval runs as case 5
    maze:31:16:0#2           case 2 of the held-out maze family

A case depends only on its seed and index (independent child streams), never on how many cases the
suite has, so ``#K`` here and case K of an ``eval`` report are the same scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError, ScenarioError
from ..generate import random_suite
from ..scenario import Scenario
from .families import family_suite, warehouse_min_side

FAMILIES = ("random", "maze", "warehouse")
SYNTAX = {
    "random": "random:SIZE:AGENTS:DENSITY:SEED",
    "maze": "maze:SIZE:AGENTS:SEED",
    "warehouse": "warehouse:SIZE:AGENTS:SEED",
}

#: the help text of a command's SCENARIO argument (check, plan, simulate)
SCENARIO_HELP = (
    "scenario file (.json, .scen, benchmark .npz#K) or one generated case: random:SIZE:AGENTS:DENSITY:SEED#K, "
    "maze:SIZE:AGENTS:SEED#K, warehouse:SIZE:AGENTS:SEED#K (case K, default 0: case K of eval's suite)"
)


def int_list(text: str, what: str) -> tuple[int, ...]:
    """'4,8,16' -> (4, 8, 16); InputError naming ``what`` unless positive integers."""
    try:
        vals = tuple(int(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise InputError(f"{what} must be comma-separated integers, got {text!r}") from None
    if not vals or any(v <= 0 for v in vals):
        raise InputError(f"{what} must be positive integers, got {text!r}")
    return vals


@dataclass(frozen=True)
class GeneratedSpec:
    """A parsed spec: the family, its map sides and team sizes, density (random only) and seed."""

    family: str
    sizes: tuple[int, ...]
    agents: tuple[int, ...]
    seed: int
    density: float | None = None  # random only

    def cases(self, size: int, agents: int, count: int) -> list[Scenario]:
        """The first ``count`` cases of one setting (case k is the same for every count > k)."""
        if self.family == "random":
            return random_suite(self.seed, size, agents, self.density, count)
        return family_suite(self.family, self.seed, size, agents, count)


def is_generated(text: str) -> bool:
    """Whether ``text`` is a generated-scenario spec (not a file name)."""
    head, sep, _ = str(text).partition(":")
    return bool(sep) and head in FAMILIES


def parse_generated(spec: str) -> GeneratedSpec:
    """Parse a spec (without ``#K``); bad input is one InputError naming the part."""
    parts = str(spec).split(":")
    family = parts[0]
    if family not in FAMILIES:
        raise InputError(f"unknown scenario family {family!r} (expected one of: {', '.join(SYNTAX.values())})")
    if family == "random":
        if len(parts) != 5:
            raise InputError(f"random suite must be {SYNTAX['random']}, got {spec!r}")
        _, size_s, agents_s, density_s, seed_s = parts
        sizes = int_list(size_s, "random suite SIZE")
        teams = int_list(agents_s, "random suite AGENTS")
        try:
            density, seed = float(density_s), int(seed_s)
        except ValueError:
            raise InputError(f"random suite DENSITY must be a number and SEED an integer, got {spec!r}") from None
        if not 0.0 <= density < 1.0:
            raise InputError(f"random suite DENSITY must lie in [0, 1), got {density}")
        return GeneratedSpec("random", sizes, teams, seed, density)
    if len(parts) != 4:
        raise InputError(f"{family} suite must be {SYNTAX[family]}, got {spec!r}")
    _, size_s, agents_s, seed_s = parts
    sizes = int_list(size_s, f"{family} suite SIZE")
    teams = int_list(agents_s, f"{family} suite AGENTS")
    try:
        seed = int(seed_s)
    except ValueError:
        raise InputError(f"{family} suite SEED must be an integer, got {spec!r}") from None
    for s in sizes:
        if family == "maze" and (s < 5 or s % 2 == 0):
            raise InputError(f"maze suite SIZE must be odd and >= 5 (cells on the odd coordinates), got {s}")
        if family == "warehouse" and s < warehouse_min_side():
            raise InputError(f"warehouse suite SIZE must be >= {warehouse_min_side()}, got {s}")
    return GeneratedSpec(family, sizes, teams, seed)


def resolve_scenario(text: str, *, agents: int | None = None) -> Scenario:
    """A scenario file (:meth:`Scenario.load`) or one case of a generated spec (``SPEC[#K]``, default case 0).

    ``agents``: keep the first N agents, as for a file.
    """
    if not is_generated(text):
        return Scenario.load(text, agents=agents)
    spec_text, _, k_text = str(text).partition("#")
    try:
        case = int(k_text) if k_text else 0
    except ValueError:
        raise InputError(f"{text}: case index {k_text!r} is not an integer") from None
    if case < 0:
        raise InputError(f"{text}: case index must be >= 0, got {case}")
    spec = parse_generated(spec_text)
    if len(spec.sizes) != 1 or len(spec.agents) != 1:
        raise InputError(f"{text}: one scenario needs one SIZE and one AGENTS (comma lists are for eval's --suite)")
    try:
        sc = spec.cases(spec.sizes[0], spec.agents[0], case + 1)[case]
    except ScenarioError as exc:  # more agents than the map holds
        raise InputError(f"{text}: {exc}") from None
    if agents is not None:
        if isinstance(agents, bool) or not isinstance(agents, int) or agents < 1:
            raise InputError(f"{text}: --agents must be a whole number >= 1, got {agents!r}")
        if agents > sc.num_agents:
            raise InputError(f"{text}: --agents {agents} asks for more agents than the spec places ({sc.num_agents})")
        sc = Scenario(sc.obstacles, sc.starts[:agents], sc.goals[:agents], sc.cell_size, sc.name)
    return sc
