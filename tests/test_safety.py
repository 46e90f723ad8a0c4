"""The safety layer's parts on their own: scanner, field sizing, safety functions, obstacles, odometry calibration."""

from __future__ import annotations

import importlib.util
import json
import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.errors import InputError
from tirl_phys.physics.campaign import safety_totals
from tirl_phys.physics.control import predict_pose
from tirl_phys.physics.localisation import Odometry
from tirl_phys.physics.obstacles import ObstacleDropper, ObstacleSpec, add_obstacles
from tirl_phys.physics.run import safety_markers
from tirl_phys.physics.safety import (
    SafetyFunctions,
    SafetySpec,
    field_hits,
    field_hits_ranges,
    field_lengths,
    field_speed,
    limit_wheels,
    protective_length,
    ramp_limit,
    safety_columns,
    summarise,
)
from tirl_phys.physics.scanner import Scanner, ScannerSpec
from tirl_phys.physics.scene import build_scene
from tirl_phys.scenario import Scenario

GRID = ["..#...", "......", "..#...", "..#..."]


def _scenario() -> Scenario:
    return Scenario.from_dict({"name": "s", "cell_size": 0.5, "grid": GRID, "starts": [[1, 0], [1, 5], [3, 4]],
                               "goals": [[1, 5], [1, 0], [0, 0]]})  # fmt: skip


def _poses(scene, yaw) -> np.ndarray:
    q = scene.data.qpos
    return np.stack([q[scene.qpos_adr], q[scene.qpos_adr + 1], np.asarray(yaw, dtype=float)], axis=1)


def test_batched_scanner_equals_mujoco_multiray_with_dropped_obstacles():
    sc = _scenario()
    drops = ObstacleSpec(drops=({"kind": "pallet", "cell": [1, 2]}, {"kind": "person", "cell": [0, 4]})).sample(sc, 0)
    scene = add_obstacles(build_scene(sc), drops)
    dropper = ObstacleDropper(scene.model, drops, sc, 0.16)
    assert dropper.update(scene.data, 10.0, _poses(scene, [0, 0, 0])[:, :2])
    mujoco.mj_kinematics(scene.model, scene.data)
    spec = ScannerSpec(beams=90, range_noise=0.0)
    pose = _poses(scene, [0.3, -2.0, 1.0])
    a = Scanner(scene.model, scene.body, scene.geom_robot, spec, method="batched").scan(scene.data, pose).copy()
    b = Scanner(scene.model, scene.body, scene.geom_robot, spec, method="mujoco").scan(scene.data, pose).copy()
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    assert np.allclose(np.where(np.isfinite(a), a, 0), np.where(np.isfinite(b), b, 0), atol=1e-9)
    # robot 0 at (1, 0) facing +x sees the pallet in cell (1, 2): its near face 1.0 - 0.2 = 0.8 m ahead
    fwd = np.argmin(np.abs(Scanner(scene.model, scene.body, scene.geom_robot, spec).angles))
    a0 = Scanner(scene.model, scene.body, scene.geom_robot, spec).scan(scene.data, _poses(scene, [0, 0, 0]))
    assert a0[0, fwd] == pytest.approx(0.8, abs=0.01)


def test_scanner_rate_holds_the_last_scan_and_cutoff():
    scene = build_scene(_scenario())
    s = Scanner(scene.model, scene.body, scene.geom_robot, ScannerSpec(beams=36, range_noise=0.0))
    pose = _poses(scene, [0, 0, 0])
    s.scan(scene.data, pose, time=0.0)
    s.scan(scene.data, pose, time=0.01)  # within the 30 ms cycle: the same scan
    assert s.scans == 1
    s.scan(scene.data, pose, time=0.03)
    assert s.scans == 2
    r = s.scan(scene.data, pose, cutoff=0.3)
    assert np.all(~np.isfinite(r) | (r <= 0.3))
    with pytest.raises(InputError):
        ScannerSpec(beams=0)


