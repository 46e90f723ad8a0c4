"""How a policy turns Q-values into actions: part of the policy's config, stored in its checkpoint.

- ``greedy``: argmax; ties go to the lowest action index (0 stay first), so it is deterministic.
- ``softmax``: each robot samples from softmax(Q / temperature) with its own uniform draw
  from the caller's ``np.random.Generator``: robots decide independently (decentralized,
  communication-free) yet a seeded generator reproduces the episode.  Sampling breaks the
  symmetric standoffs that deterministic argmax repeats forever in crowds
  (see the training probe: argmax 0% vs softmax 88% success at 32 agents).

No torch here: the ONNX runner and the torch policy share this code.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

MODES = ("greedy", "softmax")


@dataclass(frozen=True)
class ActionSelection:
    """mode "greedy" | "softmax"; temperature > 0 (softmax only); seed of the fallback generator.

    ``seed`` only matters when ``act`` is called without an ``rng``: the policy then draws from
    its own generator created from it, so results still do not depend on global state.
    """

    mode: str = "greedy"
    temperature: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"action selection mode must be one of {MODES}, got {self.mode!r}")
        t = self.temperature
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
            raise ValueError(f"action selection temperature must be a finite number > 0, got {t!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"action selection seed must be an integer, got {self.seed!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Any, source: str = "action selection") -> ActionSelection:
        if not isinstance(d, dict):
            raise InputError(f"{source}: expected a mapping, got {type(d).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"{source}: unknown field(s) {', '.join(unknown)}")
        try:
            return cls(**d)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{source}: {exc}") from None

    def __str__(self) -> str:
        return "greedy" if self.mode == "greedy" else f"softmax(T={self.temperature:g})"


def select_actions(q: np.ndarray, selection: ActionSelection, rng: np.random.Generator) -> np.ndarray:
    """q float[B, 5] -> int64[B].  Softmax draws exactly B uniforms from ``rng`` (one per robot)."""
    q = np.asarray(q)
    if selection.mode == "greedy":
        return np.argmax(q, axis=-1).astype(np.int64)  # numpy's argmax returns the first maximum
    z = (q - q.max(axis=-1, keepdims=True)) * (1.0 / selection.temperature)  # [B, 5], max 0: no overflow
    cdf = np.cumsum(np.exp(z, dtype=np.float64), axis=-1)  # [B, 5], unnormalised
    u = rng.random(q.shape[:-1])[..., None] * cdf[..., -1:]  # [B, 1] uniform in [0, total)
    # inverse CDF: the number of actions whose cumulative mass lies at or below u
    return np.minimum((cdf <= u).sum(axis=-1), q.shape[-1] - 1).astype(np.int64)
