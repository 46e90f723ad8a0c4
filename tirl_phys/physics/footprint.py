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


def box_distance(pa: np.ndarray, pb: np.ndarray, half_length: float, half_width: float) -> np.ndarray:
    """Signed distance between equal boxes at poses float[P, 3] each -> float[P] (same as :func:`rectangle_distance`).

    Faster than the general routine: each box's corners are expressed in the other's frame from the
    relative pose; the 4 separating-axis intervals and the vertex-to-box distances both come from those.
    """
    a, b = half_length, half_width
    lx = np.array([a, -a, -a, a])  # corner offsets in a box's own frame
    ly = np.array([b, b, -b, -b])
    cb, sb = np.cos(pb[:, 2]), np.sin(pb[:, 2])
    rx, ry = pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1]
    tx, ty = (cb * rx + sb * ry)[:, None], (cb * ry - sb * rx)[:, None]  # A's centre in B's frame [P, 1]
    dth = pa[:, 2] - pb[:, 2]
    cd, sd = np.cos(dth)[:, None], np.sin(dth)[:, None]
    ax, ay = tx + cd * lx - sd * ly, ty + sd * lx + cd * ly  # A's corners in B's frame [P, 4]
    ux, uy = -(cd * tx + sd * ty), -(cd * ty - sd * tx)  # B's centre in A's frame
    bx, by = ux + cd * lx + sd * ly, uy - sd * lx + cd * ly  # B's corners in A's frame
    depth = np.minimum.reduce(
        [
            np.minimum(ax.max(1), a) - np.maximum(ax.min(1), -a),
            np.minimum(ay.max(1), b) - np.maximum(ay.min(1), -b),
            np.minimum(bx.max(1), a) - np.maximum(bx.min(1), -a),
            np.minimum(by.max(1), b) - np.maximum(by.min(1), -b),
        ]
    )  # smallest separating-axis overlap [P]; > 0 on all 4 axes <=> intersecting
    # disjoint: the closest points include a vertex of one box; vertex-to-box distance in that box's frame
    dx = np.maximum(np.abs(np.concatenate([ax, bx], 1)) - a, 0.0)  # [P, 8]
    dy = np.maximum(np.abs(np.concatenate([ay, by], 1)) - b, 0.0)
    gap = np.sqrt((dx * dx + dy * dy).min(1))
    return np.where(depth > 0, -depth, gap)


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def min_clearance(pose: np.ndarray, half_length: float, half_width: float) -> tuple[float, tuple[int, int]]:
    """Smallest signed distance between any two footprints of pose float[N, 3] -> (metres, (i, j)).

    (inf, (-1, -1)) with fewer than two robots.  Exact: only pairs whose lower bound (centre
    distance minus twice the circumradius) can beat the best upper bound (centre distance minus
    twice the inradius) are measured.
    """
    N = len(pose)
    if N < 2:
        return float("inf"), (-1, -1)
    if N not in _PAIRS:
        _PAIRS[N] = np.triu_indices(N, 1)
    i, j = _PAIRS[N]
    if len(i) > 8:
        d2 = (pose[i, 0] - pose[j, 0]) ** 2 + (pose[i, 1] - pose[j, 1]) ** 2  # [P]
        centre = np.sqrt(d2)
        upper = centre.min() - 2 * min(half_length, half_width)
        cand = np.flatnonzero(centre - 2 * float(np.hypot(half_length, half_width)) <= upper)
        i, j = i[cand], j[cand]
    d = box_distance(pose[i], pose[j], half_length, half_width)
    k = int(np.argmin(d))
    return float(d[k]), (int(i[k]), int(j[k]))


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
