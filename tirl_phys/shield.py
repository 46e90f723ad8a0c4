"""Optional collision shield: Causal PIBT over a learned policy's action preferences (CS-PIBT).

After Veerapaneni et al., "Improving Learnt Local MAPF Policies with Heuristic Search" (ICAPS 2024):
each robot ranks its five actions by its own policy (the action its selection picks first, sampled or
argmax, then the others by Q-value, ties to the lower action index), and one PIBT step
(:func:`tirl_phys.experts.pibt.pibt_step`) turns those rankings into conflict-free moves: a robot
of higher priority claims its best free cell and may push lower-priority robots out of its way
(priority inheritance); a pushed robot takes its best remaining cell, so nobody bounces and head-on
standoffs cannot freeze.

Priorities follow PIBT: a robot's priority grows by one every step it is off its goal and drops to
its small tie-breaker on the goal (``eps_i = (N - i) / (N + 1)``: the lower index, which the step
rules already favour, wins ties).  The shield is therefore **not** communication-free: robots must
exchange priorities and intended moves with their neighbours every step (local priority exchange).
It is off by default (``--shield pibt`` turns it on) and reported separately from the policy.

State: a :class:`ShieldState` per batch of episodes holds the priorities; callers create one with
:meth:`PibtShield.new_state` at the start of an episode batch and pass it to every decision.
The sampling draws are exactly the unshielded policy's (one uniform per robot per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distance import distance_tables
from .errors import InputError
from .observation import FOV, Observation
from .policy.action_selection import select_actions
from .policy.base import JointStateWrapper
from .rules import NUM_ACTIONS

SHIELDS = ("pibt",)
#: how a shielded robot ranks its actions: "policy" (the selected action, then by Q: CS-PIBT), "heuristic"
#: (closer-to-goal moves, stay, the rest; Q breaks ties), "first+heuristic" (the selected action, then heuristic)
ORDERS = ("policy", "heuristic", "first+heuristic")
#: one-line label for help texts and reports
SHIELD_NOTE = "needs local priority exchange between neighbouring robots (not communication-free)"


def preferences(q: np.ndarray, first: np.ndarray) -> np.ndarray:
    """q float[B, 5], first int[B] -> int[B, 5]: ``first`` then the other actions by Q-value (ties: lower index)."""
    q = np.asarray(q, dtype=np.float64)
    B = q.shape[0]
    order = np.argsort(-q, axis=1, kind="stable")  # [B, 5] best first, stable: ties keep the lower index first
    first = np.asarray(first, dtype=np.int64).reshape(B, 1)
    rest = order[order != first].reshape(B, NUM_ACTIONS - 1)  # [B, 4] every row drops exactly one entry
    return np.concatenate([first, rest], axis=1)


def heuristic_preferences(q: np.ndarray, first: np.ndarray, closer: np.ndarray, order: str) -> np.ndarray:
    """Preferences that follow the robot's own distance heuristic, Q-values breaking ties.

    closer bool[B, 4]: whether up/down/left/right is strictly closer to the robot's goal (heuristic channels
    2-5 of its own observation at its cell).  Groups: closer moves, stay, the other moves; within a group
    by Q.  ``order="first+heuristic"`` puts the selected action first and the groups after it.
    """
    q = np.asarray(q, dtype=np.float64)
    B = q.shape[0]
    group = np.ones((B, NUM_ACTIONS))  # stay: group 1
    group[:, 1:] = np.where(closer, 0.0, 2.0)
    if order == "first+heuristic":
        group[np.arange(B), np.asarray(first, dtype=np.int64)] = -1.0
    # lexsort: the last key is primary; stable on the action index
    idx = np.arange(NUM_ACTIONS)[None].repeat(B, 0)
    return np.stack([np.lexsort((idx[b], -q[b], group[b])) for b in range(B)])


def tie_breakers(
    agents: int, obstacles: np.ndarray | None = None, starts: np.ndarray | None = None, goals: np.ndarray | None = None
) -> np.ndarray:
    """float[N] in (0, 1): PIBT's distinct tie-break priorities.

    With the map, starts and goals: the robots' start distances to their goals, scaled (the farther goes
    first, as in PIBT's planner); the index breaks remaining ties (the lower first, as the step rules).
    Without: by index only.
    """
    idx = (agents - np.arange(agents, dtype=np.float64)) / (agents + 1.0)  # (0, 1), lower index larger
    if obstacles is None:
        return idx

    tables = distance_tables(obstacles, goals)  # [N, H, W]
    d = tables[np.arange(agents), starts[:, 0], starts[:, 1]].astype(np.float64)  # [N]
    d = np.where(d >= 0, np.minimum(d, obstacles.size), obstacles.size)
    return (d + idx) / (d.max() + 2.0)


@dataclass
class ShieldState:
    """PIBT's dynamic priorities float[B, N] of a batch of episodes and their tie-break parts (NaN: not yet set)."""

    priorities: np.ndarray
    tie: np.ndarray


