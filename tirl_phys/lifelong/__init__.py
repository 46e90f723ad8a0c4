"""Lifelong operation: task streams, the lifelong grid env, lifelong solvers, physical lifelong runs.

See docs/lifelong.md.  Layer 3 (beside ``evaluate``): it uses the experts, the policy, the shield, the grid
rules and the physics.
"""

from .env import BatchLifelongEnv, LifelongObserver
from .generators import GENERATORS, load_problem, parse_spec
from .lorr import read_lorr
from .run import LifelongRun, run_lifelong
from .solvers import LacamSolver, PibtSolver, PolicySolver, make_solver
from .tasks import DelayConfig, Dispatcher, LifelongProblem, Task, TaskStream

__all__ = [
    "GENERATORS",
    "BatchLifelongEnv",
    "DelayConfig",
    "Dispatcher",
    "LacamSolver",
    "LifelongObserver",
    "LifelongProblem",
    "LifelongRun",
    "PibtSolver",
    "PolicySolver",
    "Task",
    "TaskStream",
    "load_problem",
    "make_solver",
    "parse_spec",
    "read_lorr",
    "run_lifelong",
]
