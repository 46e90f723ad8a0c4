"""Windowed LNS (tirl_phys.lifelong.lns): the space-time A*, the LNS's invariants, the solver's runs."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from tirl_phys.distance import distance_table
from tirl_phys.errors import InputError
from tirl_phys.experts.pibt import neighbour_table
from tirl_phys.lifelong import load_problem, make_solver, read_lorr, run_lifelong
from tirl_phys.lifelong.lns import LnsSolver, WindowSearch, window_astar, window_cost

LORR = Path(__file__).resolve().parents[1] / "assets" / "lorr"


def _line(width: int):
    free = np.ones((1, width), dtype=bool)
    return neighbour_table(free)


def _dist(obst: np.ndarray, goal) -> list[int]:
    return distance_table(obst, goal).ravel().tolist()


def test_window_cost_is_first_arrival_or_window_plus_distance_left():
    dist = [3, 2, 1, 0]
    assert window_cost([0, 1, 2, 3, 3], 3, dist) == 3
    assert window_cost([0, 1, 3, 2, 2], 3, dist) == 2  # first arrival counts, leaving afterwards is free
    assert window_cost([0, 0, 1], 3, dist) == 2 + 2  # W = 2, two cells still to go


def test_astar_free_corridor_is_the_shortest_path():
    nbrs = _line(5)
    obst = np.zeros((1, 5), dtype=bool)
    occ = [{} for _ in range(5)]
    path, cost = window_astar(0, 3, _dist(obst, (0, 3)), 4, occ, [], nbrs)
    assert path == [0, 1, 2, 3, 3] and cost == 3


def test_astar_waits_for_a_robot_crossing_and_never_swaps():
    # 1x5 corridor; robot 1 walks 2 -> 4 right in front of us: we may follow it (legal), never meet it head on
    nbrs = _line(5)
    obst = np.zeros((1, 5), dtype=bool)
    other = [2, 3, 4, 4, 4]
    occ = [{c: 1} for c in other]
    paths = [None, other]
    path, cost = window_astar(0, 4, _dist(obst, (0, 4)), 4, occ, paths, nbrs)
    assert path[:3] == [0, 1, 2]  # follows into the cells it vacates
    for t in range(4):
        assert path[t + 1] != other[t + 1]  # no vertex conflict
        assert not (path[t] == other[t + 1] and path[t + 1] == other[t])  # no swap
    assert cost == 4 + 1  # the goal is held till the end: W + one cell left
    # head on: robot 1 comes 3 -> 2 -> 1 -> 0; there is no way past in a corridor, so we must back off
    other = [3, 2, 1, 0, 0]
    occ = [{c: 1} for c in other]
    path, _ = window_astar(1, 4, _dist(obst, (0, 4)), 4, occ, [None, other], nbrs)
    assert path is None  # pushed into the dead end at 0: the robot there at t = 3 leaves us no cell


def test_astar_arrives_only_when_the_goal_stays_free():
    nbrs = _line(4)
    obst = np.zeros((1, 4), dtype=bool)
    # robot 1 crosses our goal cell 2 at t = 3 (from 3): arriving at t = 2 and waiting would collide
    other = [3, 3, 3, 2, 1]
    occ = [{c: 1} for c in other]
    path, cost = window_astar(0, 2, _dist(obst, (0, 2)), 4, occ, [None, other], nbrs)
    assert path is not None
    for t in range(4):
        assert path[t + 1] != other[t + 1]
    assert cost == 4 + abs(path[-1] - 2)  # no arrival it could keep


def _conflict_free(paths) -> bool:
    T = len(paths[0])
    for t in range(T):
        if len({p[t] for p in paths}) != len(paths):
            return False
    for t in range(T - 1):
        here = {p[t]: i for i, p in enumerate(paths)}
        for i, p in enumerate(paths):
            j = here.get(p[t + 1])
            if j is not None and j != i and paths[j][t + 1] == p[t]:
                return False
    return True


def test_lns_never_raises_the_cost_and_keeps_the_plan_conflict_free():
    p = load_problem("pogema-lifelong:12:24:3:0.2")
    obst = p.obstacles
    W = obst.shape[1]
    nbrs = neighbour_table(~obst)
    cur = [int(r) * W + int(c) for r, c in p.starts]
    goals_rc = [t.errands[0] for t in p.stream.tasks[: len(cur)]]
    goals = [r * W + c for r, c in goals_rc]
    dists = [_dist(obst, g) for g in goals_rc]
    window = 6
    paths = [[c] * (window + 1) for c in cur]  # everyone waits: valid, and as bad as it gets
    s = WindowSearch(paths, cur, goals, dists, nbrs, W, fixed=set())
    before = sum(s.costs)
    s.run(150, random.Random(0), 6)
    assert s.improved > 0 and sum(s.costs) < before
    assert s.costs == [window_cost(q, g, d) for q, g, d in zip(paths, goals, dists)]
    assert all(c >= b for c, b in zip(s.costs, s.bound))  # the BFS distance is a lower bound
    assert all(q[0] == c for q, c in zip(paths, cur)) and _conflict_free(paths)
    occ = [{} for _ in range(window + 1)]
    for i, q in enumerate(paths):
        for t, c in enumerate(q):
            occ[t][c] = i
    assert occ == s.occ  # the reservations are exactly the plan's


def test_fixed_robots_keep_their_paths():
    p = load_problem("pogema-lifelong:12:16:4:0.1")
    obst = p.obstacles
    W = obst.shape[1]
    cur = [int(r) * W + int(c) for r, c in p.starts]
    goals_rc = [t.errands[0] for t in p.stream.tasks[: len(cur)]]
    paths = [[c] * 5 for c in cur]
    s = WindowSearch(paths, cur, [r * W + c for r, c in goals_rc], [_dist(obst, g) for g in goals_rc],
                     neighbour_table(~obst), W, fixed={0, 3})  # fmt: skip
    s.run(100, random.Random(1), 5)
    assert paths[0] == [cur[0]] * 5 and paths[3] == [cur[3]] * 5


def test_lns_on_pogema_is_valid_deterministic_and_beats_pibt():
    p = load_problem("pogema-lifelong:17:48:2:0.2")
    runs = [run_lifelong(p, make_solver("lns:6:40", seed=2), 64) for _ in range(2)]
    pibt = run_lifelong(p, make_solver("pibt", seed=2), 64)
    assert runs[0].bounces == 0  # every step valid under the rules
    assert runs[0].errands_finished == runs[1].errands_finished  # a fixed iteration count, not a clock
    assert np.array_equal(runs[0].waits, runs[1].waits)
    assert runs[0].extra["replans"] == 64 and runs[0].extra["improved"] > 0
    assert runs[0].errands_finished >= pibt.errands_finished


def test_lns_runs_a_lorr_problem_with_delays():
    p = read_lorr(LORR / "2026" / "maze.domain" / "maze-example_40.json")
    r = run_lifelong(p, make_solver("lns:6:20"), 40)
    assert r.bounces == 0 and r.errands_finished > 0 and r.held.sum() > 0  # held robots wait, nobody bounces


def test_lacam_started_windows_are_valid_and_counted():
    p = load_problem("pogema-lifelong:14:24:6:0.15")
    r = run_lifelong(p, make_solver("lacam-lns:6:20", seed=1), 24)
    assert r.bounces == 0 and r.solver == "lacam-lns:6:20"
    assert r.extra["replans"] == 24 and 0 < r.extra["lacam_starts"] <= 24


def test_lns_specs():
    s = make_solver("lns")
    assert isinstance(s, LnsSolver) and s.name == "lns:8:200" and not s.lacam
    assert make_solver("lns:5:30").name == "lns:5:30"
    assert make_solver("lacam-lns").lacam and make_solver("lacam-lns:4:9").name == "lacam-lns:4:9"
    for bad in ("lns:5", "lns:a:b", "lns:0:10", "lns:4:-1", "lacam-lns:1"):
        with pytest.raises(InputError):
            make_solver(bad)


def test_cli_lifelong_with_lns_writes_the_report(tmp_path):
    import json

    from tirl_phys.cli import main

    out = tmp_path / "lns"
    assert (
        main(["lifelong", "pogema-lifelong:12:8:1:0.1", "--solver", "lns:4:10", "--steps", "20", "--out", str(out)])
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    assert rep["solver"] == "lns:4:10" and rep["steps"] == 20 and rep["bounces"] == 0