def test_field_sizing_is_iso13855_with_the_stated_numbers():
    spec = SafetySpec()
    # T = 70 ms scanner + 10 ms control + 20 ms drive; a = 1.5 m/s^2; C = TZ 65 mm
    assert spec.reaction_time(0.01) == pytest.approx(0.10)
    assert protective_length(np.array([0.5]), spec, 0.01)[0] == pytest.approx(0.5 * 0.1 + 0.25 / 3.0 + 0.065)
    assert protective_length(np.array([0.0]), spec, 0.01)[0] == pytest.approx(0.065)
    # field sets switched by speed: the band at or above the speed
    assert field_speed(np.array([0.0, 0.01, 0.05, 0.26, -0.49]), 0.05) == pytest.approx([0, 0.05, 0.05, 0.3, 0.5])
    prot, warn = field_lengths(np.array([0.26]), spec, 0.01)
    assert prot[0] == pytest.approx(protective_length(np.array([0.3]), spec, 0.01)[0])
    assert warn[0] == pytest.approx(prot[0] + 0.3 * 0.3 + 0.05)


def test_field_hits_ahead_only_in_the_travel_direction():
    hl, hw = 0.12, 0.10
    pts = np.full((4, 2, 2), np.inf)
    pts[0, 0] = [hl + 0.05, 0.0]  # 5 cm ahead: protective
    pts[1, 0] = [hl + 0.15, 0.0]  # 15 cm ahead: warning only (field 0.1 / 0.2)
    pts[2, 0] = [0.0, hw + 0.1]  # beside: nothing
    pts[3, 0] = [-(hl + 0.05), 0.0]  # behind, robot reversing: protective
    d = np.array([1.0, 1.0, 1.0, -1.0])
    p, w, near = field_hits(pts, d, hl, hw, np.full(4, 0.1), np.full(4, 0.2), 0.03)
    assert p.tolist() == [True, False, False, True]
    assert w.tolist() == [True, True, False, True]
    assert near[1] == pytest.approx(0.15)
    p, w, _ = field_hits(pts, np.zeros(4), hl, hw, np.full(4, 0.1), np.full(4, 0.2), 0.03)
    assert not p.any() and not w.any()  # standing: no travel field
    p, _, _ = field_hits(pts, np.zeros(4), hl, hw, np.zeros(4), np.zeros(4), 0.03, turn=np.array([0.2, 0, 0.25, 0]))
    assert p.tolist() == [True, False, True, False]  # the turning disc


def test_field_hits_from_the_ranges_equal_those_from_the_points():
    rng = np.random.default_rng(3)
    scene = build_scene(_scenario())
    s = Scanner(scene.model, scene.body, scene.geom_robot, ScannerSpec())
    for _ in range(50):
        r = np.where(rng.random((4, 120)) < 0.3, rng.uniform(0.0, 0.8, (4, 120)), np.inf)
        d, turn = rng.choice([-1.0, 0.0, 1.0], 4), np.where(rng.random(4) < 0.3, rng.uniform(0.1, 0.4, 4), 0.0)
        prot, warn = field_lengths(rng.uniform(0, 0.5, 4), SafetySpec(), 0.01)
        p, w, _ = field_hits(s.points(r), d, 0.12, 0.10, prot, warn, 0.03, turn)
        p2, w2 = field_hits_ranges(r, s.cos, s.sin, d, 0.12, 0.10, prot, warn, 0.03, turn)
        assert np.array_equal(p, p2) and np.array_equal(w, w2)


def test_drive_limit_ramps_at_the_deceleration():
    lim = ramp_limit(np.array([np.inf, 0.5, 0.0]), np.array([0.0, 0.0, np.inf]), 1.5, 1.0, 0.01)
    assert lim[1] == pytest.approx(0.485) and lim[2] == pytest.approx(0.01)
    assert lim[0] == 0.0  # unlimited before: starts at the target (the speed itself ramps in the servos)
    w = limit_wheels(np.array([[10.0, 5.0], [1.0, 1.0]]), np.array([0.2, np.inf]), 0.04)
    assert w[0] == pytest.approx([5.0, 2.5]) and w[1] == pytest.approx([1.0, 1.0])


def _update(f, t, prot=False, warn=False, follow=0.0, slip=0.0, since=0.0, moving=0.0, code=False):
    a = np.array
    seen = ["robot 1" if prot or warn else ""]
    return f.update(
        t, 0.01, a([prot]), a([warn or prot]), seen, a([follow]), a([slip]), a([since]), a([moving]), a([code])
    )


