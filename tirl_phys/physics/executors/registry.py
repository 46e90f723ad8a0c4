"""The one list of executors: name -> class and a one-line description (``--executor``, the campaign, the docs).

A new executor is one module in this package (a subclass of :class:`.base.Executor` or
:class:`.base.GridExecutor`) and one :class:`ExecutorInfo` entry below; the CLI choice lists, the help
texts, ``validate``'s comparison list and ``make_executor`` read this table.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ...errors import InputError
from .adg import AdgExecutor, AdgSettings
from .base import Executor
from .lockstep import LockstepExecutor
from .orca import OrcaConfig, OrcaExecutor


@dataclass(frozen=True)
class ExecutorInfo:
    """One executor: ``name`` (what ``--executor`` takes), its class, a one-line description;
    ``follows_plan``: it executes the grid plan or policy it is given (False: it finds its own paths, so a
    run has no grid reference); ``settings``: the keyword its own settings object goes by (None: none), of
    class ``settings_cls``, whose field ``deadlock_field`` is the deadlock detector's time (``--deadlock-time``;
    None: the executor has none, its step limit ends a run)."""

    name: str
    cls: type[Executor]
    description: str
    follows_plan: bool = True
    settings: str | None = None
    settings_cls: type | None = None
    deadlock_field: str | None = None


REGISTRY: dict[str, ExecutorInfo] = {
    e.name: e
    for e in (
        ExecutorInfo(
            "lockstep",
            LockstepExecutor,
            "global lockstep: every decision step's turns and cell moves in phases shared by the whole fleet",
        ),
        ExecutorInfo(
            "adg",
            AdgExecutor,
            "dependency-safe: the plan's Action Dependency Graph run by per-robot state machines, no barrier",
            settings="settings",
            settings_cls=AdgSettings,
            deadlock_field="deadlock_timeout",
        ),
        ExecutorInfo(
            "orca",
            OrcaExecutor,
            "ORCA on the AGVs: BFS paths as waypoints, RVO2 collision-free velocities, no grid steps",
            follows_plan=False,
            settings="orca",
            settings_cls=OrcaConfig,
            deadlock_field="deadlock_time",
        ),
    )
}
EXECUTORS: tuple[str, ...] = tuple(REGISTRY)
#: the default: ADG keeps every plan's cell order and met the fleet targets (docs/physics.md)
DEFAULT_EXECUTOR = "adg"


def executor_info(kind: str, option: str = "") -> ExecutorInfo:
    """The entry of ``kind``; InputError naming the option (when given) and the known executors otherwise."""
    info = REGISTRY.get(kind)
    if info is None:
        where = f"{option}: " if option else ""
        raise InputError(f"{where}unknown executor {kind!r} (known: {', '.join(EXECUTORS)})")
    return info


def make_executor(kind: str, scenario, config=None, agv=None, fleet=None, settings=None,
                  deadlock_time: float | None = None) -> Executor:  # fmt: skip
    """The executor ``--executor`` names, built on ``scenario`` (``settings``: its own settings object;
    ``deadlock_time``: s without progress that end a run, where the executor has a deadlock detector)."""
    info = executor_info(kind)
    if deadlock_time is not None and info.deadlock_field:
        if not (isinstance(deadlock_time, (int, float)) and deadlock_time > 0):
            raise InputError(f"--deadlock-time must be a positive number of seconds, got {deadlock_time!r}")
        base = settings if settings is not None else info.settings_cls()
        settings = dataclasses.replace(base, **{info.deadlock_field: float(deadlock_time)})
    extra = {info.settings: settings} if settings is not None and info.settings else {}
    return info.cls(scenario, config=config, agv=agv, fleet=fleet, **extra)


def parse_executors(text: str, option: str = "--executor") -> list[str]:
    """A comma list of executor names (each known, each at most once); InputError naming ``option``."""
    names = [e.strip() for e in str(text).split(",") if e.strip()]
    for e in names:
        executor_info(e, option)
    if not names or len(set(names)) != len(names):
        raise InputError(f"{option}: give each of {', '.join(EXECUTORS)} at most once, got {text!r}")
    return names


def help_text() -> str:
    """``name: description`` of every executor, for ``--help`` and the docs."""
    return "; ".join(f"{e.name}: {e.description}" for e in REGISTRY.values())
