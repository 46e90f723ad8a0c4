"""Motion references (ruckig), the tracking controller's maths, footprint geometry and executor settings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tirl_phys.errors import InputError
from tirl_phys.physics.control import Gains, body_command, tracking_errors, wheel_speeds, wrap_angle, yaw_from_quat
from tirl_phys.physics.executor import ExecutorConfig
from tirl_phys.physics.footprint import (
    box_distance,
    corners,
    min_clearance,
    perpendicular_follow_clearance,
    rectangle_distance,
    turn_margin,
)
from tirl_phys.physics.motion import Limits, lockstep_duration, min_duration, profile

LIN = Limits(0.5, 1.0, 5.0)
ANG = Limits(1.5, 3.0, 15.0)


@pytest.mark.parametrize("distance,limits", [(0.5, LIN), (1.0, LIN), (math.pi / 2, ANG), (math.pi, ANG)])
def test_profile_is_rest_to_rest_within_limits(distance, limits):
    dt = 0.001
    p = profile(distance, limits, min_duration(distance, limits), dt)
    assert p.pos[0] == 0 and p.vel[0] == 0 and p.acc[0] == 0
    assert p.pos[-1] == distance and p.vel[-1] == 0 and p.acc[-1] == 0
    assert (p.num_samples - 1) * dt >= p.duration - 1e-12
    assert np.all(np.diff(p.pos) >= -1e-12)  # never backs up
    assert np.abs(p.vel).max() <= limits.velocity + 1e-9
    assert np.abs(p.acc).max() <= limits.acceleration + 1e-9
    jerk = np.abs(np.diff(p.acc)) / dt
    assert jerk.max() <= limits.jerk * (1 + 1e-6)


def test_known_durations_match_the_recipe():
    # physics-recipe.md: 0.5 m at 0.5 m/s, 1 m/s^2, 5 m/s^3 takes 1.70 s; 90 deg at 1.5, 3, 15 takes 1.75 s
    assert min_duration(0.5, LIN) == pytest.approx(1.70, abs=0.005)
    assert min_duration(math.pi / 2, ANG) == pytest.approx(1.75, abs=0.01)
    assert min_duration(0.0, LIN) == 0.0


def test_lockstep_stretches_every_move_to_the_slowest():
    D = lockstep_duration(np.array([0.0, math.pi / 2, -math.pi / 2, math.pi]), ANG)
    assert D == pytest.approx(min_duration(math.pi, ANG))
    quarter = profile(math.pi / 2, ANG, D, 0.005)
    half = profile(math.pi, ANG, D, 0.005)
    assert quarter.duration == pytest.approx(D) and half.duration == pytest.approx(D)
    assert quarter.num_samples == half.num_samples
    assert quarter.pos[-1] == math.pi / 2 and half.pos[-1] == math.pi
    assert lockstep_duration(np.zeros(3), ANG) == 0.0


def test_limits_must_be_positive():
    with pytest.raises(ValueError, match="jerk"):
        Limits(1.0, 1.0, 0.0)


def test_config_rejects_a_non_integer_control_ratio():
    assert ExecutorConfig(sim_dt=0.005, control_dt=0.02).substeps == 4
    assert ExecutorConfig(sim_dt=0.002, control_dt=0.002).substeps == 1
    with pytest.raises(InputError, match="not a whole multiple"):
        ExecutorConfig(sim_dt=0.005, control_dt=0.012)
    with pytest.raises(InputError, match="not a whole multiple"):
        ExecutorConfig(sim_dt=0.005, control_dt=0.0025)
    with pytest.raises(InputError, match="sim_dt"):
        ExecutorConfig(sim_dt=-1.0)
    with pytest.raises(InputError, match="v_max|velocity"):
        ExecutorConfig(v_max=0.0)


def test_yaw_from_quaternion_and_wrap():
    for yaw in (-3.0, -math.pi / 2, 0.0, 0.3, math.pi / 2, 3.0):
        q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        assert yaw_from_quat(q) == pytest.approx(yaw)
    np.testing.assert_allclose(
        wrap_angle(np.array([math.pi, 3 * math.pi / 2, -3 * math.pi / 2])), [-math.pi, -math.pi / 2, math.pi / 2]
    )


def test_tracking_errors_are_in_the_robot_frame():
    pose = np.array([[0.0, 0.0, math.pi / 2]])  # facing +y
    ex, ey, eth = tracking_errors(pose, np.array([[0.0, 0.1, math.pi / 2 + 0.2]]))
    assert (ex[0], ey[0], eth[0]) == pytest.approx((0.1, 0.0, 0.2))  # reference ahead
    ex, ey, _ = tracking_errors(pose, np.array([[-0.1, 0.0, math.pi / 2]]))
    assert (ex[0], ey[0]) == pytest.approx((0.0, 0.1))  # reference to the robot's left


def test_body_command_is_feed_forward_at_zero_error_and_corrects_errors():
    g = Gains()
    pose = np.array([[1.0, 2.0, 0.3]])
    cmd = body_command(pose, pose.copy(), np.array([[0.4, -0.2]]), g)
    np.testing.assert_allclose(cmd, [[0.4, -0.2]])
    ahead = body_command(pose, pose + [[0.01 * math.cos(0.3), 0.01 * math.sin(0.3), 0.0]], np.zeros((1, 2)), g)
    assert ahead[0, 0] == pytest.approx(g.k_along * 0.01) and ahead[0, 1] == pytest.approx(0.0, abs=1e-12)
    turned = body_command(pose, pose + [[0, 0, 0.1]], np.zeros((1, 2)), g)
    assert turned[0, 1] == pytest.approx(g.k_heading * math.sin(0.1))


def test_wheel_speeds_invert_the_kinematics_and_keep_curvature_when_clipped():
    r, track = 0.04, 0.16
    w = wheel_speeds(np.array([[0.4, 1.0], [0.0, 2.0]]), r, track, 25.0)
    np.testing.assert_allclose(w[0], [(0.4 - 0.08) / r, (0.4 + 0.08) / r])
    np.testing.assert_allclose(w[1], [-0.16 / r, 0.16 / r])
    fast = np.array([[2.0, 3.0]])
    clipped = wheel_speeds(fast, r, track, 25.0)
    assert np.abs(clipped).max() == pytest.approx(25.0)
    v = r * clipped.mean()
    omega = r * (clipped[0, 1] - clipped[0, 0]) / track
    assert omega / v == pytest.approx(3.0 / 2.0)  # same path curvature


def test_rectangle_distance_known_cases():
    a = corners(np.array([[0.0, 0.0, 0.0]]), 0.12, 0.1)
    for pose, expect in [
        ([0.5, 0.0, 0.0], 0.26),  # side by side along x
        ([0.0, 0.5, 0.0], 0.30),  # along y
        ([0.2, 0.0, 0.0], -0.04),  # overlapping by 4 cm along x
        ([0.5, 0.5, 0.0], math.hypot(0.26, 0.30)),  # corner to corner
        ([-0.25, 0.25, math.pi / 2], math.hypot(0.03, 0.03)),  # the right-angle follow at mid-step
    ]:
        b = corners(np.array([pose]), 0.12, 0.1)
        assert rectangle_distance(a, b)[0] == pytest.approx(expect, abs=1e-12)
        assert rectangle_distance(b, a)[0] == pytest.approx(expect, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 12), st.integers(0, 100_000))
def test_min_clearance_equals_brute_force(n, seed):
    rng = np.random.default_rng(seed)
    pose = np.column_stack([rng.uniform(0, 2, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    value, (i, j) = min_clearance(pose, 0.12, 0.1)
    cs = corners(pose, 0.12, 0.1)
    ii, jj = np.triu_indices(n, 1)
    brute = rectangle_distance(cs[ii], cs[jj])
    assert value == pytest.approx(brute.min(), abs=1e-12)
    assert rectangle_distance(cs[[i]], cs[[j]])[0] == pytest.approx(value, abs=1e-12)


def test_min_clearance_of_one_robot_is_inf():
    assert min_clearance(np.zeros((1, 3)), 0.12, 0.1) == (float("inf"), (-1, -1))


def test_footprint_analysis_formulas():
    # the default AGV (0.24 x 0.20 m) on 0.5 m cells: 42.4 mm at the right-angle follow, 94 mm turn margin
    assert perpendicular_follow_clearance(0.12, 0.10, 0.5) == pytest.approx(0.06 / math.sqrt(2))
    assert turn_margin(0.12, 0.10, 0.5) == pytest.approx(0.25 - math.hypot(0.12, 0.10))
    # the recipe's 0.30 x 0.20 m body touches exactly; bigger ones overlap
    assert perpendicular_follow_clearance(0.15, 0.10, 0.5) == pytest.approx(0.0)
    assert perpendicular_follow_clearance(0.16, 0.11, 0.5) == pytest.approx(-0.02)
    # the formula agrees with the exact rectangle distance at mid-step
    for a, b in [(0.12, 0.10), (0.16, 0.11), (0.05, 0.05)]:
        f = corners(np.array([[-0.25, 0.0, 0.0]]), a, b)
        lead = corners(np.array([[0.0, 0.25, math.pi / 2]]), a, b)
        assert rectangle_distance(f, lead)[0] == pytest.approx(perpendicular_follow_clearance(a, b, 0.5), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.02, 0.3), st.floats(0.02, 0.3))
def test_box_distance_equals_the_general_rectangle_distance(seed, a, b):
    rng = np.random.default_rng(seed)
    pa = np.column_stack([rng.uniform(0, 1, (20, 2)), rng.uniform(-math.pi, math.pi, 20)])
    pb = np.column_stack([rng.uniform(0, 1, (20, 2)), rng.uniform(-math.pi, math.pi, 20)])
    general = rectangle_distance(corners(pa, a, b), corners(pb, a, b))
    np.testing.assert_allclose(box_distance(pa, pb, a, b), general, atol=1e-12)
