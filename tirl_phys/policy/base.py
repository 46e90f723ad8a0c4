"""What every decision-maker that drives robots from local observations provides.

Learned policies (``tirl_phys.policy.load``) and hand-written baselines both
satisfy :class:`PolicyLike`; the evaluator, the physics executor and the
trainer's validation only rely on this.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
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


class JointStateWrapper:
    """Base of the PolicyLike wrappers that decide from the joint state (the PIBT shield, the own-memory rule).

    They keep state beyond positions and previous actions, so ``act`` alone cannot decide: callers that know the
    joint state call ``decide(...)`` (``needs_state`` tells them so), and a repeated joint state is no cycle
    (``deterministic`` is False: evaluators must not stop such episodes early).
    """

    needs_state = True
    #: what ``name`` appends to the base policy's name
    suffix = ""
    #: why ``act`` refuses (the TypeError's message)
    act_refusal = "this wrapper decides from the joint state: call decide(...), not act(...)"

    def __init__(self, policy, what: str) -> None:
        if not hasattr(policy, "q_values") or not hasattr(policy, "selection"):
            raise InputError(f"{what} needs a learned policy (Q-values and an action selection)")
        self.policy = policy
        self.selection = policy.selection

    @property
    def border(self) -> str:
        return self.policy.border

    @property
    def deterministic(self) -> bool:
        return False

    @property
    def name(self) -> str:
        return f"{getattr(self.policy, 'name', type(self.policy).__name__)}{self.suffix}"

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        raise TypeError(self.act_refusal)