def test_protective_stop_holds_until_clear_for_the_hold_time():
    f = SafetyFunctions(1, SafetySpec(hold_time=0.5), 0.5)
    assert _update(f, 0.0)[0] == np.inf
    assert _update(f, 1.0, warn=True)[0] == pytest.approx(0.25)  # warning field: speed cap
    assert _update(f, 1.1, prot=True)[0] == 0.0
    assert _update(f, 1.2)[0] == 0.0  # clear, but not for long enough
    assert _update(f, 1.69)[0] == 0.0
    assert _update(f, 1.71)[0] == np.inf
    kinds = [e["kind"] for e in f.events]
    assert kinds == ["slowdown", "protective_stop", "slowdown_end", "protective_stop_end"]
    assert f.events[1]["cause"] == "robot 1" and f.events[1]["time"] == 1.1
    s = summarise(f.events, 5.0)
    assert s["protective_stop"] == {"count": 1, "time_s": pytest.approx(0.61)}


def test_following_error_and_slip_stop_the_drive():
    f = SafetyFunctions(1, SafetySpec(following_time=0.2), 0.5)
    for k in range(19):
        assert _update(f, k * 0.01, follow=0.1)[0] == np.inf
    assert _update(f, 0.19, follow=0.1)[0] == 0.0
    assert f.fault[0] == "following_error"
    assert _update(f, 0.8, follow=0.01)[0] == np.inf  # cleared after the hold
    g = SafetyFunctions(1, SafetySpec(slip_time=0.05), 0.5)
    for k in range(5):
        t = _update(g, k * 0.01, slip=0.5)
    assert t[0] == 0.0 and g.fault[0] == "wheel_slip"


def test_localisation_watchdog_stops_creeps_and_reports_stuck():
    f = SafetyFunctions(1, SafetySpec(code_distance=1.6, creep_distance=1.0, hold_time=0.5), 0.5)
    assert _update(f, 0.0, since=1.0)[0] == np.inf
    assert _update(f, 0.1, since=1.7)[0] == 0.0  # missed the expected code: navigation fault
    assert f.fault[0] == "navigation_fault"
    assert _update(f, 0.7, since=1.7)[0] == pytest.approx(0.05)  # held, now creeping to re-localise
    assert _update(f, 1.0, since=2.0, code=True)[0] == np.inf  # a code: re-localised
    assert [e["kind"] for e in f.events] == ["navigation_fault", "creep", "relocalised"]
    g = SafetyFunctions(1, SafetySpec(code_distance=1.6, creep_distance=1.0, hold_time=0.5), 0.5)
    _update(g, 0.1, since=1.7)
    _update(g, 0.7, since=1.7)
    assert _update(g, 2.0, since=2.8)[0] == 0.0 and g.stuck and g.stuck[0][0] == 0
    h = SafetyFunctions(1, SafetySpec(code_time=5.0), 0.5)
    assert _update(h, 0.0, moving=5.1)[0] == 0.0 and "without a correction" in h.events[0]["cause"]


def test_fleet_safety_functions_equal_each_robot_on_its_own():
    """The fleet-wide (vectorised) state machine equals N one-robot machines fed each robot's inputs: the same
    targets every period and the same events, over random inputs that pass through every rule."""
    N, spec = 6, SafetySpec(hold_time=0.05, following_time=0.03, slip_time=0.03, stuck_time=0.4, code_time=0.2)
    rng = np.random.default_rng(7)
    fleet = SafetyFunctions(N, spec, 0.5)
    alone = [SafetyFunctions(1, spec, 0.5) for _ in range(N)]
    since, moving = np.zeros(N), np.zeros(N)
    for k in range(600):
        t = k * 0.01
        prot, warn = rng.random(N) < 0.15, rng.random(N) < 0.3
        follow, slip = rng.choice([0.0, 0.02, 0.1], N), rng.choice([0.0, 0.05, 0.3], N)
        code = rng.random(N) < 0.05
        since = np.where(code, 0.0, since + rng.uniform(0, 0.03, N))
        moving = np.where(code, 0.0, moving + 0.01)
        seen = [f"robot {j}" if p else "" for j, p in enumerate(prot | warn)]
        tf = fleet.update(t, 0.01, prot, warn, seen, follow, slip, since, moving, code)
        for i, f in enumerate(alone):
            one = f.update(t, 0.01, prot[i : i + 1], warn[i : i + 1], [seen[i]], follow[i : i + 1], slip[i : i + 1],
                           since[i : i + 1], moving[i : i + 1], code[i : i + 1])  # fmt: skip
            assert one[0] == tf[i], (k, i)
    kinds = {e["kind"] for e in fleet.events}
    assert {"protective_stop", "slowdown", "following_error", "wheel_slip", "navigation_fault", "creep"} <= kinds
    assert {"relocalised", "stuck", "protective_stop_end", "following_error_end"} <= kinds
    for i, f in enumerate(alone):
        mine = [{**e, "robot": i} for e in f.events]
        assert [e for e in fleet.events if e["robot"] == i] == mine
    assert sorted(fleet.stuck) == sorted((i, w) for i, f in enumerate(alone) for _, w in f.stuck)


