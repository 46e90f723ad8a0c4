"""What the controller believes: pose estimators fed by MuJoCo's wheel joints (odometry) or the true pose plus noise.

``Estimator.update(true_pose, wheel_angles)`` runs once per control period; ``pose`` is the estimate
float[N, 3] (x, y, yaw) the controller, the cell mapping and the dependency checks use.

- :class:`Odometry`: the wheel encoders are MuJoCo's wheel hinge angles (what a ``jointpos`` sensor
  reads).  Each increment is scaled by the robot's wheel radius error (a worn or loaded tyre: a
  systematic drift) and gets Gaussian encoder noise proportional to it; the unicycle model integrates
  them (midpoint rule).  Within ``code_radius`` of a cell centre a downward camera reads the floor code
  there (Kiva-style): the estimate is reset to the true pose plus reading noise.  With ``gyro`` on (the
  safety layer turns it on, as it turns on ``calibrate``) the heading increments come from a yaw-rate gyro
  (a MEMS IMU, as on the QR-code + inertial navigation AGVs) instead of the wheels' difference, so a tyre
  error that differs between the two wheels no longer bends the estimated path.
- :class:`GaussianPose`: truth plus i.i.d. noise every period (a generic external localisation).
"""

from __future__ import annotations

import numpy as np

from .control import wrap_angle

#: The yaw-rate gyro (Bosch BMI088, data sheet BST-BMI088-DS001: output noise density 0.014 deg/s/sqrt(Hz)).
#: Its turn-on bias is removed by the standstill (zero-rate) calibration every AGV runs before it moves; the
#: residual bias per robot is drawn with GYRO_BIAS sigma, 0.01 deg/s (36 deg/h, 18x the data sheet's 2 deg/h
#: bias instability: margin for temperature and the calibration's own noise).
GYRO_NOISE_DENSITY = float(np.radians(0.014))  # rad/s/sqrt(Hz)
GYRO_BIAS = float(np.radians(0.01))  # rad/s


