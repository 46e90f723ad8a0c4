"""The three-robot reproduction scenario (trajectories/real3): layout facts and why it needs coordination."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from tirl_phys.distance import distance_table
from tirl_phys.rules import MOVES, action_between, step, step_batch
from tirl_phys.scenario import Scenario

SCENARIO = Path(__file__).resolve().parents[1] / "trajectories" / "real3" / "scenario.json"


@pytest.fixture(scope="module")
def real3() -> Scenario:
    return Scenario.load(SCENARIO)


def shortest_paths(obstacles: np.ndarray, start, goal) -> list[list[tuple[int, int]]]:
    """Every shortest cell path from start to goal (each step strictly decreases the BFS distance)."""
    dist = distance_table(obstacles, tuple(goal))
    H, W = obstacles.shape
    out: list[list[tuple[int, int]]] = []

    def extend(path):
        r, c = path[-1]
        if (r, c) == tuple(goal):
            out.append(path)
            return
        for dr, dc in MOVES[1:]:
            n = (int(r + dr), int(c + dc))
            if 0 <= n[0] < H and 0 <= n[1] < W and dist[n] == dist[r, c] - 1:
                extend(path + [n])

    extend([tuple(int(v) for v in start)])
    return out


def conflicts(sc: Scenario, paths) -> bool:
    """Replay wait-free individual paths jointly through the step rules: True iff anybody bounces."""
    pos = sc.starts.copy()
    for t in range(1, max(len(p) for p in paths)):
        want = np.array([p[min(t, len(p) - 1)] for p in paths])
        pos, _, _ = step(sc.obstacles, pos, sc.goals, action_between(pos, want))
        if np.any(pos != want):
            return True
    return False


def test_layout_is_six_columns_by_four_rows(real3):
    assert real3.shape == (4, 6)
    assert real3.obstacles.sum() >= 2
    assert real3.num_agents == 3
    assert real3.name == "real3"


def test_cell_fits_the_agv_footprint(real3):
    from tirl_phys.physics.agv import AgvParams

    agv = AgvParams()
    # the in-place turn sweeps the footprint's circumscribed circle: it must stay inside the cell
    assert np.hypot(agv.half_length, agv.half_width) < real3.cell_size / 2


def test_every_combination_of_individual_shortest_paths_conflicts(real3):
    per_robot = [shortest_paths(real3.obstacles, s, g) for s, g in zip(real3.starts, real3.goals)]
    assert [len(p[0]) - 1 for p in per_robot] == [5, 5, 7]
    combos = list(itertools.product(*per_robot))
    assert len(combos) == 6
    assert all(conflicts(real3, c) for c in combos)


def test_every_robot_is_in_an_unavoidable_pairwise_conflict(real3):
    per_robot = [shortest_paths(real3.obstacles, s, g) for s, g in zip(real3.starts, real3.goals)]

    def always(i, j):
        pair = real3.with_agents(real3.starts[[i, j]], real3.goals[[i, j]])
        return all(conflicts(pair, c) for c in itertools.product(per_robot[i], per_robot[j]))

    pairs = {(i, j) for i, j in itertools.combinations(range(3), 2) if always(i, j)}
    assert pairs == {(0, 1), (0, 2)}  # robots 0 and 1 meet head-on in the door; 2 crosses 0 there
    assert set(itertools.chain(*pairs)) == {0, 1, 2}


def test_optimal_joint_makespan_exceeds_every_individual_distance(real3):
    """Breadth-first search over bounce-free joint moves: the best makespan is 8 > 7 (coordination costs a step)."""
    acts = np.array(list(itertools.product(range(5), repeat=3)))  # [125, 3]
    seen = {real3.starts.tobytes()}
    frontier = real3.starts[None]  # [F, 3, 2]
    goal = real3.goals.tobytes()
    depth = 0
    while goal not in seen:
        P = np.repeat(frontier, len(acts), axis=0)  # [F*125, 3, 2]
        A = np.tile(acts, (len(frontier), 1))  # [F*125, 3]
        res = step_batch(real3.obstacles, P, np.broadcast_to(real3.goals, P.shape), A)
        nxt = res.positions[~res.bounced.any(axis=1)]
        fresh = {}
        for p in nxt:
            k = p.tobytes()
            if k not in seen:
                seen.add(k)
                fresh[k] = p
        assert fresh, "the goal configuration is unreachable"
        frontier = np.array(list(fresh.values()))
        depth += 1
    assert depth == 8