def test_obstacle_spec_checks_and_seeded_sampling(tmp_path):
    sc = _scenario()
    spec = ObstacleSpec(drops=({"kind": "person", "cell": [0, 1], "time": 2.0},), random=2)
    a, b = spec.sample(sc, 3), spec.sample(sc, 3)
    assert a == b and a[0].cell == (0, 1) and a[0].time == 2.0
    starts_goals = {tuple(c) for c in sc.starts.tolist()} | {tuple(c) for c in sc.goals.tolist()}
    assert all(not sc.obstacles[d.cell] and d.cell not in starts_goals for d in a[1:])
    with pytest.raises(InputError, match="not a free cell"):
        ObstacleSpec(drops=({"cell": [0, 2]},)).sample(sc, 0)
    with pytest.raises(InputError, match="kind"):
        ObstacleSpec(drops=({"kind": "forklift"},))
    p = tmp_path / "obs.json"
    p.write_text('{"drops": [], "colour": 1}')
    with pytest.raises(InputError, match=r"obs\.json: obstacles field colour is unknown"):
        ObstacleSpec.load(p)
    p.write_text('{"drops": [}')
    with pytest.raises(InputError, match=r"obs\.json: invalid JSON \(.* at line 1 column"):
        ObstacleSpec.load(p)
    p.write_text("[]")
    with pytest.raises(InputError, match=r"obs\.json: expected a JSON object"):
        ObstacleSpec.load(p)
    with pytest.raises(InputError, match=r"none\.json: obstacles file not found"):
        ObstacleSpec.load(tmp_path / "none.json")


def test_dropper_waits_for_a_free_cell_and_measures_clearance():
    sc = _scenario()
    drops = ObstacleSpec(drops=({"kind": "pallet", "cell": [1, 0], "time": 1.0},)).sample(sc, 0)
    scene = add_obstacles(build_scene(sc), drops)
    d = ObstacleDropper(scene.model, drops, sc, 0.16)
    xy = _poses(scene, [0, 0, 0])[:, :2]
    assert not d.update(scene.data, 2.0, xy)  # robot 0 stands on (1, 0)
    away = xy.copy()
    away[0] = [5.0, 5.0]
    assert d.update(scene.data, 3.0, away) and d.placed[0] == 3.0
    pose = np.array([[1.0, 1.25, 0.0]])  # 1.0 - 0.25 (cell 0's centre x) - 0.2 - 0.12 = 0.43 m
    gap, who = d.clearance(pose, 0.12, 0.10)
    assert who == 0 and gap == pytest.approx(1.0 - 0.25 - 0.2 - 0.12)


def test_odometry_learns_a_three_percent_tyre_error_in_a_few_cells():
    r0, track, cell = 0.04, 0.16, 0.5
    err = np.array([[0.03, 0.03]])
    odo = Odometry(np.zeros((1, 3)), r0, track, err, 0.0, 0.03, (0.001, 0.0), cell, (1, 40), np.random.default_rng(0))
    odo.calibrate = True
    x, phi, step = 0.25, 0.0, 0.005  # drive along +x through the cell centres at 0.25, 0.75, ...
    odo.update(np.array([[x, 0.25, 0.0]]), np.array([[phi, phi]]))
    for _ in range(int(4 * cell / step)):  # four cells
        x += step
        phi += step / r0
        odo.update(np.array([[x, 0.25, 0.0]]), np.array([[phi, phi]]))
    assert odo.calibrations[0] >= 3
    assert np.abs(odo._r[0] / r0 - 1).max() < 0.005  # from 3% to under 0.5%