class PibtShield(JointStateWrapper):
    """A PolicyLike wrapper: the base policy's preferences, made conflict-free by one PIBT step per decision.

    ``act`` alone cannot shield (it sees only local observations); callers that know the joint state use
    :meth:`decide`.  ``needs_state`` tells them so.  The priorities are state beyond positions and previous
    actions, so a repeated joint state is no cycle.
    """

    shield = "pibt"
    suffix = "+pibt"
    act_refusal = "a shielded policy decides from the joint state: call decide(...), not act(...)"

    def __init__(self, policy, order: str = "policy") -> None:
        super().__init__(policy, "--shield pibt")
        if order not in ORDERS:
            raise InputError(f"unknown shield preference order {order!r} (known: {', '.join(ORDERS)})")
        self.order = order

    def new_state(self, batch: int, agents: int) -> ShieldState:
        return ShieldState(np.zeros((batch, agents)), np.full((batch, agents), np.nan))

    def decide(
        self,
        obs: Observation,
        rng: np.random.Generator | None,
        positions: np.ndarray,
        goals: np.ndarray,
        obstacles: np.ndarray,
        state: ShieldState,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """Shielded actions int[A*N] for the cases ``rows`` of the state (all when None).

        obs: flat observations [A*N, ...] of those cases, robots of a case consecutive; positions, goals
        int[A, N, 2]; obstacles bool[A, H, W] (or [H, W] for all).  Updates the priorities in ``state``.
        """
        from .experts.pibt import pibt_step  # lazy: tirl_phys.experts loads every planner

        positions = np.asarray(positions, dtype=np.int64)
        goals = np.asarray(goals, dtype=np.int64)
        A, N = positions.shape[:2]
        rows = np.arange(A) if rows is None else np.asarray(rows, dtype=np.int64)
        q = np.asarray(self.policy.q_values(obs)).reshape(A * N, NUM_ACTIONS)
        own_rng = getattr(self.policy, "_rng", None)
        first = select_actions(q, self.selection, rng if rng is not None else own_rng)  # the policy's own draws
        if self.order == "policy":
            prefs = preferences(q, first)
        else:
            closer = np.asarray(obs.field)[:, 2:6, FOV // 2, FOV // 2].astype(bool)  # [A*N, 4] up/down/left/right
            prefs = heuristic_preferences(q, first, closer, self.order)
        prefs = prefs.reshape(A, N, NUM_ACTIONS)
        obstacles = np.asarray(obstacles, dtype=bool)
        fresh = np.isnan(state.tie[rows, 0])  # [A] first decision of these episodes: set the tie-breakers
        for j in np.flatnonzero(fresh):
            grid = obstacles if obstacles.ndim == 2 else obstacles[j]
            state.tie[rows[j]] = tie_breakers(N, grid, positions[j], goals[j])
            state.priorities[rows[j]] = state.tie[rows[j]]
        on_goal = np.all(positions == goals, axis=-1)  # [A, N]
        tie = state.tie[rows]
        prio = np.where(on_goal, tie, state.priorities[rows] + 1.0)  # [A, N] PIBT's update
        state.priorities[rows] = prio
        out = np.empty((A, N), dtype=np.int64)
        for j in range(A):
            grid = obstacles if obstacles.ndim == 2 else obstacles[j]
            out[j] = pibt_step(grid, positions[j], prefs[j], prio[j])
        return out.reshape(A * N)

    def __repr__(self) -> str:
        return f"PibtShield({self.policy!r})"


def shielded(policy, shield: str | None, order: str = "policy"):
    """``policy`` under the named shield (None: the policy itself) with the preference ``order``."""
    if shield is None:
        return policy
    if shield not in SHIELDS:
        raise InputError(f"unknown shield {shield!r} (known: {', '.join(SHIELDS)})")
    return PibtShield(policy, order)
