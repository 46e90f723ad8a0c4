"""The DHC step rules: every scripted case of grid-semantics.md, plus properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tirl_phys.rules import DOWN, LEFT, MOVES, REWARDS, RIGHT, STAY, UP, action_between, step, step_batch

FREE5 = np.zeros((5, 5), dtype=bool)
FAR = [[4, 4], [0, 4], [4, 0], [0, 0]]  # goals away from the action, so nobody finishes


def run(pos, acts, goals=None, obstacles=FREE5):
    goals = FAR[: len(pos)] if goals is None else goals
    p, r, d = step(obstacles, np.array(pos), np.array(goals), np.array(acts))
    return p.tolist(), r.tolist(), d


def test_swap_bounces_both():
    p, r, _ = run([[2, 1], [2, 2]], [RIGHT, LEFT])
    assert p == [[2, 1], [2, 2]]
    assert r == [REWARDS.collision, REWARDS.collision]


def test_chain_follows():
    p, r, _ = run([[2, 0], [2, 1], [2, 2]], [RIGHT, RIGHT, RIGHT])
    assert p == [[2, 1], [2, 2], [2, 3]]
    assert r == pytest.approx([-0.075] * 3)


def test_rotation_cycle_of_four_moves():
    p, r, _ = run([[1, 1], [1, 2], [2, 2], [2, 1]], [RIGHT, DOWN, LEFT, UP])
    assert p == [[1, 2], [2, 2], [2, 1], [1, 1]]
    assert r == pytest.approx([-0.075] * 4)


@pytest.mark.parametrize(
    "pos, acts",
    [([[2, 1], [2, 3]], [RIGHT, LEFT]), ([[2, 3], [2, 1]], [LEFT, RIGHT])],
)
def test_vertex_conflict_lowest_index_wins(pos, acts):
    p, r, _ = run(pos, acts)
    assert p == [[2, 2], pos[1]]
    assert r == pytest.approx([-0.075, -0.5])


def test_mover_into_stayer_bounces():
    p, r, _ = run([[2, 1], [2, 2]], [RIGHT, STAY])
    assert p == [[2, 1], [2, 2]]
    assert r == pytest.approx([-0.5, -0.075])


def test_cascading_bounce():
    p, r, _ = run([[2, 0], [2, 1], [1, 2], [3, 2]], [RIGHT, RIGHT, DOWN, UP])
    assert p == [[2, 1], [2, 2], [1, 2], [3, 2]]
    assert r == pytest.approx([-0.075, -0.075, -0.5, -0.5])


def test_bounce_back_blocks_the_follower():
    # agent 1 and 2 claim (2,2); 2 loses and stays at (2,3)... agent 0 follows 1 and is fine;
    # agent 3 follows agent 2 (who bounced) and must bounce too.
    p, r, _ = run([[2, 0], [2, 1], [1, 2], [0, 2]], [RIGHT, RIGHT, DOWN, DOWN])
    assert p == [[2, 1], [2, 2], [1, 2], [0, 2]]
    assert r == pytest.approx([-0.075, -0.075, -0.5, -0.5])


def test_off_map_and_obstacle():
    p, r, _ = run([[0, 0]], [UP], goals=[[4, 4]])
    assert p == [[0, 0]] and r == [-0.5]
    obst = FREE5.copy()
    obst[2, 3] = True
    p, r, _ = run([[2, 2]], [RIGHT], goals=[[4, 4]], obstacles=obst)
    assert p == [[2, 2]] and r == [-0.5]


def test_finish_gives_everyone_three():
    p, r, d = run([[2, 1], [0, 0]], [RIGHT, STAY], goals=[[2, 2], [0, 0]])
    assert d and p == [[2, 2], [0, 0]]
    assert r == [3.0, 3.0]


def test_stay_rewards_on_and_off_goal():
    p, r, d = run([[1, 1], [3, 3]], [STAY, STAY], goals=[[1, 1], [0, 0]])
    assert not d and r == pytest.approx([0.0, -0.075])


def test_action_between_roundtrip():
    src = np.array([[2, 2]] * 5)
    dst = src + MOVES
    assert action_between(src, dst).tolist() == [0, 1, 2, 3, 4]
    assert action_between(np.array([0, 0]), np.array([2, 0])) == -1


def test_inputs_validated():
    with pytest.raises(ValueError):
        step(FREE5, np.array([[0, 0]]), np.array([[1, 1]]), np.array([7]))


@st.composite
def joint_moves(draw):
    H = draw(st.integers(2, 6))
    W = draw(st.integers(2, 6))
    obst = np.array(draw(st.lists(st.booleans(), min_size=H * W, max_size=H * W))).reshape(H, W)
    free = np.argwhere(~obst)
    if len(free) < 1:
        obst[0, 0] = False
        free = np.argwhere(~obst)
    n = draw(st.integers(1, min(len(free), 8)))
    idx = draw(st.permutations(range(len(free))))[:n]
    pos = free[list(idx)]
    gidx = draw(st.permutations(range(len(free))))[:n]
    goals = free[list(gidx)]
    acts = np.array(draw(st.lists(st.integers(0, 4), min_size=n, max_size=n)))
    return obst, pos, goals, acts


@settings(max_examples=300, deadline=None)
@given(joint_moves())
def test_step_properties(case):
    obst, pos, goals, acts = case
    new, rew, done = step(obst, pos, goals, acts)
    H, W = obst.shape
    # nobody off the map or on an obstacle
    assert np.all((new >= 0) & (new < [H, W]))
    assert not obst[new[:, 0], new[:, 1]].any()
    # no two agents share a cell
    assert len({tuple(x) for x in new.tolist()}) == len(new)
    # every agent either stayed or made its requested move
    moved = np.any(new != pos, axis=1)
    assert np.array_equal(new[moved], (pos + MOVES[acts])[moved])
    # no swaps
    for i in range(len(pos)):
        for j in range(len(pos)):
            if i != j:
                assert not (np.array_equal(new[i], pos[j]) and np.array_equal(new[j], pos[i]))
    # Table I rewards
    if done:
        assert np.all(rew == 3.0)
    else:
        on_goal = np.all(pos == goals, axis=1)
        for i in range(len(pos)):
            if acts[i] == STAY:
                assert rew[i] == pytest.approx(0.0 if on_goal[i] else -0.075)
            elif moved[i]:
                assert rew[i] == pytest.approx(-0.075)
            else:
                assert rew[i] == pytest.approx(-0.5)


def test_batch_equals_single():
    rng = np.random.default_rng(0)
    B, N, H = 16, 12, 8
    obst = rng.random((B, H, H)) < 0.2
    pos = np.zeros((B, N, 2), dtype=np.int64)
    goals = np.zeros((B, N, 2), dtype=np.int64)
    for b in range(B):
        free = np.argwhere(~obst[b])
        pick = rng.choice(len(free), 2 * N, replace=False)
        pos[b], goals[b] = free[pick[:N]], free[pick[N:]]
    for _ in range(20):
        acts = rng.integers(0, 5, (B, N))
        res = step_batch(obst, pos, goals, acts)
        for b in range(B):
            p, r, d = step(obst[b], pos[b], goals[b], acts[b])
            assert np.array_equal(res.positions[b], p)
            assert np.array_equal(res.rewards[b], r)
            assert res.done[b] == d
        pos = res.positions


def dhc_reference_step(obst, pos, goals, acts):
    """DHC's sequential resolution, transcribed loop by loop (agent-by-agent, restart after each conflict)."""
    n = len(pos)
    H, W = obst.shape
    nxt = pos.copy()
    rew = np.empty(n)
    checking = list(range(n))
    for i in list(checking):
        if acts[i] == STAY:
            rew[i] = 0.0 if np.array_equal(pos[i], goals[i]) else -0.075
            checking.remove(i)
        else:
            nxt[i] = pos[i] + MOVES[acts[i]]
            rew[i] = -0.075
    for i in list(checking):
        r, c = nxt[i]
        if not (0 <= r < H and 0 <= c < W) or obst[r, c]:
            rew[i] = -0.5
            nxt[i] = pos[i]
            checking.remove(i)
    changed = True
    while changed:
        changed = False
        for i in checking:
            j = [k for k in range(n) if np.array_equal(nxt[i], pos[k])]
            if j and np.array_equal(nxt[j[0]], pos[i]):
                j = j[0]
                nxt[i], nxt[j] = pos[i], pos[j]
                rew[i] = rew[j] = -0.5
                checking.remove(i)
                checking.remove(j)
                changed = True
                break
    changed = True
    while changed:
        changed = False
        for i in checking:
            coll = [k for k in range(n) if np.array_equal(nxt[k], nxt[i])]
            if len(coll) > 1:
                if all(k in checking for k in coll):
                    coll.remove(min(coll))
                else:
                    coll = [k for k in coll if k in checking]
                for k in coll:
                    nxt[k] = pos[k]
                    rew[k] = -0.5
                    checking.remove(k)
                changed = True
                break
    done = np.array_equal(nxt, goals)
    if done:
        rew[:] = 3.0
    return nxt, rew, done


def test_equals_dhc_sequential_reference_in_crowds():
    rng = np.random.default_rng(1)
    for _ in range(400):
        H = int(rng.integers(3, 7))
        obst = rng.random((H, H)) < 0.15
        free = np.argwhere(~obst)
        n = int(rng.integers(1, min(len(free), 14) + 1))
        pick = rng.choice(len(free), n, replace=False)
        pos = free[pick]
        goals = free[rng.choice(len(free), n, replace=False)]
        acts = rng.integers(0, 5, n)
        p, r, d = step(obst, pos, goals, acts)
        rp, rr, rd = dhc_reference_step(obst, pos, goals, acts)
        assert np.array_equal(p, rp), (obst, pos, acts)
        assert np.allclose(r, rr) and d == rd