def test_gyro_heading_keeps_a_per_wheel_tyre_error_from_bending_the_estimate():
    """Left tyre 5% larger than the odometry believes, right one exact, no floor codes: the wheels' difference
    bends the estimated heading by 0.05 x 0.5 / 0.16 = 0.156 rad per cell; the gyro's heading does not bend."""
    r0, track, cell = 0.04, 0.16, 0.5
    bent = {}
    for gyro in (False, True):
        odo = Odometry(np.zeros((1, 3)), r0, track, np.array([[0.05, 0.0]]), 0.0, 0.0, (0.0, 0.0), cell, (1, 40),
                       np.random.default_rng(0))  # fmt: skip
        odo.gyro = gyro
        x, phi, step = 0.25, 0.0, 0.005
        odo.update(np.array([[x, 0.25, 0.0]]), np.array([[phi, phi]]))
        for _ in range(int(cell / step)):  # one cell, truly straight
            x += step
            phi += step / r0
            odo.update(np.array([[x, 0.25, 0.0]]), np.array([[phi, phi]]))
        bent[gyro] = abs(float(odo.pose[0, 2]))
    assert bent[False] == pytest.approx(0.05 * cell / track, rel=0.02)
    assert bent[True] < 1e-3  # bias 0.01 deg/s and white noise over 1 s: well under a milliradian


def test_predict_pose_integrates_the_pending_commands():
    pose = np.zeros((2, 3))
    pending = np.tile(np.array([[10.0, 10.0]]), (3, 2, 1))  # [L=3, N=2, 2] 10 rad/s * 0.04 m = 0.4 m/s straight
    out = predict_pose(pose, pending, np.array([3, 1]), 0.04, 0.16, 0.01)
    assert out[0, 0] == pytest.approx(3 * 0.004) and out[1, 0] == pytest.approx(0.004)
    assert out[:, 1:] == pytest.approx(0.0)
    assert math.isclose(predict_pose(pose, pending, np.array([0, 0]), 0.04, 0.16, 0.01)[0, 0], 0.0)


def test_the_layer_prediction_is_predict_pose():
    from tirl_phys.physics.executors import make_executor
    from tirl_phys.physics.fleet import FleetSpec
    from tirl_phys.physics.safety import attach

    sc = _scenario()
    fleet = FleetSpec.from_dict({"preset": "realistic", "latency": [0.02, 0.12]}).sample(3, 2)
    layer = attach(make_executor("adg", sc, fleet=fleet), "on")
    rng = np.random.default_rng(1)
    layer.lag = np.array([0, 3, 7])
    layer.reset()
    for _ in range(5):
        layer.pending[:] = rng.normal(0, 8, layer.pending.shape)
        pose = rng.uniform(-3, 3, (3, 3))
        want = predict_pose(pose, layer.pending, layer.lag, 0.04, 0.16, layer.dt)
        assert np.array_equal(layer._predict(pose), want)


def test_sector_scan_casts_only_the_beams_towards_the_field_and_equals_the_full_scan_there():
    scene = build_scene(_scenario())
    spec = ScannerSpec(beams=120, range_noise=0.0)
    pose = _poses(scene, [0.0, math.pi, 0.5])
    full = Scanner(scene.model, scene.body, scene.geom_robot, spec).scan(scene.data, pose).copy()
    s = Scanner(scene.model, scene.body, scene.geom_robot, spec)
    part = s.scan(scene.data, pose, sector=np.array([1.0, -1.0, 0.0]), half_angle=math.radians(50))
    fwd = np.abs(s.angles) <= math.radians(50)
    rev = np.abs(np.angle(np.exp(1j * (s.angles - math.pi)))) <= math.radians(50)
    assert np.array_equal(part[0, fwd], full[0, fwd]) and np.all(np.isinf(part[0, ~fwd]))
    assert np.array_equal(part[1, rev], full[1, rev]) and np.all(np.isinf(part[1, ~rev]))
    assert np.array_equal(part[2], full[2])


