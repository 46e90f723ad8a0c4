"""The Plan contract: what a planner or a policy rollout produces and the physics layer executes."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import write_text_atomic
from .errors import InputError
from .json_config import read_json
from .rules import action_between


@dataclass(frozen=True, eq=False)
class Plan:
    """positions int[T+1, N, 2] ([row, col] per time and agent); actions int[T, N] (rules numbering).

    ``actions[t, i]`` takes agent i from ``positions[t, i]`` to ``positions[t+1, i]``; it is derived
    from the positions when not given (-1 marks a jump that is not a 4-neighbour move).
    """

    positions: np.ndarray
    actions: np.ndarray | None = None
    solver: str = ""
    info: dict | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.int64)
        if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 1:
            raise InputError(f"plan positions must have shape [T+1, N, 2], got {pos.shape}")
        if self.actions is None:
            act = action_between(pos[:-1], pos[1:])
        else:  # reshape so that a zero-step plan's [] round-trips through JSON
            act = np.asarray(self.actions, dtype=np.int64)
            if act.size == 0:
                act = act.reshape(pos.shape[0] - 1, pos.shape[1])
        if act.shape != (pos.shape[0] - 1, pos.shape[1]):
            raise InputError(f"plan actions must have shape {(pos.shape[0] - 1, pos.shape[1])}, got {act.shape}")
        for name, arr in (("positions", pos), ("actions", act)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "info", dict(self.info or {}))

    @property
    def horizon(self) -> int:
        """Number of joint steps T."""
        return self.positions.shape[0] - 1

    @property
    def num_agents(self) -> int:
        return self.positions.shape[1]

    def arrival_times(self) -> np.ndarray:
        """Per agent, the time of its LAST arrival at its final cell (int[N])."""
        pos = self.positions
        final = pos[-1]
        away = np.any(pos != final[None], axis=-1)  # [T+1, N]
        T1 = pos.shape[0]
        # last time index at which the agent is away from its final cell, +1
        last_away = np.where(away.any(axis=0), T1 - 1 - np.argmax(away[::-1], axis=0), -1)
        return (last_away + 1).astype(np.int64)

    def sum_of_costs(self, goals: np.ndarray | None = None) -> int:
        """Standard SOC: each agent's last arrival at its goal (T for an agent that ends off its goal)."""
        t = self.arrival_times()
        if goals is not None:
            off = np.any(self.positions[-1] != np.asarray(goals), axis=-1)
            t = np.where(off, self.horizon, t)
        return int(t.sum())

    def makespan(self) -> int:
        return int(self.arrival_times().max(initial=0))

    def trimmed(self) -> Plan:
        """The same plan cut after the last arrival (trailing all-wait steps removed)."""
        T = self.makespan()
        return Plan(self.positions[: T + 1], self.actions[:T], self.solver, self.info)

    # ------------------------------------------------------------------ io
    def to_dict(self) -> dict:
        return {
            "solver": self.solver,
            "horizon": self.horizon,
            "num_agents": self.num_agents,
            "sum_of_costs": self.sum_of_costs(),
            "makespan": self.makespan(),
            "positions": self.positions.tolist(),
            "actions": self.actions.tolist(),
            "info": self.info,
        }

    def save(self, path: str | os.PathLike) -> None:
        write_text_atomic(path, json.dumps(self.to_dict()) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        p = Path(path)
        d = read_json(p, "plan file", missing="no such file")
        if not isinstance(d, dict) or "positions" not in d:
            raise InputError(f"{p}: not a plan (no 'positions')")
        try:
            return cls(np.asarray(d["positions"]), d.get("actions"), d.get("solver", ""), d.get("info"))
        except (ValueError, TypeError) as exc:
            raise InputError(f"{p}: malformed plan ({exc})") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Plan):
            return NotImplemented
        return np.array_equal(self.positions, other.positions) and np.array_equal(self.actions, other.actions)

    __hash__ = None  # type: ignore[assignment]
