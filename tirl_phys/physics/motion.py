"""Jerk-limited reference profiles from ruckig (community edition, offline API only).

Every motion of the executor is rest-to-rest along one coordinate: a straight one-cell move
(distance = cell size) or an in-place turn (a multiple of pi/2).  One :class:`Profile` per
(distance, limits, minimum duration) is computed with ``Ruckig(1).calculate`` (no control period
and no waypoints, so never the cloud mode) and sampled once on the physics time grid; all robots
of one decision step then share these samples, which is what keeps them in lockstep (a follower
moves with exactly its leader's profile, so their spacing is constant).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory


@dataclass(frozen=True)
class Limits:
    """Kinematic limits of one coordinate: max |velocity|, |acceleration|, |jerk| (units of the coordinate per s^k)."""

    velocity: float
    acceleration: float
    jerk: float

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "jerk"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"motion limit {name} must be positive, got {v!r}")


@dataclass(frozen=True, eq=False)
class Profile:
    """A rest-to-rest profile sampled every ``dt``: pos/vel/acc float[J] at t = 0, dt, ..., (J-1) dt.

    The last sample is at or after ``duration`` and equals the target (at rest).
    """

    distance: float
    duration: float
    dt: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray

    @property
    def num_samples(self) -> int:
        return len(self.pos)


def ruckig_trajectory(distance: float, limits: Limits, minimum_duration: float = 0.0) -> Trajectory:
    """The time-optimal (or stretched to ``minimum_duration``) rest-to-rest trajectory over ``distance``."""
    inp = InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [float(distance)]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [limits.velocity]
    inp.max_acceleration = [limits.acceleration]
    inp.max_jerk = [limits.jerk]
    if minimum_duration > 0:
        inp.minimum_duration = float(minimum_duration)
    traj = Trajectory(1)
    result = Ruckig(1).calculate(inp, traj)  # offline: no dt, no waypoints -> local computation only
    if result != Result.Working:
        raise ValueError(f"ruckig could not plan a move of {distance} with {limits}: {result}")
    return traj


def min_duration(distance: float, limits: Limits) -> float:
    """Time-optimal duration of a rest-to-rest move over ``distance`` (s); 0 for no move."""
    if distance == 0:
        return 0.0
    return _min_duration(abs(float(distance)), limits)


# Cache sizes: a realistic fleet gives every robot its own scaled limits, so a fleet of N robots asks for
# about 4 N distinct profiles (cell moves, merged runs, turns); 256 entries thrashed at 256 robots (739
# ruckig samplings of ~300 points each, 7% of a run).  A profile of a few hundred samples is ~10 kB.
PROFILE_CACHE = 8192


@lru_cache(maxsize=PROFILE_CACHE)
def _min_duration(distance: float, limits: Limits) -> float:
    return float(ruckig_trajectory(distance, limits).duration)


@lru_cache(maxsize=PROFILE_CACHE)
def profile(distance: float, limits: Limits, duration: float, dt: float) -> Profile:
    """``distance`` covered in exactly ``duration`` (>= the minimum), sampled every ``dt`` (cached)."""
    J = int(np.ceil(duration / dt - 1e-9)) + 1
    t = np.arange(J) * dt
    if distance == 0:
        z = np.zeros(J)
        return Profile(0.0, float(duration), dt, z, z, z)
    traj = ruckig_trajectory(distance, limits, minimum_duration=duration)
    pos, vel, acc = sample_trajectory(traj, np.minimum(t, traj.duration))
    pos[-1], vel[-1], acc[-1] = distance, 0.0, 0.0  # exact target at rest (sampling may end at duration exactly)
    for a in (pos, vel, acc):
        a.setflags(write=False)
    return Profile(float(distance), float(traj.duration), dt, pos, vel, acc)


def sample_trajectory(traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A one-dof ruckig trajectory at times t float[J] (0 <= t <= duration) -> (pos, vel, acc) float[J] each.

    The same numbers as ``traj.at_time`` sample by sample (ruckig's own evaluation: the phase by binary search
    in the cumulative phase durations, then its integrate(t, p0, v0, a0, j) polynomial, past the last phase the
    final state at constant acceleration), in numpy instead of one Python call per sample: a profile of a few
    hundred samples took ~5 ms, and a realistic fleet of N robots asks for ~4 N profiles.  Times at or past
    the end, and a trajectory of another shape (a brake phase, several sections), are sampled by ``at_time``."""
    profiles = traj.profiles
    pr = profiles[0][0] if len(profiles) == 1 and len(profiles[0]) == 1 else None
    if pr is None or pr.brake.duration != 0.0 or len(pr.t) != 7:
        samples = np.array([np.concatenate(traj.at_time(float(tk))) for tk in t])  # [J, 3]
        return samples[:, 0].copy(), samples[:, 1].copy(), samples[:, 2].copy()
    t_sum = np.cumsum(np.array(pr.t))  # [7] phase ends (ruckig's t_sum: a running sum, as cumsum)
    P, V, A, Jk = (np.array(x, dtype=np.float64) for x in (pr.p, pr.v, pr.a, pr.j))
    idx = np.searchsorted(t_sum, t, side="right")  # [J] phase of each time (std::upper_bound)
    past = idx >= 7
    k = np.minimum(idx, 6)
    td = np.where(idx > 0, t - t_sum[np.maximum(idx - 1, 0)], t)
    td = np.where(past, t - t_sum[-1], td)
    p0, v0 = np.where(past, pr.pf, P[k]), np.where(past, pr.vf, V[k])
    a0, j = np.where(past, pr.af, A[k]), np.where(past, 0.0, Jk[k])
    pos = p0 + td * (v0 + td * (a0 / 2 + td * j / 6))
    vel = v0 + td * (a0 + td * j / 2)
    acc = a0 + td * j
    for k in np.flatnonzero(t >= traj.duration):  # at the end ruckig returns its own final state (the last sample)
        pos[k], vel[k], acc[k] = (float(x[0]) for x in traj.at_time(float(t[k])))
    return pos, vel, acc


def lockstep_duration(distances: np.ndarray, limits: Limits) -> float:
    """The shared duration of a phase: the slowest of the distinct moves (robots that do not move: 0)."""
    d = np.unique(np.abs(np.asarray(distances, dtype=np.float64)))
    return max((min_duration(float(x), limits) for x in d if x > 0), default=0.0)