def test_lane_and_per_robot_cutoff_culls_keep_every_field_return_of_the_full_scan():
    """The travel lane cull (sector beams see only geoms reaching |y| <= lane) and the per-robot cutoff drop
    only returns outside the fields: over random poses among shelves, robots and dropped obstacles every
    return inside a robot's lane and cutoff (of either scan) equals the other's, and the field
    evaluation is the same."""
    sc = _scenario()
    drops = ObstacleSpec(drops=({"kind": "pallet", "cell": [1, 2]}, {"kind": "person", "cell": [0, 4]})).sample(sc, 0)
    scene = add_obstacles(build_scene(sc), drops)
    assert ObstacleDropper(scene.model, drops, sc, 0.16).update(scene.data, 10.0, _poses(scene, [0, 0, 0])[:, :2])
    mujoco.mj_kinematics(scene.model, scene.data)
    spec, hl, hw, margin = ScannerSpec(beams=120, range_noise=0.0), 0.12, 0.10, 0.03
    lane, half = hw + margin, math.atan2(hw + margin, hl) + 2 * (2 * math.pi / 120)
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(40):
        pose = np.stack([rng.uniform(0.1, 2.9, 3), rng.uniform(0.1, 1.9, 3), rng.uniform(-math.pi, math.pi, 3)], 1)
        direction = rng.choice([-1.0, 1.0], 3)
        prot, warn = field_lengths(rng.uniform(0.0, 0.5, 3), SafetySpec(), 0.01)
        reach = np.hypot(warn + hl, lane) + 0.05
        full = Scanner(scene.model, scene.body, scene.geom_robot, spec).scan(scene.data, pose).copy()
        s = Scanner(scene.model, scene.body, scene.geom_robot, spec)
        cut = s.scan(scene.data, pose, cutoff=reach, sector=direction, half_angle=half, lane=lane).copy()
        sector = np.abs(np.angle(np.exp(1j * (s.angles[None] - np.where(direction > 0, 0, math.pi)[:, None])))) <= half
        inside = []
        for r in (full, cut):  # returns in the robot's lane, within its cutoff, in its sector, ahead of its centre
            with np.errstate(invalid="ignore"):
                y, x = np.abs(r * s.sin), r * s.cos * direction[:, None]
            inside.append(np.isfinite(r) & (y <= lane) & (r <= reach[:, None]) & sector & (x > 0))
        both = inside[0] | inside[1]
        assert np.array_equal(cut[both], full[both])
        checked += int(both.sum())
        a = field_hits(s.points(full), direction, hl, hw, prot, warn, margin)
        b = field_hits(s.points(cut), direction, hl, hw, prot, warn, margin)
        assert all(np.array_equal(u, v) for u, v in zip(a, b))
    assert checked > 100  # the poses do put geoms into the lanes


def test_many_robot_sector_scan_equals_the_full_scan_in_each_sector_and_hit_reads_hit_geom():
    """Seven robots scanning forward, backward and all around in one scan: each robot's sector beams read the
    full scan's ranges and geoms (the others nothing), and ``hit(i, b)`` (resolved per robot) is ``hit_geom``."""
    sc = Scenario.from_dict({"name": "s", "cell_size": 0.5, "grid": ["..#.#...", "........", "#..#..#.", "........"],
                             "starts": [[0, 0], [1, 1], [1, 4], [3, 0], [3, 5], [1, 7], [3, 7]],
                             "goals": [[0, 1], [1, 2], [1, 5], [3, 1], [3, 6], [0, 7], [2, 7]]})  # fmt: skip
    scene = build_scene(sc)
    spec = ScannerSpec(beams=120, range_noise=0.0)
    rng = np.random.default_rng(11)
    n, half = len(sc.starts), math.radians(50)
    seen = 0
    for _ in range(10):
        pose = _poses(scene, rng.uniform(-math.pi, math.pi, n))
        sector = rng.choice([-1.0, 0.0, 1.0], n)
        f = Scanner(scene.model, scene.body, scene.geom_robot, spec)
        full, full_geom = f.scan(scene.data, pose).copy(), f.hit_geom.copy()
        s = Scanner(scene.model, scene.body, scene.geom_robot, spec)
        part = s.scan(scene.data, pose, sector=sector, half_angle=half).copy()
        hits = np.array([[s.hit(i, b) for b in range(120)] for i in range(n)])
        assert np.array_equal(hits, s.hit_geom)
        centre = np.where(sector > 0, 0.0, math.pi)[:, None]
        mine = (np.abs(np.angle(np.exp(1j * (s.angles[None] - centre)))) <= half) | (sector == 0)[:, None]
        assert np.array_equal(part[mine], full[mine]) and np.all(np.isinf(part[~mine]))
        assert np.array_equal(s.hit_geom[mine], full_geom[mine]) and np.all(s.hit_geom[~mine] == -1)
        seen += int(np.isfinite(part).sum())
    assert seen > 200


