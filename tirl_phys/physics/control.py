"""Tracking controller for differential-drive robots: pure functions over all robots at once.

Errors are expressed in each robot's own frame (along-track ``ex``, cross-track ``ey``) plus the
heading error ``eth``; the command is the reference's feed-forward (v_r, omega_r) plus feedback
(after Kanayama et al. 1990, with the heading term not scaled by v_r so in-place turns and holds
are also corrected):

    v     = v_r cos(eth) + k_along ex
    omega = omega_r + k_cross v_r ey + k_heading sin(eth)

Cross-track error cannot be removed while standing (non-holonomic); it is removed by the next move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Gains:
    """Feedback gains: k_along (1/s), k_cross (1/m^2), k_heading (1/s)."""

    k_along: float = 5.0
    k_cross: float = 50.0
    k_heading: float = 8.0


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def yaw_from_quat(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions float[..., 4] (w, x, y, z) -> yaw float[...] about +z."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tracking_errors(pose: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pose, ref float[N, 3] (x, y, yaw) -> (along, cross, heading) errors float[N] each, in the robot frame."""
    dx = ref[:, 0] - pose[:, 0]  # [N]
    dy = ref[:, 1] - pose[:, 1]
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    ex = c * dx + s * dy
    ey = -s * dx + c * dy
    eth = wrap_angle(ref[:, 2] - pose[:, 2])
    return ex, ey, eth


def body_command(pose: np.ndarray, ref: np.ndarray, ref_vel: np.ndarray, gains: Gains) -> np.ndarray:
    """Body velocity commands float[N, 2] (v m/s, omega rad/s) from pose/ref float[N, 3] and ref_vel float[N, 2]."""
    ex, ey, eth = tracking_errors(pose, ref)
    v_r, w_r = ref_vel[:, 0], ref_vel[:, 1]
    v = v_r * np.cos(eth) + gains.k_along * ex
    w = w_r + gains.k_cross * v_r * ey + gains.k_heading * np.sin(eth)
    return np.stack([v, w], axis=-1)


def wheel_command(pose: np.ndarray, ref: np.ndarray, ref_vel: np.ndarray, gains: Gains, wheel_radius: float,
                  track: float, max_speed: float, cos_sin: tuple | None = None) -> np.ndarray:  # fmt: skip
    """``wheel_speeds(body_command(pose, ref, ref_vel, gains), ...)`` in one pass, value for value (the same
    operations in the same order), with fewer numpy calls: the executor's per-control-period hot path.
    ``cos_sin``: cos and sin of ``pose``'s yaw when the caller has them (the monitor computed them)."""
    yaw = pose[:, 2]
    c, s = cos_sin if cos_sin is not None else (np.cos(yaw), np.sin(yaw))
    dx = ref[:, 0] - pose[:, 0]  # [N]
    dy = ref[:, 1] - pose[:, 1]
    ex = c * dx + s * dy
    ey = -s * dx + c * dy
    eth = (ref[:, 2] - yaw + np.pi) % (2 * np.pi) - np.pi  # wrap_angle
    v_r, w_r = ref_vel[:, 0], ref_vel[:, 1]
    v = v_r * np.cos(eth) + gains.k_along * ex
    w = w_r + gains.k_cross * v_r * ey + gains.k_heading * np.sin(eth)
    half = track / 2
    wheels = np.empty((len(v), 2))
    left, right = wheels[:, 0], wheels[:, 1]
    np.divide(v - w * half, wheel_radius, out=left)
    np.divide(v + w * half, wheel_radius, out=right)
    peak = np.maximum(np.abs(left), np.abs(right))  # [N]
    if peak.max() > max_speed:  # else every scale is 1.0 (x * 1.0 == x)
        wheels *= np.where(peak > max_speed, max_speed / np.maximum(peak, 1e-12), 1.0)[:, None]
    return wheels


def wheel_speeds(cmd: np.ndarray, wheel_radius: float, track: float, max_speed: float) -> np.ndarray:
    """Body commands float[N, 2] (v, omega) -> wheel angular speeds float[N, 2] (left, right), rad/s.

    When a wheel would exceed ``max_speed`` both are scaled down together, so the path curvature is kept.
    """
    v, w = cmd[:, 0], cmd[:, 1]
    half = track / 2
    wheels = np.stack([(v - w * half) / wheel_radius, (v + w * half) / wheel_radius], axis=-1)  # [N, 2]
    peak = np.abs(wheels).max(axis=1, keepdims=True)  # [N, 1]
    scale = np.where(peak > max_speed, max_speed / np.maximum(peak, 1e-12), 1.0)
    return wheels * scale


def predict_pose(pose: np.ndarray, pending: np.ndarray, lag: np.ndarray, wheel_radius: float, track: float,
                 dt: float) -> np.ndarray:  # fmt: skip
    """Where each robot will be when its next command takes effect (a Smith predictor over the actuation delay).

    pose float[N, 3]: the estimate now; pending float[L, N, 2]: the wheel commands (rad/s) of the last L control
    periods, oldest first; lag int[N] (<= L): robot i's nominal delay in control periods, so its last lag[i]
    commands are still on their way to the servos and are integrated (unicycle, midpoint rule) from ``pose``.
    """
    out = np.array(pose, dtype=np.float64)
    L = pending.shape[0]
    live = np.asarray(lag)[None, :] > (L - 1 - np.arange(L))[:, None]  # [L, N] still pending
    if not live.any():
        return out
    v = 0.5 * wheel_radius * (pending[..., 0] + pending[..., 1]) * live  # [L, N]
    om = wheel_radius * (pending[..., 1] - pending[..., 0]) / track * live
    turned = np.cumsum(om, axis=0) * dt  # [L, N] heading change after each pending command
    mid = out[None, :, 2] + turned - 0.5 * om * dt  # midpoint heading of each command
    out[:, 0] += (v * np.cos(mid)).sum(axis=0) * dt
    out[:, 1] += (v * np.sin(mid)).sum(axis=0) * dt
    out[:, 2] = wrap_angle(out[:, 2] + turned[-1])
    return out
