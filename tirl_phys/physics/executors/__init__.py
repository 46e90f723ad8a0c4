"""Executors: what makes simulated AGVs move through a scenario.  One module per executor, one registry.

Layout (a new executor is one module here, one entry in ``registry.REGISTRY`` and its test):

- ``base.py``      :class:`Executor`, the shared step machinery (scene, sensing and the fleet's estimate,
                   tracking control and the actuation delay line, physics step with contact scan and safety
                   monitor, trace record); :class:`GridExecutor`, the policy decision loop and the plan check
                   the grid executors share; :class:`ExecutorConfig`; :func:`grid_reference` (the one grid
                   rollout a policy run is compared with); :func:`check_plan` (a plan judged against the
                   scenario before any robot moves: its recorded identity, then every step).
- ``lockstep.py``  :class:`LockstepExecutor` (``lockstep``): every step's turns and moves in fleet-wide phases.
- ``adg.py``       :class:`AdgExecutor` (``adg``, the default): the plan's Action Dependency Graph, per-robot
                   state machines, dependency-gated moves, merged straight runs; :class:`ActionDependencyGraph`.
- ``orca.py``      :class:`OrcaExecutor` (``orca``): ORCA (RVO2) on the AGVs, BFS waypoints, no grid steps.
- ``registry.py``  ``REGISTRY`` (name -> class + one-line description), ``EXECUTORS``, ``DEFAULT_EXECUTOR``,
                   :func:`make_executor`, :func:`parse_executors`.  ``--solver orca`` is an alias of
                   ``--executor orca`` (``experts.solver.EXECUTOR_ALIASES``; a test keeps the two consistent).

Every executor has ``run(policy=..., plan=..., seed=..., max_steps=..., progress=...) -> PhysicsTrace`` and
``reference(trace, policy=..., plan=..., seed=...)`` (the grid plan the run must equal, None for ORCA).
The old import paths ``tirl_phys.physics.executor``, ``.adg`` and ``.orca_executor`` re-export these names.
"""

from .adg import ActionDependencyGraph, AdgExecutor, AdgSettings, Move
from .base import Executor, ExecutorConfig, GridExecutor, check_plan, grid_reference
from .lockstep import LockstepExecutor
from .orca import OrcaConfig, OrcaExecutor
from .registry import (
    DEFAULT_EXECUTOR,
    EXECUTORS,
    REGISTRY,
    ExecutorInfo,
    executor_info,
    help_text,
    make_executor,
    parse_executors,
)

__all__ = [
    "ActionDependencyGraph",
    "AdgExecutor",
    "AdgSettings",
    "DEFAULT_EXECUTOR",
    "EXECUTORS",
    "Executor",
    "ExecutorConfig",
    "ExecutorInfo",
    "GridExecutor",
    "LockstepExecutor",
    "Move",
    "OrcaConfig",
    "OrcaExecutor",
    "REGISTRY",
    "check_plan",
    "executor_info",
    "grid_reference",
    "help_text",
    "make_executor",
    "parse_executors",
]