def test_neighbour_lists_give_the_scans_of_a_fresh_scanner_while_robots_drive():
    """The neighbour lists (kept across scans, made again past the skin) give every scan of robots driving
    down the rows towards each other exactly the ranges and geoms of a scanner that tests every geom."""
    scene = build_scene(_scenario())
    spec = ScannerSpec(beams=120, range_noise=0.0)
    kept = Scanner(scene.model, scene.body, scene.geom_robot, spec)
    q = scene.data.qpos
    x0 = q[scene.qpos_adr].copy()
    for k in range(60):
        q[scene.qpos_adr] = x0 + 0.04 * k * np.array([1.0, -1.0, 0.0])  # 2.4 m along the rows
        mujoco.mj_kinematics(scene.model, scene.data)
        pose = _poses(scene, [0.0, math.pi, 0.0])
        reach = np.array([1.0, 1.5, 0.8]) + 0.3 * math.sin(k)  # reach changing with speed
        args = dict(cutoff=reach, sector=np.array([1.0, 1.0, 0.0]), half_angle=math.radians(50), lane=0.15)
        a = kept.scan(scene.data, pose, **args).copy()
        fresh = Scanner(scene.model, scene.body, scene.geom_robot, spec)
        fresh._neighbours = lambda pose, act, reach, gpos, rbound: (  # every geom on every robot's list
            np.arange(len(pose) + 1) * len(gpos),
            np.tile(np.arange(len(gpos)), len(pose)),
        )
        b = fresh.scan(scene.data, pose, **args)
        assert np.array_equal(a, b) and np.array_equal(kept.hit_geom, fresh.hit_geom)
    assert 2 <= kept.rebuilds < 30


def test_control_mode_is_the_layer_without_scanner_and_functions():
    """``control``: the delay prediction, gyro and calibration without the scanner and the safety functions.  On
    an empty lane, where no field ever holds anything, it drives exactly as ``on`` (and not as ``off``), with no
    scan taken and no event."""
    from tirl_phys.physics.executors import make_executor
    from tirl_phys.physics.fleet import preset
    from tirl_phys.physics.safety import attach
    from tirl_phys.plan import Plan

    sc = Scenario.from_dict(
        {"name": "lane", "cell_size": 0.5, "grid": ["." * 14], "starts": [[0, 0]], "goals": [[0, 6]]}
    )
    plan = Plan(np.array([[[0, c]] for c in range(7)], dtype=np.int64), np.full((6, 1), 4, dtype=np.int64), "lane")
    fleet = preset("realistic").sample(1, 3)
    runs, layers = {}, {}
    for mode in ("on", "control", "off"):
        ex = make_executor("adg", sc, fleet=fleet)
        layers[mode] = attach(ex, mode, seed=3)
        runs[mode] = ex.run(plan=plan)
    assert layers["off"] is None and layers["control"].report(1.0)["mode"] == "control"
    assert layers["control"].scanner.scans == 0 and layers["on"].scanner.scans > 100
    assert layers["on"].functions.events == [] and layers["control"].functions.events == []
    assert np.array_equal(runs["on"].pose, runs["control"].pose)
    assert not np.array_equal(runs["off"].pose, runs["control"].pose)


