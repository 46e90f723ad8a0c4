"""The abstract grid backend: observations, the batched env and the gymnasium env."""

from ..observation import BORDERS, BatchObserver, Observation, heuristic_bits, observe
from .env import BatchGridEnv, default_max_steps

__all__ = ["BatchGridEnv", "BatchObserver", "BORDERS", "Observation", "default_max_steps", "heuristic_bits", "observe"]

from . import gym_env as _gym_env  # noqa: E402,F401  (registers tirl_phys/Grid-v0)
