"""Curriculum over map side and team size, advanced on measured validation success.

The learner starts on the first stage's scenarios; after each validation the
stage advances when the sampled-action success on that stage's fixed
validation set reaches ``advance_success``, or when the stage has used its
``max_updates`` (so a CPU-budget run still reaches the crowds; the log marks
such a move as forced).  The last stage is never left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..generate import random_scenario
from ..scenario import Scenario
from .config import StageConfig, TrainConfig


@dataclass
class Curriculum:
    stages: tuple[StageConfig, ...]
    stage: int = 0
    stage_start: int = 0  # update count at which the current stage began

    @classmethod
    def from_config(cls, config: TrainConfig) -> Curriculum:
        return cls(config.stages)

    @property
    def current(self) -> StageConfig:
        return self.stages[self.stage]

    @property
    def last(self) -> bool:
        return self.stage == len(self.stages) - 1

    def update(self, updates: int, val_success: float) -> str | None:
        """After a validation at ``updates``: returns "success"/"forced" when the stage advanced, else None."""
        if self.last:
            return None
        st = self.current
        reason = None
        if val_success >= st.advance_success:
            reason = "success"
        elif st.max_updates and updates - self.stage_start >= st.max_updates:
            reason = "forced"
        if reason:
            self.stage += 1
            self.stage_start = updates
        return reason

    def state_dict(self) -> dict:
        return {"stage": self.stage, "stage_start": self.stage_start}

    def load_state_dict(self, state: dict) -> None:
        self.stage, self.stage_start = int(state["stage"]), int(state["stage_start"])


def stage_batch(
    stage: StageConfig, rng: np.random.Generator, count: int, density: tuple[float, float], tries: int = 20
) -> list[Scenario]:
    """``count`` training scenarios of one stage sharing one side and team size (the batched env needs that)."""
    for _ in range(tries):
        side = int(rng.integers(stage.sides[0], stage.sides[1] + 1))
        n = int(rng.integers(stage.agents[0], stage.agents[1] + 1))
        out = []
        for _k in range(count * 3):
            try:
                out.append(random_scenario(rng, side, n, float(rng.uniform(*density)), name=f"train-{side}-{n}"))
            except Exception:  # too crowded for this random map: draw another
                continue
            if len(out) == count:
                return out
    raise RuntimeError(f"could not draw {count} scenarios for stage {stage}")