def _events():
    return [
        {"time": 1.0, "robot": 0, "kind": "slowdown", "cause": "robot 1"},
        {"time": 1.2, "robot": 0, "kind": "protective_stop", "cause": "robot 1"},
        {"time": 2.0, "robot": 0, "kind": "protective_stop_end", "cause": "clear", "duration": 0.8},
        {"time": 2.0, "robot": 0, "kind": "slowdown_end", "cause": "clear"},
        {"time": 3.0, "robot": -1, "kind": "obstacle_dropped", "cause": "pallet", "cell": [0, 3], "planned_time": 3.0},
        {"time": 3.5, "robot": 1, "kind": "protective_stop", "cause": "unplanned pallet [0, 3]"},
        {"time": 4.0, "robot": 1, "kind": "navigation_fault", "cause": "missed the expected floor code"},
    ]


def test_safety_columns_and_campaign_totals_count_stops_by_cause():
    info = {"mode": "on", "events": _events(), "summary": summarise(_events(), 5.0), "unplanned_min_clearance": 0.05}
    cols = safety_columns(info)
    assert cols["protective_stops"] == 2 and cols["slowdowns"] == 1 and cols["navigation_faults"] == 1
    assert cols["stop_causes"] == {"navigation_fault": 1, "robot": 1, "unplanned obstacle": 1}
    assert cols["stop_time_s"] == pytest.approx(0.8 + 1.5)  # the second stop is still on at the end (5 s)
    assert safety_columns({"mode": "off"}) == {} and safety_columns(None) == {}
    tot = safety_totals([cols, {**cols, "unplanned_min_clearance": 0.02}])
    assert tot["protective_stops"] == 4 and tot["runs_with_stops"] == 2 and tot["unplanned_min_clearance"] == 0.02
    assert tot["stop_causes"]["robot"] == 2


def test_safety_events_become_video_markers():
    sc = _scenario()
    tr = SimpleNamespace(
        info={"safety": {"events": _events()}}, time=np.linspace(0, 5, 51), pose=np.zeros((51, 3, 3)), scenario=sc
    )
    m = safety_markers(tr)
    kinds = [x["label"].split()[0] for x in m]
    assert kinds == ["PROTECTIVE_STOP", "OBSTACLE_DROPPED", "PROTECTIVE_STOP", "NAVIGATION_FAULT"]
    assert m[0]["duration"] == pytest.approx(0.8) and m[0]["kind"] == "safety"
    assert m[2]["duration"] == pytest.approx(5.0 - 3.5)  # never released: to the end of the run


def test_cli_refuses_safety_on_lockstep_and_a_bad_obstacles_file(capsys, tmp_path, scenario_file):
    code, _, err = run_cli(capsys, "simulate", scenario_file, "--solver", "odrmstar", "--executor", "lockstep",
                           "--safety", "on", "--out", tmp_path / "a", "--no-progress")  # fmt: skip
    assert code == 2 and "--safety on needs --executor adg" in err
    bad = tmp_path / "obs.json"
    bad.write_text('{"drops": [{"kind": "forklift"}]}')
    code, _, err = run_cli(capsys, "simulate", scenario_file, "--solver", "odrmstar", "--obstacles", bad,
                           "--out", tmp_path / "b", "--no-progress")  # fmt: skip
    assert code == 2 and "drops[0].kind" in err


def test_bench_safety_smoke(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("bench_safety", "scripts/bench_safety.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr("sys.argv", ["bench_safety", "--robots", "3", "--steps", "1", "--json"])
    mod.main()
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows[0]["robots"] == 3 and rows[0]["rtf_on"] > 0 and rows[0]["rtf_off"] > 0


@pytest.mark.slow
def test_bench_safety_drop_campaign_stops_short_and_off_hits(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("bench_safety", "scripts/bench_safety.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr("sys.argv", ["bench_safety", "--drops", "1", "--json"])
    mod.main()
    out = json.loads(capsys.readouterr().out)
    run, summary = out["drops"][0], out["summary"]
    assert run["speed_at_drop"] == pytest.approx(0.5, abs=0.02)  # it was cruising when the pallet appeared
    assert summary["stopped_clear"] == 1 and run["contacts_on"] == 0 and run["clearance_on"] > 0
    assert summary["hit_with_safety_off"] == 1
