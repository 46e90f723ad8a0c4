"""Gymnasium registration of the grid env: ``import tirl_phys`` makes ``gym.make("tirl_phys/Grid-v0")`` work.

Only the id and the entry point string are registered here; ``gym.make`` imports
:mod:`tirl_phys.grid.gym_env` when an env is created, so ``import tirl_phys`` stays light.
``gym.register_envs(tirl_phys)`` (Gymnasium 1.x's way to mark the import as used) works too.
"""

from __future__ import annotations

import gymnasium as gym  # imported with tirl_phys anyway: the package registers its envs on import

ENV_ID = "tirl_phys/Grid-v0"
ENTRY_POINT = "tirl_phys.grid.gym_env:GridEnv"
LIFELONG_ENV_ID = "tirl_phys/Lifelong-v0"
LIFELONG_ENTRY_POINT = "tirl_phys.lifelong.gym_env:LifelongEnv"


def register_envs() -> None:
    """Register ``tirl_phys/Grid-v0`` and ``tirl_phys/Lifelong-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT)
    if LIFELONG_ENV_ID not in gym.registry:
        gym.register(id=LIFELONG_ENV_ID, entry_point=LIFELONG_ENTRY_POINT)
