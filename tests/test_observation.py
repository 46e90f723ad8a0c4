"""Observations: channels against a brute-force construction, border padding, batching."""

from collections import deque

import numpy as np
import pytest

from tirl_phys.benchmarks import load_dhc
from tirl_phys.grid import BatchGridEnv, observe
from tirl_phys.observation import BatchObserver
from tirl_phys.rules import MOVES


def bfs(obst, goal):
    H, W = obst.shape
    d = np.full((H, W), -1)
    d[tuple(goal)] = 0
    q = deque([tuple(goal)])
    while q:
        r, c = q.popleft()
        for dr, dc in MOVES[1:]:
            nr, nc = r + dr, c + dc
            if 0 <= nr < H and 0 <= nc < W and not obst[nr, nc] and d[nr, nc] < 0:
                d[nr, nc] = d[r, c] + 1
                q.append((nr, nc))
    return d


def brute_observation(obst, pos, goals, border):
    H, W = obst.shape
    N = len(pos)
    out = np.zeros((N, 6, 9, 9), dtype=bool)
    occupied = {tuple(p) for p in pos.tolist()}
    for i in range(N):
        d = bfs(obst, goals[i])
        for wr in range(9):
            for wc in range(9):
                r, c = pos[i][0] - 4 + wr, pos[i][1] - 4 + wc
                if not (0 <= r < H and 0 <= c < W):
                    out[i, 1, wr, wc] = border == "wall"
                    continue
                out[i, 0, wr, wc] = (r, c) in occupied and (wr, wc) != (4, 4)
                out[i, 1, wr, wc] = obst[r, c]
                if obst[r, c] or d[r, c] < 0:
                    continue
                for k, (dr, dc) in enumerate(MOVES[1:]):
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < H and 0 <= nc < W and 0 <= d[nr, nc] < d[r, c]:
                        out[i, 2 + k, wr, wc] = True
    return out


@pytest.mark.parametrize("border", ["wall", "free"])
def test_matches_brute_force_on_benchmark_cases(border):
    for sc in load_dhc(40, 8)[:3]:
        got = observe(sc.obstacles, sc.starts, sc.goals, border=border)
        assert np.array_equal(got, brute_observation(sc.obstacles, sc.starts, sc.goals, border))


def test_border_padding_at_corner():
    obst = np.zeros((5, 5), dtype=bool)
    pos = np.array([[0, 0]])
    goals = np.array([[4, 4]])
    wall = observe(obst, pos, goals, border="wall")[0]
    free = observe(obst, pos, goals, border="free")[0]
    # the window rows/cols 0..3 lie outside the map
    assert wall[1, :4, :].all() and wall[1, :, :4].all() and not wall[1, 4:, 4:].any()
    assert not free[1].any()
    for ch in (0, 2, 3, 4, 5):
        assert not wall[ch, :4, :].any() and not free[ch, :, :4].any()
    # heuristic inside: at the agent, down and right are closer to (4, 4)
    assert wall[3, 4, 4] and wall[5, 4, 4] and not wall[2, 4, 4] and not wall[4, 4, 4]


def test_goal_and_cut_off_cells_have_no_heuristic():
    obst = np.array([[0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 1, 0]], dtype=bool)
    f = observe(obst, np.array([[1, 1]]), np.array([[1, 0]]), border="free")[0]
    # goal (1,0) is at window (4,3): no direction is strictly closer
    assert not f[2:, 4, 3].any()
    # column 3 (window col 6) is cut off from the goal
    assert not f[2:, 3:6, 6].any()


def test_other_agents_channel_excludes_self():
    obst = np.zeros((6, 6), dtype=bool)
    pos = np.array([[2, 2], [2, 3], [5, 5]])
    goals = np.array([[0, 0], [0, 5], [5, 0]])
    f = observe(obst, pos, goals)
    assert not f[0, 0, 4, 4] and f[0, 0, 4, 5] and f[0, 0, 7, 7]
    assert f[1, 0, 4, 3]


def test_batch_observer_equals_single():
    cases = load_dhc(40, 16)[:4]
    ob = BatchObserver("wall")
    ob.reset(np.stack([c.obstacles for c in cases]), np.stack([c.goals for c in cases]))
    batched = ob(np.stack([c.starts for c in cases]))
    for b, c in enumerate(cases):
        assert np.array_equal(batched[b], observe(c.obstacles, c.starts, c.goals))


def test_batched_env_equals_single_envs():
    cases = load_dhc(40, 8)[:5]
    rng = np.random.default_rng(0)
    batch = BatchGridEnv(cases, max_steps=30)
    singles = [BatchGridEnv([c], max_steps=30) for c in cases]
    for _ in range(35):
        acts = rng.integers(0, 5, (5, 8))
        ob, rb, db, _ = batch.step(acts)
        for k, env in enumerate(singles):
            o, r, d, _ = env.step(acts[k : k + 1])
            assert np.array_equal(o.field[0], ob.field[k]) and np.array_equal(o.prev_action[0], ob.prev_action[k])
            assert np.array_equal(r[0], rb[k]) and d[0] == db[k]
    assert batch.truncated.all() and (batch.steps == 30).all()


def test_frozen_after_done():
    from tirl_phys import Scenario

    sc = Scenario(np.zeros((1, 3), bool), [[0, 0]], [[0, 1]])
    env = BatchGridEnv([sc])
    _, r, d, _ = env.step(np.array([[4]]))
    assert d[0] and r[0, 0] == 3.0
    _, r, d, _ = env.step(np.array([[3]]))
    assert env.positions[0].tolist() == [[0, 1]] and r[0, 0] == 0.0 and env.steps[0] == 1
