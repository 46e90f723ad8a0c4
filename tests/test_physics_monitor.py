"""The safety monitor's hashed pair search equals the all-pairs search it replaced (same pairs, value, argmin)."""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.physics.footprint import min_clearance
from tirl_phys.physics.monitor import EXACT_BELOW, Monitor, near_pairs
from tirl_phys.scenario import Scenario

HL, HW = 0.12, 0.10


def _scenario(side: int, n: int) -> Scenario:
    cells = np.stack(np.divmod(np.arange(2 * n), side), -1)
    return Scenario(np.zeros((side, side), dtype=bool), cells[:n], cells[n:], 0.5, "open")


@pytest.mark.parametrize("seed", range(6))
def test_near_pairs_holds_every_pair_closer_than_the_bucket(seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 6, (int(rng.integers(2, 120)), 2))
    h = float(rng.uniform(0.2, 1.5))
    i, j = near_pairs(xy, h)
    assert np.all(i < j) and len(np.unique(i * len(xy) + j)) == len(i)
    assert np.all(np.diff(i * len(xy) + j) > 0)  # lexicographic, like np.triu_indices
    ti, tj = np.triu_indices(len(xy), 1)
    close = np.hypot(*(xy[ti] - xy[tj]).T) < h
    got = set(zip(i.tolist(), j.tolist()))
    assert set(zip(ti[close].tolist(), tj[close].tolist())) <= got
    # and nothing two buckets away
    b = np.floor(xy / h).astype(int)
    assert np.all(np.abs(b[i] - b[j]).max(1) <= 1)


@pytest.mark.parametrize("upto", [0, 64])  # the hash (every fleet hashed) and the all-pairs list
@pytest.mark.parametrize("spread", [0.4, 1.0, 3.0, 12.0])
def test_sampled_clearance_is_the_all_pairs_minimum(spread, upto, monkeypatch):
    """exact=True (a sample) gives min_clearance's value and pair, crowded or far apart (the hash widens)."""
    monkeypatch.setattr("tirl_phys.physics.monitor.ALL_PAIRS_UPTO", upto)
    rng = np.random.default_rng(int(spread * 10))
    n = 40
    sc = _scenario(30, n)
    for _ in range(20):
        pose = np.concatenate([rng.uniform(0, spread, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1))], 1)
        mon = Monitor(sc, HL, HW, 0.04, 0.16)
        mon.physics_step(pose, exact=True)
        got = mon.take()
        want = min_clearance(pose, HL, HW)
        assert (got["clearance"], got["pair"]) == want


@pytest.mark.parametrize("upto", [0, 64])
def test_exact_band_between_samples(upto, monkeypatch):
    """Between samples a pair inside the exact band is measured at once; one outside it is not recorded."""
    monkeypatch.setattr("tirl_phys.physics.monitor.ALL_PAIRS_UPTO", upto)
    sc = _scenario(30, 3)
    mon = Monitor(sc, HL, HW, 0.04, 0.16)
    far = np.array([[1.0, 1.0, 0.0], [5.0, 1.0, 0.0], [9.0, 1.0, 0.0]])
    mon.physics_step(far)
    assert mon.take()["clearance"] == np.inf
    gap = 0.01  # 1 cm between the first two footprints (< EXACT_BELOW)
    near = far.copy()
    near[1, 0] = 1.0 + 2 * HL + gap
    mon.reset()
    mon.physics_step(near)
    got = mon.take()
    assert got["pair"] == (0, 1) and got["clearance"] == pytest.approx(gap, abs=1e-12) and gap < EXACT_BELOW


@pytest.mark.parametrize("seed", range(4))
def test_sampled_obstacle_clearance_is_the_unpruned_minimum(seed):
    rng = np.random.default_rng(seed)
    obstacles = rng.random((12, 12)) < 0.3
    obstacles[0, :2] = False  # the one robot's start and goal
    sc = Scenario(obstacles, np.array([[0, 0]]), np.array([[0, 1]]), 0.5, "walls")
    mon = Monitor(sc, HL, HW, 0.04, 0.16)
    for _ in range(20):
        pose = np.concatenate([rng.uniform(-0.2, 6.2, (30, 2)), rng.uniform(-np.pi, np.pi, (30, 1))], 1)
        assert mon.obstacle_clearance(pose) == mon.obstacle_clearance(pose, below=1e9)
