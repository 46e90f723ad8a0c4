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

import threading
from dataclasses import dataclass

import numpy as np

STAY, UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3, 4
NUM_ACTIONS = 5
ACTION_NAMES = ("stay", "up", "down", "left", "right")
# [action] -> (d_row, d_col)
MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)
# [action] -> (d_row, d_col) as one 16-byte item: a gather of 16-byte items is several times faster than of
# int64 pairs; the items are only copied (never computed on as complex numbers) and read back as int64
_MOVE_PAIRS = MOVES.view(np.complex128).reshape(NUM_ACTIONS)
_SCRATCH = threading.local()  # step_batch's cell table, one per thread
_TABLE_CELLS = 1 << 22  # at most this many table entries (32 MB); beyond, the cells in use are numbered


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


def _scratch(size: int) -> np.ndarray:
    """int64[>= size] of this thread, reused across calls; its contents are garbage (every read is checked)."""
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.size < size:
        buf = _SCRATCH.buf = np.empty(size, dtype=np.int64)
    return buf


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

    Speed: no sort over all agents.  Conflicts are found through a per-thread cell table (agent id per
    flat cell id ``b*H*W + r*W + c``) that is never cleared: a lookup is trusted only where the agent it
    names really stands on (or claims) that cell; only the agents of contested cells are sorted.
    """
    positions = np.asarray(positions, dtype=np.int64)
    goals = np.asarray(goals, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    B, N, _ = positions.shape
    obstacles = np.asarray(obstacles, dtype=bool)
    H, W = obstacles.shape[-2:]
    if actions.shape != (B, N):
        raise ValueError(f"actions must have shape {(B, N)}, got {actions.shape}")
    if actions.size and (actions.min() < 0 or actions.max() >= NUM_ACTIONS):
        raise ValueError("actions must lie in 0..4")

    pr, pc = positions[..., 0], positions[..., 1]  # [B, N]
    moving = actions != STAY
    on_goal = (positions == goals).view(np.uint16)[..., 0] == 0x0101  # both coordinates equal
    rew = np.where(
        moving,
        np.float32(rewards.move),
        np.where(on_goal, np.float32(rewards.stay_on_goal), np.float32(rewards.stay_off_goal)),
    )  # float32[B, N]

    want = positions + _MOVE_PAIRS[actions].view(np.int64).reshape(B, N, 2)  # [B, N, 2]: the requested cell
    r, c = want[..., 0], want[..., 1]
    inside = (r.view(np.uint64) < H) & (c.view(np.uint64) < W)  # a negative index is huge as uint64
    cells_per = H * W
    base = np.arange(B, dtype=np.int64)[:, None] * cells_per  # [B, 1]
    cur = base + pr * W + pc  # [B, N]: flat cell ids across the batch
    tgt = base + r * W + c
    look = np.where(inside, r * W + c if obstacles.ndim == 2 else tgt, 0)  # any cell where off the map
    blocked = ~inside | obstacles.reshape(-1)[look]
    bounced = moving & blocked
    moving = moving & ~blocked
    nxt = np.where(moving, tgt, cur).reshape(-1)  # [B*N]
    cur = cur.reshape(-1)
    mov = moving.reshape(-1)
    bnc = bounced.reshape(-1)
    if B * cells_per > _TABLE_CELLS:  # a huge batch (a long plan checked in one call): number the cells in use
        used, dense = np.unique(np.concatenate([cur, nxt]), return_inverse=True)
        cur, nxt = dense[: B * N], dense[B * N :]  # losers only ever return to cur: no other cell appears
        table = _scratch(len(used))
    else:
        table = _scratch(B * cells_per)
    ids = np.arange(B * N, dtype=np.int64)

    # Swap conflicts: mover i targets j's cell while j targets i's cell.
    mi = np.flatnonzero(mov)
    if len(mi) > 1:
        table[cur] = ids  # the agent on each occupied cell; other entries are stale
        t = nxt[mi]
        j = table[t]
        ok = (j >= 0) & (j < B * N)
        j = np.where(ok, j, 0)
        ok &= cur[j] == t  # j really stands on i's target
        swap = ok & (nxt[j] == cur[mi]) & mov[j]
        if swap.any():
            sw = np.concatenate([mi[swap], j[swap]])
            mov[sw] = False
            bnc[sw] = True
            nxt[sw] = cur[sw]

    # Vertex conflicts, iterated to the fixed point (bounces cascade).
    while True:
        table[nxt] = ids  # one claimant of each claimed cell survives the write
        kept = table[nxt]
        lost = kept != ids
        if not lost.any():
            break
        contested = lost.copy()
        contested[kept[lost]] = True  # every claimant of a cell claimed twice or more
        who = np.flatnonzero(contested)  # ascending agent index
        cell = nxt[who]
        order = np.argsort(cell, kind="stable")  # stable: lower agent index first
        who, cell = who[order], cell[order]
        first = np.ones(len(who), dtype=bool)
        first[1:] = cell[1:] != cell[:-1]
        group = np.cumsum(first) - 1  # group id per contested claimant
        stayer_in = np.bincount(group, weights=~mov[who]) > 0
        losers = who[mov[who] & (stayer_in[group] | ~first)]  # lowest index wins unless a stayer holds the cell
        if len(losers) == 0:
            break
        mov[losers] = False
        bnc[losers] = True
        nxt[losers] = cur[losers]

    bounced = bnc.reshape(B, N)
    np.copyto(rew, np.float32(rewards.collision), where=bounced)
    new_pos = positions + _MOVE_PAIRS[np.where(mov.reshape(B, N), actions, STAY)].view(np.int64).reshape(B, N, 2)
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
