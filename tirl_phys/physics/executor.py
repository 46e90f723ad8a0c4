"""Old import path of the executors (0.2 and before): they live in :mod:`tirl_phys.physics.executors`.

``Executor`` here is the ``lockstep`` executor, as it always was; ``make_executor`` / ``EXECUTORS`` read the
one registry (:mod:`tirl_phys.physics.executors.registry`).
"""

from ..rules import default_max_steps
from . import consts
from .executors.base import MONITOR_ARRAYS, ExecutorConfig
from .executors.lockstep import LockstepExecutor as Executor
from .executors.registry import DEFAULT_EXECUTOR, EXECUTORS, make_executor

__all__ = [
    "ExecutorConfig",
    "Executor",
    "EXECUTORS",
    "DEFAULT_EXECUTOR",
    "MONITOR_ARRAYS",
    "make_executor",
    "default_max_steps",
    "consts",
]
