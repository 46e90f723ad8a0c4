"""The fast grid step and observation builder are bit-identical to the straightforward versions they replaced.

The references below are the 0.1 implementations (argsort over all agents for the step rules, a cell-major
``uint8[B, N, Hp, Wp, 5]`` layout for the observations), kept here as oracles: every output (positions,
float32 rewards, done, bounced, the bool field) must match exactly, dtype and layout included.
"""

import numpy as np
import pytest

import tirl_phys.rules as rules
from tirl_phys.benchmarks import load_dhc
from tirl_phys.grid import BatchGridEnv
from tirl_phys.observation import CHANNELS, FOV, RADIUS, BatchObserver, heuristic_bits
from tirl_phys.rules import MOVES, REWARDS, STAY, step_batch


def reference_step_batch(obstacles, positions, goals, actions, rewards=REWARDS):
    """0.1's step_batch: stable argsort of every agent's target cell, iterated to the fixed point."""
    positions = np.asarray(positions, dtype=np.int64)
    goals = np.asarray(goals, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    B, N, _ = positions.shape
    obstacles = np.asarray(obstacles, dtype=bool)
    if obstacles.ndim == 2:
        obstacles = np.broadcast_to(obstacles, (B,) + obstacles.shape)
    H, W = obstacles.shape[1:]
    moving = actions != STAY
    on_goal = np.all(positions == goals, axis=-1)
    rew = np.where(moving, rewards.move, np.where(on_goal, rewards.stay_on_goal, rewards.stay_off_goal))
    rew = rew.astype(np.float32)
    nxt = positions + MOVES[actions]
    r, c = nxt[..., 0], nxt[..., 1]
    inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
    b_idx = np.broadcast_to(np.arange(B)[:, None], (B, N))
    blocked = ~inside
    blocked[inside] = obstacles[b_idx[inside], r[inside], c[inside]]
    bounced = moving & blocked
    moving = moving & ~blocked
    cells_per = H * W
    base = (np.arange(B, dtype=np.int64) * cells_per)[:, None]
    cur = (base + positions[..., 0] * W + positions[..., 1]).ravel()
    nxt_flat = np.where(moving, base + r * W + c, base + positions[..., 0] * W + positions[..., 1]).ravel()
    mov = moving.ravel()
    bnc = bounced.ravel()
    if mov.any():
        occ = np.full(B * cells_per, -1, dtype=np.int64)
        occ[cur] = np.arange(B * N)
        mi = np.flatnonzero(mov)
        j = occ[nxt_flat[mi]]
        has = j >= 0
        mi, j = mi[has], j[has]
        swap = (nxt_flat[j] == cur[mi]) & mov[j]
        if swap.any():
            sw = np.concatenate([mi[swap], j[swap]])
            mov[sw] = False
            bnc[sw] = True
            nxt_flat[sw] = cur[sw]
    agent_ids = np.arange(B * N)
    while True:
        order = np.argsort(nxt_flat, kind="stable")
        cells = nxt_flat[order]
        first = np.ones(len(cells), dtype=bool)
        first[1:] = cells[1:] != cells[:-1]
        group = np.cumsum(first) - 1
        size = np.bincount(group)
        stayer_in = np.bincount(group, weights=(~mov[order]).astype(np.float64)) > 0
        lowest = agent_ids[order][first]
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
    return new_pos, rew, done, bounced


def reference_field(obstacles, goals, positions, border):
    """0.1's BatchObserver: cell-major static layers, 45-byte window rows, a per-map agent layer."""
    B, H, W = obstacles.shape
    N = goals.shape[1]
    Hp, Wp = H + 2 * RADIUS, W + 2 * RADIUS
    static = np.zeros((B, N, Hp, Wp, 5), dtype=np.uint8)
    if border == "wall":
        static[..., 0] = 1
    for b in range(B):
        hb = heuristic_bits(obstacles[b], goals[b])
        inner = static[b, :, RADIUS:-RADIUS, RADIUS:-RADIUS]
        inner[..., 0] = obstacles[b]
        for d in range(4):
            inner[..., 1 + d] = (hb >> d) & 1
    out = np.zeros((B, N, CHANNELS, FOV, FOV), dtype=bool)
    for b in range(B):
        occupied = np.zeros((Hp, Wp), dtype=bool)
        occupied[positions[b, :, 0] + RADIUS, positions[b, :, 1] + RADIUS] = True
        for i in range(N):
            r, c = positions[b, i]
            out[b, i, 0] = occupied[r : r + FOV, c : c + FOV]
            out[b, i, 0, RADIUS, RADIUS] = False
            out[b, i, 1:] = static[b, i, r : r + FOV, c : c + FOV].transpose(2, 0, 1)
    return out


def random_batch(rng, shared=False):
    B, H, W = (int(v) for v in rng.integers(1, [6, 10, 10]))
    obst = rng.random((B, H, W)) < rng.random() * 0.5
    if shared:
        obst[:] = obst[0]
    obst[:, 0, 0] = False  # room for one agent at least
    free = min(int((~o).sum()) for o in obst)
    N = int(rng.integers(1, free + 1))
    pos = np.zeros((B, N, 2), np.int64)
    goals = np.zeros((B, N, 2), np.int64)
    for b in range(B):
        cells = np.argwhere(~obst[b])
        pos[b] = cells[rng.choice(len(cells), N, replace=False)]
        goals[b] = pos[b] if rng.random() < 0.2 else cells[rng.choice(len(cells), N, replace=False)]
    return obst, pos, goals


def assert_same_step(got, ref):
    for g, r in zip((got.positions, got.rewards, got.done, got.bounced), ref):
        assert g.dtype == r.dtype and g.shape == r.shape and np.array_equal(g, r)


@pytest.mark.parametrize("table_cells", [rules._TABLE_CELLS, 0])  # 0: the dense renumbering of big batches
def test_step_batch_equals_the_reference_in_random_crowds(monkeypatch, table_cells):
    monkeypatch.setattr(rules, "_TABLE_CELLS", table_cells)
    rng = np.random.default_rng(20)
    for k in range(300):
        shared = k % 5 == 0
        obst, pos, goals = random_batch(rng, shared)
        for _ in range(4):
            acts = rng.integers(0, 5, pos.shape[:2]) if k % 7 else np.zeros(pos.shape[:2], np.int64)
            o = obst[0] if shared else obst
            ref = reference_step_batch(o, pos, goals, acts)
            assert_same_step(step_batch(o, pos, goals, acts), ref)
            pos = ref[0]


@pytest.mark.parametrize("border", ["wall", "free"])
def test_observer_equals_the_reference_on_random_maps(border):
    rng = np.random.default_rng(21)
    for _ in range(40):
        obst, pos, goals = random_batch(rng)
        ob = BatchObserver(border)
        ob.reset(obst, goals)
        for _ in range(3):
            got = ob(pos)
            assert got.dtype == bool and got.flags.c_contiguous
            assert np.array_equal(got, reference_field(obst, goals, pos, border))
            pos = step_batch(obst, pos, goals, rng.integers(0, 5, pos.shape[:2])).positions


@pytest.mark.parametrize("size,agents", [(40, 64), (80, 16)])
def test_grid_env_equals_the_reference_on_dhc_cases(size, agents):
    cases = load_dhc(size, agents)[:3]
    env = BatchGridEnv(cases, max_steps=10**9)
    obst, goals = env.obstacles, env.goals
    pos = env.positions.copy()
    rng = np.random.default_rng(22)
    for _ in range(12):
        acts = rng.integers(0, 5, pos.shape[:2])
        ref = reference_step_batch(obst, pos, goals, acts)
        obs, rew, done, bounced = env.step(acts)
        assert np.array_equal(env.positions, ref[0]) and np.array_equal(rew, ref[1])
        assert np.array_equal(done, ref[2]) and np.array_equal(bounced, ref[3])
        assert np.array_equal(obs.field, reference_field(obst, goals, ref[0], "wall"))
        pos = ref[0]


def test_retarget_and_old_layout_writes_equal_a_fresh_observer():
    """New goals for some robots, through retarget or through the old ``_static[..., 1 + d]`` writes."""
    sc = load_dhc(40, 16)[0]
    obst, goals = sc.obstacles[None], sc.goals[None].copy()
    robots = np.array([1, 5, 9])
    new = goals.copy()
    new[0, robots] = sc.starts[robots[::-1]]
    a, b, fresh = BatchObserver(), BatchObserver(), BatchObserver()
    a.reset(obst, goals)
    b.reset(obst, goals)
    fresh.reset(obst, new)
    a.retarget(obst[0], 0, robots, new[0, robots])
    hb = heuristic_bits(obst[0], new[0, robots])
    for d in range(4):  # what lifelong's observer writes
        b._static[0, robots, RADIUS:-RADIUS, RADIUS:-RADIUS, 1 + d] = (hb >> d) & 1
    pos = sc.starts[None]
    assert np.array_equal(a(pos), fresh(pos)) and np.array_equal(b(pos), fresh(pos))
    assert np.array_equal(a.padded_distances(), fresh.padded_distances())
