"""Large warehouses (SIDE >= 100): shelf rows, aisles, a staging highway and pick stations, one free component."""

from __future__ import annotations

import numpy as np

from tirl_phys.benchmarks.families import (
    LARGE_BORDER,
    LARGE_SIDE,
    family_scenario,
    free_components,
    pick_cells,
    warehouse_map,
)
from tirl_phys.benchmarks.specs import resolve_scenario


def test_large_warehouse_layout_and_goals():
    sc = family_scenario("warehouse", 3, 120, 256)
    obst = sc.obstacles
    assert obst.shape == (120, 120) and free_components(obst) == 1
    picks = pick_cells(120)
    assert not obst[picks[:, 0], picks[:, 1]].any()  # pick cells are free ...
    desks = np.where(picks[:, 1] == 1, 0, 119)
    assert obst[picks[:, 0], desks].all()  # ... in front of their station desks on the walls
    assert not obst[LARGE_BORDER - 1, 1:-1].any() and not obst[-LARGE_BORDER, 1:-1].any()  # the highway
    cells = np.concatenate([sc.starts, sc.goals])
    assert len({tuple(c) for c in cells.tolist()}) == 2 * 256 and not obst[cells[:, 0], cells[:, 1]].any()
    at_pick = {tuple(c) for c in picks.tolist()} & {tuple(g) for g in sc.goals.tolist()}
    assert len(at_pick) >= 56  # a quarter of the robots, less the few pick cells random starts took


def test_small_warehouses_unchanged_and_cli_spec():
    """Below LARGE_SIDE the map is the held-out family's, drawn from the same stream as before."""
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    sc = family_scenario("warehouse", rng_a, 33, 16)
    assert np.array_equal(sc.obstacles, warehouse_map(rng_b, 33)) and LARGE_SIDE > 33
    one = resolve_scenario(f"warehouse:{LARGE_SIDE}:300:1#0")
    assert one.shape == (LARGE_SIDE, LARGE_SIDE) and one.num_agents == 300
