"""Held-out map families (``tirl_phys.benchmarks.families``) and their eval suites ``maze:`` and ``warehouse:``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.benchmarks.families import (
    family_suite,
    free_components,
    maze_map,
    warehouse_map,
    warehouse_min_side,
)
from tirl_phys.distance import UNREACHABLE, distance_table
from tirl_phys.evaluate import load_suite
from tirl_phys.generate import random_map


def _free_2x2(obstacles: np.ndarray) -> np.ndarray:
    free = ~obstacles
    return free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]


@pytest.mark.parametrize("family, size", [("maze", 21), ("warehouse", 25)])
def test_deterministic_in_the_seed(family, size):
    a = family_suite(family, 5, size, 8, 4)
    b = family_suite(family, 5, size, 8, 4)
    c = family_suite(family, 6, size, 8, 4)
    for x, y in zip(a, b):
        assert np.array_equal(x.obstacles, y.obstacles)
        assert np.array_equal(x.starts, y.starts) and np.array_equal(x.goals, y.goals)
    assert any(not np.array_equal(x.starts, z.starts) for x, z in zip(a, c))
    # the first cases do not depend on how many are drawn
    more = family_suite(family, 5, size, 8, 6)
    assert all(np.array_equal(x.obstacles, y.obstacles) and np.array_equal(x.goals, y.goals) for x, y in zip(a, more))
    assert [s.name for s in a] == [f"{family}-{size}-8#{k}" for k in range(4)]


@pytest.mark.parametrize("family, size, agents", [("maze", 31, 16), ("warehouse", 33, 16), ("maze", 9, 6)])
def test_one_component_and_every_start_reaches_its_goal(family, size, agents):
    for sc in family_suite(family, 1, size, agents, 10):
        assert sc.obstacles.shape == (size, size)
        assert free_components(sc.obstacles) == 1
        cells = [tuple(p) for p in sc.starts] + [tuple(p) for p in sc.goals]
        assert len(set(cells)) == 2 * agents and not any(sc.obstacles[c] for c in cells)
        for s, g in zip(sc.starts, sc.goals):
            assert 0 < distance_table(sc.obstacles, g)[tuple(s)] < UNREACHABLE


def test_maze_corridors_are_one_cell_wide():
    rng = np.random.default_rng(3)
    for loops in (0.0, 0.15, 1.0):
        obst = maze_map(rng, 31, loops)
        assert not _free_2x2(obst).any()  # every 2x2 block holds an (even, even) pillar
        assert obst[::2, ::2].all() and not obst[1::2, 1::2].any()  # pillars walls, cells free
        assert obst[0].all() and obst[-1].all() and obst[:, 0].all() and obst[:, -1].all()
        assert free_components(obst) == 1
        cells = 15 * 15
        openings = int((~obst).sum()) - cells
        if loops == 0.0:
            assert openings == cells - 1  # a perfect maze: a spanning tree of the cells
        else:
            remaining = 2 * 15 * 14 - (cells - 1)
            assert openings == cells - 1 + round(loops * remaining)
    # the training maps do have free 2x2 blocks (the family is structurally different)
    assert _free_2x2(random_map(np.random.default_rng(0), 31, 0.3)).any()


def test_warehouse_is_shelf_blocks_in_a_free_border():
    for seed in range(6):
        obst = warehouse_map(np.random.default_rng(seed), 33)
        border = 2
        assert not obst[:border].any() and not obst[-border:].any()
        assert not obst[:, :border].any() and not obst[:, -border:].any()
        lab_rows = np.flatnonzero(obst.any(axis=1))
        # shelf rows come in pairs (depth 2) separated by exactly one free aisle row
        runs = np.split(lab_rows, np.flatnonzero(np.diff(lab_rows) > 1) + 1)
        assert len(runs) >= 2 and all(len(r) == 2 for r in runs)
        assert all(b[0] - a[-1] == 2 for a, b in zip(runs, runs[1:]))
        # every shelf row has the same blocks, each as long as the others, cross aisles 1-2 cells wide
        row = obst[runs[0][0]]
        assert all(np.array_equal(obst[r], row) for run in runs for r in run)
        cols = np.flatnonzero(row)
        blocks = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
        assert len({len(b) for b in blocks}) == 1 and 3 <= len(blocks[0]) <= 6
        assert all(1 <= b[0] - a[-1] - 1 <= 2 for a, b in zip(blocks, blocks[1:]))
        assert free_components(obst) == 1
    assert warehouse_min_side() == 11
    assert free_components(warehouse_map(np.random.default_rng(0), 11)) == 1


def test_suites_parse_and_filter():
    suite = load_suite("maze:21,31:4,8:0", sizes=[31], agents=[8], cases=3)
    assert [(s.map_size, s.agents, len(s.cases)) for s in suite.settings] == [(31, 8, 3)]
    assert suite.name == "maze:21,31:4,8:0"
    assert len(load_suite("warehouse:15:4:2").settings[0].cases) == 100  # the default case count
    again = load_suite("maze:21,31:4,8:0", sizes=[31], agents=[8], cases=3).settings[0].scenarios
    assert all(np.array_equal(x.starts, y.starts) for x, y in zip(suite.settings[0].scenarios, again))


@pytest.mark.parametrize(
    "spec, message",
    [
        ("maze:31:16", "maze:SIZE:AGENTS:SEED"),
        ("warehouse:33:16:0:1", "warehouse:SIZE:AGENTS:SEED"),
        ("maze:30:16:0", "odd"),
        ("maze:3:1:0", "odd and >= 5"),
        ("warehouse:9:4:0", ">= 11"),
        ("maze:31:x:0", "AGENTS"),
        ("warehouse:33:16:s", "SEED"),
        ("maze:7:20:0", "cannot place agent"),
        ("mazes:31:16:0", "unknown suite"),
    ],
)
def test_bad_spec_is_one_line_and_exit_2(tmp_path, capsys, spec, message):
    code, _, err = run_cli(capsys, "eval", "--solver", "greedy", "--suite", spec, "--cases", "2", "--quiet",
                           "--out", str(tmp_path))  # fmt: skip
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("spec", ["maze:15:4:0", "warehouse:17:4:0"])
def test_eval_cli_smoke(tmp_path, capsys, spec):
    code, out, err = run_cli(capsys, "eval", "--solver", "pibt", "--suite", spec, "--cases", "3", "--quiet",
                             "--out", str(tmp_path))  # fmt: skip
    assert code == 0, err
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["suite"] == spec
    size = int(spec.split(":")[1])
    assert [(r["map_size"], r["agents"], r["cases"]) for r in rep["results"]] == [(size, 4, 3)]
    assert (tmp_path / "report.md").stat().st_size > 0
