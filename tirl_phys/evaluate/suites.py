"""Benchmark suites: named collections of settings (map shape x team size), each a list of cases.

Spec strings (the ``--suite`` argument of ``tirl-phys eval``):
- ``dhc``: the DHC test set shipped with the package (:func:`tirl_phys.benchmarks.load_dhc`),
  40x40 and 80x80, 4-64 agents, 200 cases per setting;
- ``movingai DIR``: every MovingAI ``.scen`` under DIR (with its ``.map``): by default each file with all
  the agents it holds; with ``agents``, the first N agents of each file for each requested team size
  (a file holding fewer than N is skipped for that size); files with the same map shape and team size
  form one setting;
- ``random:SIZE:AGENTS:DENSITY:SEED``: :func:`tirl_phys.generate.random_suite` (SIZE and AGENTS
  may be comma lists; 200 cases unless ``cases`` is given);
- ``maze:SIZE:AGENTS:SEED`` and ``warehouse:SIZE:AGENTS:SEED``: the held-out map families of
  :mod:`tirl_phys.benchmarks.families` (braided one-cell-corridor mazes, SIZE odd; shelf rows with
  aisles inside a free border), never used in training (SIZE and AGENTS may be comma lists; 100 cases
  unless ``cases`` is given).

``sizes``, ``agents`` and ``cases`` filter every suite alike: keep the settings whose map side is
in ``sizes`` and whose team size is in ``agents``, and the first ``cases`` cases of each.
A case keeps its index in the full setting, which seeds its random stream (see streams.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..benchmarks import AGENTS as DHC_AGENTS
from ..benchmarks import SIZES as DHC_SIZES
from ..benchmarks import load_dhc
from ..benchmarks.specs import int_list, parse_generated
from ..errors import InputError, ScenarioError
from ..rules import default_max_steps
from ..scenario import Scenario

DEFAULT_AGENTS = DHC_AGENTS
RANDOM_CASES = 200  # DHC's count per setting
FAMILY_CASES = 100  # maze: and warehouse: suites


def map_label(shape: tuple[int, int]) -> int | str:
    """How a setting's map is named in reports: the side of a square map, else 'HxW'."""
    H, W = shape
    return int(H) if H == W else f"{H}x{W}"


@dataclass(frozen=True, eq=False)
class Setting:
    """One row of the benchmark table: cases sharing a map shape and a team size."""

    shape: tuple[int, int]
    agents: int
    scenarios: tuple[Scenario, ...]
    cases: tuple[int, ...]  # index of each scenario in the full setting

    @property
    def map_size(self) -> int | str:
        return map_label(self.shape)

    @property
    def key(self) -> tuple[int | str, int]:
        return (self.map_size, self.agents)

    def step_limit(self, max_steps: int | None = None) -> int:
        """TIRL's limits (256 up to 40x40, 386 beyond) unless the caller fixes one."""
        return default_max_steps(self.shape) if max_steps is None else int(max_steps)

    def subset(self, cases: Sequence[int]) -> Setting:
        """The same setting restricted to the given case indices (in this setting's order)."""
        want = set(int(c) for c in cases)
        keep = [(s, c) for s, c in zip(self.scenarios, self.cases) if c in want]
        return Setting(self.shape, self.agents, tuple(s for s, _ in keep), tuple(c for _, c in keep))


@dataclass(frozen=True, eq=False)
class Suite:
    name: str
    settings: tuple[Setting, ...]

    @property
    def num_cases(self) -> int:
        return sum(len(s.cases) for s in self.settings)


def parse_ints(text: str | None, what: str) -> tuple[int, ...] | None:
    """'4,8,16' -> (4, 8, 16); None stays None."""
    return None if text is None else int_list(text, what)


def _finish(name: str, settings: list[Setting], cases: int | None) -> Suite:
    if cases is not None:
        if cases <= 0:
            raise InputError(f"--cases must be positive, got {cases}")
        settings = [Setting(s.shape, s.agents, s.scenarios[:cases], s.cases[:cases]) for s in settings]
    settings = [s for s in settings if s.cases]
    if not settings:
        raise InputError(f"suite {name}: no setting left after the --sizes/--agents filters")
    settings.sort(key=lambda s: (s.shape, s.agents))
    return Suite(name, tuple(settings))


