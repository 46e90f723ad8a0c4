"""Imitative reinforcement learning (TIRL): expert demos, replay, curriculum, trainer, configs.

    from tirl_phys.train import load_config, Trainer
    Trainer(load_config("session"), "runs/tirl").run()

Heavy imports (torch) happen inside the trainer, so ``tirl_phys.train.dataset`` and the
``demos`` command work without touching torch.
"""

from __future__ import annotations

from .config import StageConfig, TrainConfig, available_configs, load_config
from .dataset import Demo, ExpertSamples, build_samples, generate_demos, load_demos
from .replay import ReplayBuffer


def __getattr__(name: str):
    if name == "Trainer":
        from .trainer import Trainer  # lazy: the trainer loads torch; `import tirl_phys.train` stays torch-free

        return Trainer
    raise AttributeError(name)


__all__ = [
    "Demo",
    "ExpertSamples",
    "ReplayBuffer",
    "StageConfig",
    "TrainConfig",
    "Trainer",
    "available_configs",
    "build_samples",
    "generate_demos",
    "load_config",
    "load_demos",
]
