"""Hand-written decentralized baselines that satisfy :class:`~tirl_phys.policy.base.PolicyLike`.

They read the same local observations as the learned policy and need no training, so they
serve as reference points in the benchmark tables and as policies with provable outcomes in
tests (a lone robot in a corridor always reaches its goal; two robots facing each other in a
one-cell corridor never do).

- :class:`GreedyPolicy`: every robot steps to a 4-neighbour strictly closer to its own goal
  (BFS distance), read from the four heuristic channels at the centre of its view; with several
  such neighbours it picks one uniformly at random (``tie_break="random"``) or the first in
  action order (``tie_break="first"``: a deterministic policy).  On its goal, or where no
  neighbour is closer, it stays.
- :class:`RandomPolicy`: uniform random actions (the floor every policy must beat).

Randomness comes only from the ``rng`` given to :meth:`act`, with the robots on the leading
axis of every draw (``rng.random((B, 4))``), so the evaluator can give each scenario of a batch
its own stream (see :mod:`tirl_phys.evaluate.streams`).
"""

from __future__ import annotations

import numpy as np

from .observation import RADIUS, Observation
from .rules import NUM_ACTIONS, STAY

# heuristic channels 2..5 are "up, down, left, right is closer", i.e. actions 1..4
_HEURISTIC = slice(2, 6)
TIE_BREAKS = ("random", "first")


class GreedyPolicy:
    """Each robot follows its own shortest path, ignoring the others (see module docstring)."""

    def __init__(self, tie_break: str = "random", border: str = "wall") -> None:
        if tie_break not in TIE_BREAKS:
            raise ValueError(f"tie_break must be one of {TIE_BREAKS}, got {tie_break!r}")
        self.tie_break = tie_break
        # the centre cell is always inside the map, so the padding never changes this policy's choice
        self.border = border

    @property
    def deterministic(self) -> bool:
        """True when the action is a function of the observation alone (the evaluator relies on it)."""
        return self.tie_break == "first"

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        closer = np.asarray(obs.field[:, _HEURISTIC, RADIUS, RADIUS], dtype=bool)  # [B, 4]: move 1..4 is closer
        if self.tie_break == "random":
            if rng is None:
                raise ValueError("GreedyPolicy(tie_break='random') needs an rng")
            score = np.where(closer, rng.random(closer.shape), -1.0)  # [B, 4], one draw per robot and move
        else:
            score = np.where(closer, 1.0, -1.0)  # argmax takes the first closer move
        actions = np.argmax(score, axis=1) + 1  # [B]
        return np.where(closer.any(axis=1), actions, STAY).astype(np.int64)

    def __repr__(self) -> str:
        return f"GreedyPolicy(tie_break={self.tie_break!r}, border={self.border!r})"


class RandomPolicy:
    """Uniform random actions over all five, drawn per robot."""

    deterministic = False

    def __init__(self, border: str = "wall") -> None:
        self.border = border

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        if rng is None:
            raise ValueError("RandomPolicy needs an rng")
        return rng.integers(0, NUM_ACTIONS, size=len(obs)).astype(np.int64)  # [B]

    def __repr__(self) -> str:
        return f"RandomPolicy(border={self.border!r})"


#: solver names of the baselines, as the evaluator's ``--solver`` accepts them
BASELINES = {"greedy": GreedyPolicy, "random": RandomPolicy}
