"""What every decision-maker that drives robots from local observations provides.

Learned policies (``tirl_phys.policy.load``) and hand-written baselines both
satisfy :class:`PolicyLike`; the evaluator, the physics executor and the
trainer's validation only rely on this.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..observation import Observation


@runtime_checkable
class PolicyLike(Protocol):
    #: border padding the policy was trained with ("wall" or "free"); callers build observations with it
    border: str

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        """obs in flat form [B, ...] -> actions int[B] in the rules' numbering.

        Stochastic policies draw from ``rng`` (each robot samples locally: still decentralized);
        with the same rng state the result is the same.
        """
        ...
