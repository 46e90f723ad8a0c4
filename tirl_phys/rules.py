"""The step rules of the grid world (DHC's, see README "Grid semantics").

This module is the ONE implementation of a joint move.  The grid env, the plan
validator and the physics executor all call :func:`step` / :func:`step_batch`.

Action numbering (the project's, DHC's): 0 stay, 1 up (row-1), 2 down (row+1),
3 left (col-1), 4 right (col+1).

Order of resolution, all agents at once:
1. stayers get 0 on their goal, -0.075 off it; movers get -0.075 provisionally;
2. a move off the map or into an obstacle bounces (-0.5);
3. swap conflicts: both bounce (-0.5);
4. vertex conflicts, repeated until stable: if any claimant of a cell is not
   moving (a stayer or a bounced agent) every mover into it bounces; otherwise
   the lowest agent index wins and the others bounce (-0.5).  Bounces cascade.
Following into a cell vacated in the same step and rotation cycles of >= 4
agents are allowed.  When all agents are on their goals after the step, every
agent's reward is +3 and the episode is done.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STAY, UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3, 4
NUM_ACTIONS = 5
ACTION_NAMES = ("stay", "up", "down", "left", "right")
# [action] -> (d_row, d_col)
MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)


@dataclass(frozen=True)
class Rewards:
    """TIRL Table I / DHC reward values."""

    move: float = -0.075
    stay_on_goal: float = 0.0
    stay_off_goal: float = -0.075
    collision: float = -0.5
    finish: float = 3.0


REWARDS = Rewards()


@dataclass(frozen=True)
class StepResult:
    """Outcome of one batched joint move.

    positions int[B, N, 2], rewards float32[B, N], done bool[B],
    bounced bool[B, N] (a mover that was sent back, i.e. got the collision reward).
    """

    positions: np.ndarray
    rewards: np.ndarray
    done: np.ndarray
    bounced: np.ndarray


def default_max_steps(shape: tuple[int, int]) -> int:
    """TIRL's step limits: 256 up to 40x40, 386 for larger maps (80x80)."""
    return 256 if max(shape) <= 40 else 386


def action_between(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Action that moves ``src`` to ``dst`` (int[..., 2] each); -1 where not a 4-neighbour."""
    d = np.asarray(dst, dtype=np.int64) - np.asarray(src, dtype=np.int64)
    out = np.full(d.shape[:-1], -1, dtype=np.int64)
    for a in range(NUM_ACTIONS):
        out[np.all(d == MOVES[a], axis=-1)] = a
    return out


def step_batch(
    obstacles: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    actions: np.ndarray,
    rewards: Rewards = REWARDS,
) -> StepResult:
    """Apply one joint action to B scenarios of N agents each.

    obstacles bool[B, H, W] (or [H, W], shared), positions int[B, N, 2],
    goals int[B, N, 2], actions int[B, N].  Inputs are not modified.
    """
    positions = np.asarray(positions, dtype=np.int64)
    goals = np.asarray(goals, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    B, N, _ = positions.shape
    obstacles = np.asarray(obstacles, dtype=bool)
    if obstacles.ndim == 2:
        obstacles = np.broadcast_to(obstacles, (B,) + obstacles.shape)
    H, W = obstacles.shape[1:]
    if actions.shape != (B, N):
        raise ValueError(f"actions must have shape {(B, N)}, got {actions.shape}")
    if np.any((actions < 0) | (actions >= NUM_ACTIONS)):
        raise ValueError("actions must lie in 0..4")

    moving = actions != STAY  # [B, N]
    on_goal = np.all(positions == goals, axis=-1)  # [B, N]
    rew = np.where(moving, rewards.move, np.where(on_goal, rewards.stay_on_goal, rewards.stay_off_goal))
    rew = rew.astype(np.float32)

    nxt = positions + MOVES[actions]  # [B, N, 2]
    r, c = nxt[..., 0], nxt[..., 1]
    inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
    b_idx = np.broadcast_to(np.arange(B)[:, None], (B, N))
    blocked = ~inside
    blocked[inside] = obstacles[b_idx[inside], r[inside], c[inside]]
    bounced = moving & blocked
    moving = moving & ~blocked

    # Flat cell ids across the batch: cell = b*H*W + r*W + c.
    cells_per = H * W
    base = (np.arange(B, dtype=np.int64) * cells_per)[:, None]
    cur = (base + positions[..., 0] * W + positions[..., 1]).ravel()  # [B*N]
    nxt_flat = np.where(moving, base + r * W + c, base + positions[..., 0] * W + positions[..., 1]).ravel()
    mov = moving.ravel()
    bnc = bounced.ravel()

    # Swap conflicts: mover i targets j's cell while j targets i's cell.
    if mov.any():
        occ = np.full(B * cells_per, -1, dtype=np.int64)
        occ[cur] = np.arange(B * N)
        mi = np.flatnonzero(mov)
        j = occ[nxt_flat[mi]]
        has = j >= 0
        mi, j = mi[has], j[has]
        swap = nxt_flat[j] == cur[mi]
        swap &= mov[j]
        if swap.any():
            sw = np.concatenate([mi[swap], j[swap]])
            mov[sw] = False
            bnc[sw] = True
            nxt_flat[sw] = cur[sw]

    # Vertex conflicts, iterated to the fixed point (bounces cascade).
    agent_ids = np.arange(B * N)
    while True:
        order = np.argsort(nxt_flat, kind="stable")  # stable: lower agent index first
        cells = nxt_flat[order]
        first = np.ones(len(cells), dtype=bool)
        first[1:] = cells[1:] != cells[:-1]
        group = np.cumsum(first) - 1  # group id per sorted entry
        size = np.bincount(group)
        stayer_in = np.bincount(group, weights=(~mov[order]).astype(np.float64)) > 0
        lowest = agent_ids[order][first]  # lowest agent index per group
        in_conflict = size[group] >= 2
        if not in_conflict.any():
            break
        ids = order[in_conflict]
        g = group[in_conflict]
        lose = mov[ids] & (stayer_in[g] | (ids != lowest[g]))
        losers = ids[lose]
        if len(losers) == 0:
            break
        mov[losers] = False
        bnc[losers] = True
        nxt_flat[losers] = cur[losers]

    bounced = bnc.reshape(B, N)
    rew[bounced] = rewards.collision
    local = nxt_flat.reshape(B, N) - base
    new_pos = np.stack([local // W, local % W], axis=-1)
    done = np.all(new_pos == goals, axis=(1, 2))
    rew[done] = rewards.finish
    return StepResult(positions=new_pos, rewards=rew, done=done, bounced=bounced)


def step(
    obstacles: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    actions: np.ndarray,
    rewards: Rewards = REWARDS,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """One joint action on one scenario.

    obstacles bool[H, W], positions int[N, 2], goals int[N, 2], actions int[N]
    -> (positions int[N, 2], rewards float32[N], done).
    """
    res = step_batch(
        np.asarray(obstacles, dtype=bool)[None],
        np.asarray(positions)[None],
        np.asarray(goals)[None],
        np.asarray(actions)[None],
        rewards,
    )
    return res.positions[0], res.rewards[0], bool(res.done[0])
