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


def tracking_errors(pose: np.ndarray, ref: np.ndarray, cos_sin: tuple | None = None) -> tuple[np.ndarray, ...]:
    """pose, ref float[N, 3] (x, y, yaw) -> (along, cross, heading) errors float[N] each, in the robot frame.

    ``cos_sin``: cos and sin of ``pose``'s yaw when the caller has them (the monitor computed them)."""
    dx = ref[:, 0] - pose[:, 0]  # [N]
    dy = ref[:, 1] - pose[:, 1]
    c, s = cos_sin if cos_sin is not None else (np.cos(pose[:, 2]), np.sin(pose[:, 2]))
    ex = c * dx + s * dy
    ey = -s * dx + c * dy
    eth = wrap_angle(ref[:, 2] - pose[:, 2])
    return ex, ey, eth


def _tracking_law(pose: np.ndarray, ref: np.ndarray, ref_vel: np.ndarray, gains: Gains,
                  cos_sin: tuple | None = None,
                  errors: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(v, omega) float[N] each: the tracking law of :func:`body_command`; ``errors``: the caller's
    ``tracking_errors(pose, ref, cos_sin)`` when it has them."""
    ex, ey, eth = tracking_errors(pose, ref, cos_sin) if errors is None else errors
    v_r, w_r = ref_vel[:, 0], ref_vel[:, 1]
    v = v_r * np.cos(eth) + gains.k_along * ex
    w = w_r + gains.k_cross * v_r * ey + gains.k_heading * np.sin(eth)
    return v, w


def _wheels(v: np.ndarray, w: np.ndarray, wheel_radius: float, track: float, max_speed: float) -> np.ndarray:
    """Wheel angular speeds float[N, 2] (left, right) of body speeds v, omega float[N]; see :func:`wheel_speeds`."""
    half = track / 2
    wheels = np.empty((len(v), 2))
    left, right = wheels[:, 0], wheels[:, 1]
    np.divide(v - w * half, wheel_radius, out=left)
    np.divide(v + w * half, wheel_radius, out=right)
    peak = np.maximum(np.abs(left), np.abs(right))  # [N]
    if peak.max(initial=0.0) > max_speed:  # else every scale is 1.0 (x * 1.0 == x)
        wheels *= np.where(peak > max_speed, max_speed / np.maximum(peak, 1e-12), 1.0)[:, None]
    return wheels


def body_command(pose: np.ndarray, ref: np.ndarray, ref_vel: np.ndarray, gains: Gains) -> np.ndarray:
    """Body velocity commands float[N, 2] (v m/s, omega rad/s) from pose/ref float[N, 3] and ref_vel float[N, 2]."""
    return np.stack(_tracking_law(pose, ref, ref_vel, gains), axis=-1)


def wheel_command(pose: np.ndarray, ref: np.ndarray, ref_vel: np.ndarray, gains: Gains, wheel_radius: float,
                  track: float, max_speed: float, cos_sin: tuple | None = None,
                  errors: tuple | None = None) -> np.ndarray:  # fmt: skip
    """``wheel_speeds(body_command(pose, ref, ref_vel, gains), ...)`` without the stacking in between (the same
    numbers): the executor's per-control-period hot path.  ``cos_sin``: see :func:`tracking_errors`; ``errors``:
    its result, when the caller computed it already."""
    return _wheels(*_tracking_law(pose, ref, ref_vel, gains, cos_sin, errors), wheel_radius, track, max_speed)


def wheel_speeds(cmd: np.ndarray, wheel_radius: float, track: float, max_speed: float) -> np.ndarray:
    """Body commands float[N, 2] (v, omega) -> wheel angular speeds float[N, 2] (left, right), rad/s.

    When a wheel would exceed ``max_speed`` both are scaled down together, so the path curvature is kept.
    """
    return _wheels(cmd[:, 0], cmd[:, 1], wheel_radius, track, max_speed)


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
