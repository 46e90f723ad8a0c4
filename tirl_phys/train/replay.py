"""Replay buffer of single-agent transitions (parameter sharing: every robot's step is one sample).

Observations are stored bit-packed (61 bytes for the 6x9x9 field, 71 with tirl_p's 7th channel), so 100k
transitions take ~14 MB and the whole buffer fits in a training checkpoint:
``--resume`` restores it exactly instead of re-collecting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dataset import FIELD_BITS

PACKED = (FIELD_BITS + 7) // 8


@dataclass
class TransitionBatch:
    """A sampled minibatch (numpy): packed fields uint8[B, 61], prev/action int, position int[B, 2], ..."""

    field: np.ndarray
    prev: np.ndarray
    position: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_field: np.ndarray
    next_position: np.ndarray
    done: np.ndarray  # float32[B]: 1 where the episode terminated (all agents on goals): no bootstrap
    discount: np.ndarray  # float32[B]: gamma^k of the bootstrap, k = the steps the return spans (n-step)


class ReplayBuffer:
    """Fixed-capacity ring buffer; ``sample`` draws uniformly with the caller's generator."""

    _FIELDS = {
        "field": ((PACKED,), np.uint8),
        "prev": ((), np.uint8),
        "position": ((2,), np.int16),
        "action": ((), np.uint8),
        "reward": ((), np.float32),
        "next_field": ((PACKED,), np.uint8),
        "next_position": ((2,), np.int16),
        "done": ((), np.float32),
        "discount": ((), np.float32),
    }

    def __init__(self, capacity: int, field_bits: int = FIELD_BITS) -> None:
        if capacity < 1:
            raise ValueError("replay capacity must be positive")
        self.capacity = int(capacity)
        packed = (int(field_bits) + 7) // 8
        shapes = {k: ((packed,) if k in ("field", "next_field") else shp, dt) for k, (shp, dt) in self._FIELDS.items()}
        self.arrays = {k: np.zeros((self.capacity,) + shp, dt) for k, (shp, dt) in shapes.items()}
        self.size = 0
        self.cursor = 0
        self.added = 0  # transitions ever added (a counter for logs)

    def __len__(self) -> int:
        return self.size

    def add(self, **batch: np.ndarray) -> None:
        """Add B transitions; every keyword is an array with leading axis B (fields already packed)."""
        n = len(batch["action"])
        if n == 0:
            return
        if n > self.capacity:  # keep the newest
            batch = {k: v[-self.capacity :] for k, v in batch.items()}
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        for k, arr in self.arrays.items():
            # only the discount may be left out (callers of one-step transitions): NaN, the trainer then uses gamma
            arr[idx] = batch.get(k, np.nan) if k == "discount" else batch[k]
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))
        self.added += n

    def sample(self, rng: np.random.Generator, batch_size: int) -> TransitionBatch:
        if self.size == 0:
            raise ValueError("cannot sample an empty replay buffer")
        idx = rng.integers(0, self.size, batch_size)
        return TransitionBatch(**{k: v[idx] for k, v in self.arrays.items()})

    # ------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Only the filled part is stored (a young buffer costs little in a checkpoint)."""
        return {
            "capacity": self.capacity,
            "size": self.size,
            "cursor": self.cursor,
            "added": self.added,
            "arrays": {k: v[: self.size].copy() for k, v in self.arrays.items()},
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> ReplayBuffer:
        buf = cls(state["capacity"], 8 * state["arrays"]["field"].shape[1])
        buf.size, buf.cursor, buf.added = int(state["size"]), int(state["cursor"]), int(state["added"])
        for k, v in state["arrays"].items():
            buf.arrays[k][: buf.size] = v
        if "discount" not in state["arrays"]:  # buffers saved before n-step returns: one-step transitions
            buf.arrays["discount"][: buf.size] = np.nan
        return buf