class Odometry:
    def __init__(self, start_pose, wheel_radius, track, radius_error, encoder_noise, code_radius, code_noise,
                 cell_size, shape, rng):  # fmt: skip
        self.pose = np.array(start_pose, dtype=np.float64)  # [N, 3]
        # the radius the odometry believes, per wheel: the calibration is off by the tyre's wear / load
        self._r = wheel_radius * (1.0 + np.asarray(radius_error))  # [N, 2]
        self._track = float(track)
        self._noise = float(encoder_noise)
        self._code_r2 = float(code_radius) ** 2
        self._code_noise = code_noise
        self._cell = float(cell_size)
        self._H = int(shape[0])
        self._rng = rng
        self._last = None
        self.corrections = 0
        # the localisation watchdog's inputs (read by tirl_phys.physics.safety) and the odometry calibration
        N = len(self.pose)
        self.nominal_radius = float(wheel_radius)
        self.since_code = np.zeros(N)  # odometry distance (m) since the last floor code
        self.code_read = np.zeros(N, dtype=bool)  # a code read in the last update
        self.calibrate = False  # re-estimate each wheel's radius from code-to-code distances (self_calibrate)
        self.calibrations = np.zeros(N, dtype=np.int64)
        self.gyro = False  # heading increments from a yaw-rate gyro, not the wheels' difference (set by the layer)
        self._gyro_bias = None  # float[N] rad/s, drawn on the gyro's first use (off: the rng is not touched)
        self._last_yaw = None
        self.control_dt = 0.01  # s between updates (the layer sets the executor's)
        self._counts = np.zeros((N, 2))  # encoder counts (rad, as measured) since the last code reading
        self._anchor = self.pose.copy()  # the last code reading

    def update(self, true_pose: np.ndarray, wheel_angles: np.ndarray) -> None:
        """true_pose float[N, 3]; wheel_angles float[N, 2] (left, right hinge angles, rad)."""
        if self._last is None:
            self._last = wheel_angles.copy()
            self._last_yaw = true_pose[:, 2].copy()
            return
        dphi = wheel_angles - self._last  # [N, 2]
        self._last = wheel_angles.copy()
        measured = dphi * self._r  # [N, 2] wheel travel as the robot believes it (m)
        if self._noise > 0:
            measured = measured * (1.0 + self._noise * self._rng.standard_normal(measured.shape))
        self._counts += measured / self._r
        ds = 0.5 * (measured[:, 0] + measured[:, 1])
        self.since_code += np.abs(ds)
        if self.gyro:
            dth = self._gyro_increment(true_pose[:, 2])
        else:
            dth = (measured[:, 1] - measured[:, 0]) / self._track
            self._last_yaw = true_pose[:, 2].copy()
        mid = self.pose[:, 2] + 0.5 * dth
        self.pose[:, 0] += ds * np.cos(mid)
        self.pose[:, 1] += ds * np.sin(mid)
        self.pose[:, 2] = wrap_angle(self.pose[:, 2] + dth)
        # floor codes at the cell centres
        c = self._cell
        fx = true_pose[:, 0] / c - 0.5
        fy = true_pose[:, 1] / c - 0.5
        d2 = ((fx - np.round(fx)) ** 2 + (fy - np.round(fy)) ** 2) * c * c
        seen = np.flatnonzero(d2 < self._code_r2)
        self.code_read[:] = False
        if len(seen):
            sp, sh = self._code_noise
            noise = self._rng.standard_normal((len(seen), 3)) * [sp, sp, sh]
            self.pose[seen] = true_pose[seen] + noise
            self.pose[seen, 2] = wrap_angle(self.pose[seen, 2])
            self.corrections += len(seen)
            self.code_read[seen] = True
            self.since_code[seen] = 0.0
            if self.calibrate:
                self._calibrate(seen)
            self._anchor[seen] = self.pose[seen]
            self._counts[seen] = 0.0

    def _gyro_increment(self, yaw: np.ndarray) -> np.ndarray:
        """The gyro's heading increment float[N] (rad) over the last period: the true turn plus the residual bias
        and the white rate noise integrated over ``control_dt`` (the executor's control period, set by the layer)."""
        n = len(yaw)
        if self._gyro_bias is None:
            self._gyro_bias = GYRO_BIAS * self._rng.standard_normal(n)
        true = wrap_angle(yaw - self._last_yaw)
        self._last_yaw = yaw.copy()
        dt = self.control_dt
        return true + self._gyro_bias * dt + GYRO_NOISE_DENSITY * np.sqrt(dt) * self._rng.standard_normal(n)

    def _calibrate(self, seen: np.ndarray) -> None:
        """Code-to-code odometry calibration: from the previous code reading to this one the robot drove the
        distance s (the readings' displacement along its heading) and turned dth (the readings' headings), so
        its wheels travelled s -/+ dth * track / 2; over the encoder counts that is each wheel's radius.  Only
        segments of at least half a cell count (a robot standing on a code re-reads it every period)."""
        counts = self._counts[seen]  # [S, 2] rad
        if not np.any(np.abs(counts).min(axis=1) * self.nominal_radius > 0.4 * self._cell):
            return  # standing on the code (re-read every period) or a short hop: nothing to learn
        a, b = self._anchor[seen], self.pose[seen]
        th = a[:, 2] + 0.5 * wrap_angle(b[:, 2] - a[:, 2])
        s = (b[:, 0] - a[:, 0]) * np.cos(th) + (b[:, 1] - a[:, 1]) * np.sin(th)  # signed (reverse: < 0)
        dth = wrap_angle(b[:, 2] - a[:, 2])
        travel = np.stack([s - dth * self._track / 2, s + dth * self._track / 2], axis=-1)  # [S, 2] m per wheel
        long = (np.abs(s) > 0.5 * self._cell) & np.all(np.abs(counts) * self.nominal_radius > 0.4 * self._cell, axis=1)
        if not long.any():
            return
        rows = seen[long]
        r_meas = travel[long] / counts[long]
        r0 = self.nominal_radius
        r_meas = np.clip(r_meas, 0.9 * r0, 1.1 * r0)  # a slip or a bad reading cannot move it more than 10%
        self._r[rows] += 0.5 * (r_meas - self._r[rows])  # half-way each segment: 3% learned to < 0.5% in 3 cells
        self.calibrations[rows] += 1


class GaussianPose:
    def __init__(self, start_pose, sigma, rng):
        self.pose = np.array(start_pose, dtype=np.float64)
        self._sigma = np.array([sigma[0], sigma[0], sigma[1]])
        self._rng = rng

    def update(self, true_pose: np.ndarray, wheel_angles: np.ndarray) -> None:
        self.pose = true_pose + self._rng.standard_normal(true_pose.shape) * self._sigma
        self.pose[:, 2] = wrap_angle(self.pose[:, 2])


def make_estimator(fleet, start_pose, agv, scenario):
    """The estimator a fleet asks for, or None for ground truth."""
    if fleet is None or fleet.localisation == "truth":
        return None
    s = fleet.spec
    rng = fleet.rng("sensing")
    if fleet.localisation == "gaussian":
        return GaussianPose(start_pose, s.pose_noise, rng)
    return Odometry(
        start_pose,
        agv.wheel_radius,
        agv.track,
        fleet.wheel_radius_error,
        s.encoder_noise,
        s.code_radius,
        s.code_noise,
        scenario.cell_size,
        scenario.shape,
        rng,
    )