def dhc_suite(sizes=None, agents=None, cases: int | None = None) -> Suite:
    sizes = tuple(sizes) if sizes else DHC_SIZES
    agents = tuple(agents) if agents else DHC_AGENTS
    bad = [s for s in sizes if s not in DHC_SIZES] + [a for a in agents if a not in DHC_AGENTS]
    if bad:
        raise InputError(f"the DHC suite has map sizes {DHC_SIZES} and team sizes {DHC_AGENTS}; got {bad[0]}")
    if cases is not None and cases > 200:
        raise InputError(f"the DHC suite has 200 cases per setting; --cases {cases} asks for more")
    settings = []
    for size in sizes:
        for n in agents:
            scs = load_dhc(size, n)
            settings.append(Setting((size, size), n, tuple(scs), tuple(range(len(scs)))))
    return _finish("dhc", settings, cases)


def movingai_suite(directory: str | Path, sizes=None, agents=None, cases: int | None = None) -> Suite:
    root = Path(directory)
    if not root.is_dir():
        raise InputError(f"{root}: not a directory (the movingai suite needs a folder of .map/.scen files)")
    files = sorted(root.rglob("*.scen"))
    if not files:
        raise InputError(f"{root}: no MovingAI .scen files found")
    groups: dict[tuple[tuple[int, int], int], list[Scenario]] = {}
    largest = 0
    for path in files:
        full = Scenario.load(path)  # a ScenarioError names the file and the reason
        largest = max(largest, full.num_agents)
        for n in agents or (full.num_agents,):
            if n <= full.num_agents:
                groups.setdefault((full.shape, n), []).append(Scenario.load(path, agents=n))
    if agents and not groups:
        raise InputError(
            f"{root}: no .scen file holds {min(agents)} agents (the largest holds {largest}); "
            f"pass --agents with team sizes up to {largest}, or leave it out to use what each file holds"
        )
    settings = [
        Setting(shape, n, tuple(scs), tuple(range(len(scs))))
        for (shape, n), scs in groups.items()
        if not sizes or max(shape) in sizes
    ]
    return _finish(f"movingai:{root}", settings, cases)


def random_suite_spec(spec: str, sizes=None, agents=None, cases: int | None = None) -> Suite:
    return _generated_suite(spec, sizes, agents, RANDOM_CASES if cases is None else cases)


def family_suite_spec(spec: str, sizes=None, agents=None, cases: int | None = None) -> Suite:
    """``maze:SIZE:AGENTS:SEED`` or ``warehouse:SIZE:AGENTS:SEED``."""
    return _generated_suite(spec, sizes, agents, FAMILY_CASES if cases is None else cases)


def _generated_suite(spec: str, sizes, agents, count: int) -> Suite:
    """The settings of a generated spec (:mod:`tirl_phys.benchmarks.specs`), ``count`` cases each."""
    g = parse_generated(spec)
    if count <= 0:
        raise InputError(f"--cases must be positive, got {count}")
    settings = []
    for s in (s for s in g.sizes if not sizes or s in sizes):
        for n in (n for n in g.agents if not agents or n in agents):
            try:
                scs = g.cases(s, n, count)
            except ScenarioError as exc:  # more agents than the map holds
                raise InputError(f"{spec}: {g.family} {s}x{s} with {n} agents: {exc}") from None
            settings.append(Setting((s, s), n, tuple(scs), tuple(range(len(scs)))))
    return _finish(spec, settings, None)


def load_suite(spec: Sequence[str] | str, sizes=None, agents=None, cases: int | None = None) -> Suite:
    """Parse a suite spec (see the module docstring) into its settings."""
    words = [spec] if isinstance(spec, str) else list(spec)
    if not words:
        raise InputError("no suite given")
    head = words[0]
    if head == "dhc" and len(words) == 1:
        return dhc_suite(sizes, agents, cases)
    if head == "movingai":
        if len(words) != 2:
            raise InputError("the movingai suite needs its folder: --suite movingai DIR")
        return movingai_suite(words[1], sizes, agents, cases)
    if head.startswith("random:") and len(words) == 1:
        return random_suite_spec(head, sizes, agents, cases)
    if head.split(":")[0] in ("maze", "warehouse") and ":" in head and len(words) == 1:
        return family_suite_spec(head, sizes, agents, cases)
    raise InputError(
        f"unknown suite {' '.join(words)!r} (expected dhc, movingai DIR, random:SIZE:AGENTS:DENSITY:SEED, "
        "maze:SIZE:AGENTS:SEED or warehouse:SIZE:AGENTS:SEED)"
    )


def suite_spec_text(spec: Sequence[str] | str) -> str:
    """The suite spec as one string (report field)."""
    words = [spec] if isinstance(spec, str) else list(spec)
    return words[0] if len(words) == 1 else f"{words[0]}:{words[1]}"
