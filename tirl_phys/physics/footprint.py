"""Robot footprints in the plane: corners, exact rectangle-rectangle distances, minimum clearance.

Every AGV is a box of the same height standing on the floor, so the 3-D distance between two
robot bodies equals the 2-D distance between their footprint rectangles; computing it here in
numpy is exact and much cheaper than a MuJoCo distance query per robot pair.
"""

from __future__ import annotations

import numpy as np


def corners(pose: np.ndarray, half_length: float, half_width: float) -> np.ndarray:
    """pose float[..., 3] (x, y, yaw) -> footprint corners float[..., 4, 2] (counter-clockwise)."""
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * [half_length, half_width]  # [4, 2]
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # [..., 2, 2]
    return pose[..., None, :2] + np.einsum("...ij,kj->...ki", rot, local)


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points p to segments ab (broadcast float[..., 2] each) -> float[...]."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def rectangle_distance(ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Signed distance between rectangles given by corners float[P, 4, 2] each -> float[P].

    Positive: the gap between them; negative: minus the smallest overlap along a separating-axis
    candidate (a penetration depth).
    """
    # separating-axis test over the 2 + 2 edge normals
    axes = np.concatenate([ca[:, 1:3] - ca[:, 0:2], cb[:, 1:3] - cb[:, 0:2]], axis=1)  # [P, 4, 2]
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    pa = np.einsum("pkd,pad->pka", axes, ca)  # [P, 4 axes, 4 corners]
    pb = np.einsum("pkd,pbd->pkb", axes, cb)
    overlap = np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1))  # [P, 4]
    depth = overlap.min(-1)  # > 0 on every axis <=> intersecting
    # disjoint convex polygons: the distance is attained between a vertex of one and an edge of the other
    ea, eb = np.roll(ca, -1, axis=1), np.roll(cb, -1, axis=1)
    d1 = _point_segment(ca[:, :, None], cb[:, None], eb[:, None]).min(axis=(1, 2))  # [P]
    d2 = _point_segment(cb[:, :, None], ca[:, None], ea[:, None]).min(axis=(1, 2))
    return np.where(depth > 0, -depth, np.minimum(d1, d2))


def min_clearance(pose: np.ndarray, half_length: float, half_width: float) -> tuple[float, tuple[int, int]]:
    """Smallest signed distance between any two footprints of pose float[N, 3] -> (metres, (i, j)).

    (inf, (-1, -1)) with fewer than two robots.  Exact: only pairs whose lower bound (centre
    distance minus twice the circumradius) can beat the best upper bound (centre distance minus
    twice the inradius) are measured.
    """
    N = len(pose)
    if N < 2:
        return float("inf"), (-1, -1)
    i, j = np.triu_indices(N, 1)
    centre = np.linalg.norm(pose[i, :2] - pose[j, :2], axis=-1)  # [P]
    r_out = float(np.hypot(half_length, half_width))
    r_in = float(min(half_length, half_width))
    upper = centre.min() - 2 * r_in
    cand = np.flatnonzero(centre - 2 * r_out <= upper)
    cs = corners(pose, half_length, half_width)  # [N, 4, 2]
    d = rectangle_distance(cs[i[cand]], cs[j[cand]])
    k = int(np.argmin(d))
    return float(d[k]), (int(i[cand[k]]), int(j[cand[k]]))


def perpendicular_follow_clearance(half_length: float, half_width: float, cell: float) -> float:
    """Smallest signed gap when a follower enters the cell its leader leaves at a right angle.

    Both translate with the same synchronized profile after the leader has turned: at travel s the
    follower's front is at s - c + a along x, the leader's side at s - a along y, so the gap is
    closest at mid-step; with g = c - 2 (a + b) it is g / sqrt(2) (corner to corner) when g >= 0, and
    a penetration of -g / 2 otherwise.  The 2x2 rotation cycle is four such pairs.
    """
    g = cell - 2.0 * (half_length + half_width)
    return g / np.sqrt(2.0) if g >= 0 else g / 2.0


def turn_margin(half_length: float, half_width: float, cell: float) -> float:
    """Distance from the circle an in-place turn sweeps to the cell border (m; negative: it leaves the cell)."""
    return cell / 2.0 - float(np.hypot(half_length, half_width))
