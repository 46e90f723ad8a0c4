"""Shortest-path distance tables: the ONE BFS of the project.

The grid backend's heuristic channels and the experts' per-goal policies both
read these tables.  BFS over free 4-neighbour cells runs in scipy's compiled
csgraph code; tables are cached per (map, goal) because every env reset and
every planner call asks for the same few goals again.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

UNREACHABLE = np.iinfo(np.int32).max  # distance of cells cut off from the goal (and obstacles)


def map_key(obstacles: np.ndarray) -> bytes:
    """A stable hash of a map (shape + content)."""
    obstacles = np.ascontiguousarray(obstacles, dtype=bool)
    h = hashlib.blake2b(digest_size=16)
    h.update(np.asarray(obstacles.shape, dtype=np.int64).tobytes())
    h.update(np.packbits(obstacles).tobytes())
    return h.digest()


def grid_graph(obstacles: np.ndarray) -> csr_matrix:
    """Unit-weight 4-neighbour graph over the free cells (indexed r * W + c)."""
    obstacles = np.asarray(obstacles, dtype=bool)
    H, W = obstacles.shape
    free = ~obstacles
    idx = np.arange(H * W).reshape(H, W)
    rows, cols = [], []
    # right neighbours
    m = free[:, :-1] & free[:, 1:]
    rows.append(idx[:, :-1][m])
    cols.append(idx[:, 1:][m])
    # down neighbours
    m = free[:-1, :] & free[1:, :]
    rows.append(idx[:-1, :][m])
    cols.append(idx[1:, :][m])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    data = np.ones(2 * len(r), dtype=np.float64)
    return csr_matrix((data, (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(H * W, H * W))


class DistanceCache:
    """LRU cache of BFS distance tables keyed by (map hash, goal cell), bounded in bytes.

    The bound is in bytes, not tables: 20k tables are 128 MB at 40x40 but 0.5 GB at 80x80, per process.
    """

    def __init__(self, max_bytes: int = 128 * 2**20) -> None:
        self.max_bytes = max_bytes
        self._bytes = 0
        self._tables: OrderedDict[tuple[bytes, int], np.ndarray] = OrderedDict()
        self._graphs: OrderedDict[bytes, csr_matrix] = OrderedDict()

    def _graph(self, key: bytes, obstacles: np.ndarray) -> csr_matrix:
        g = self._graphs.get(key)
        if g is None:
            g = grid_graph(obstacles)
            self._graphs[key] = g
            if len(self._graphs) > 256:
                self._graphs.popitem(last=False)
        return g

    def tables(self, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Distance to each goal: int32[G, H, W]; obstacles and cut-off cells are UNREACHABLE."""
        obstacles = np.asarray(obstacles, dtype=bool)
        goals = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
        H, W = obstacles.shape
        key = map_key(obstacles)
        flat = goals[:, 0] * W + goals[:, 1]
        out = np.empty((len(goals), H, W), dtype=np.int32)
        missing = []
        for k, g in enumerate(flat.tolist()):
            t = self._tables.get((key, g))
            if t is None:
                missing.append(k)
            else:
                self._tables.move_to_end((key, g))
                out[k] = t
        if missing:
            sources = np.unique(flat[missing])
            d = shortest_path(self._graph(key, obstacles), method="D", unweighted=True, indices=sources)
            d = np.where(np.isinf(d), UNREACHABLE, d).astype(np.int32).reshape(len(sources), H, W)
            d[:, obstacles] = UNREACHABLE
            for s, tab in zip(sources.tolist(), d):
                tab.setflags(write=False)
                self._tables[(key, s)] = tab
                self._bytes += tab.nbytes
            for k in missing:  # before eviction: this call's own tables must not be evicted first
                out[k] = self._tables[(key, int(flat[k]))]
            while self._bytes > self.max_bytes and len(self._tables) > 1:
                _, old = self._tables.popitem(last=False)
                self._bytes -= old.nbytes
        return out


_DEFAULT = DistanceCache()


def distance_tables(obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """BFS distance from every cell to each goal, int32[G, H, W] (shared cache)."""
    return _DEFAULT.tables(obstacles, goals)


def distance_table(obstacles: np.ndarray, goal) -> np.ndarray:
    """BFS distance from every cell to one goal, int32[H, W]."""
    return distance_tables(obstacles, np.asarray(goal).reshape(1, 2))[0]
