"""AGV asset and MuJoCo scene: parameters, ids, geometry aligned to cells, 1 s of random driving without warnings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tirl_phys.physics  # noqa: F401  (selects the GL backend before mujoco is imported)

# isort: split
import mujoco

from tirl_phys.benchmarks import load_dhc
from tirl_phys.errors import InputError
from tirl_phys.frames import cell_to_world
from tirl_phys.generate import random_scenario
from tirl_phys.physics import consts
from tirl_phys.physics.agv import AgvParams
from tirl_phys.physics.scene import ROBOT_COLORS, build_scene, obstacle_rectangles
from tirl_phys.scenario import Scenario, parse_grid


def test_agv_params_are_read_from_the_asset():
    agv = AgvParams()
    # the numbers documented in assets/agv/README.md
    assert (agv.half_length, agv.half_width, agv.height) == pytest.approx((0.12, 0.10, 0.13))
    assert (agv.wheel_radius, agv.track) == pytest.approx((0.04, 0.16))
    assert agv.mass == pytest.approx(4.4)
    assert agv.max_wheel_speed == pytest.approx(25.0) and agv.max_wheel_torque == pytest.approx(0.5)
    assert agv.max_speed() == pytest.approx(1.0)
    assert consts.AGV_XML.is_file() and agv.xml == str(consts.AGV_XML.resolve())


def test_drive_wheels_carry_the_load_and_cannot_spin_out():
    # one robot at rest: the spring-loaded casters leave most of the weight on the drive wheels, so the
    # wheels' traction (mu * load) exceeds what the actuators can push (torque limit / radius)
    sc = Scenario(parse_grid(["..."]), [[0, 1]], [[0, 2]], 0.5, "load")
    scene = build_scene(sc)
    m, d = scene.model, scene.data
    for _ in range(200):
        mujoco.mj_step(m, d)
    force = np.zeros(6)
    load = {}
    for k in range(d.ncon):
        mujoco.mj_contactForce(m, d, k, force)
        g = d.contact.geom[k][d.contact.geom[k] != scene.floor_geom][0]
        load[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g).split("/", 1)[1]] = force[0]
    agv = AgvParams()
    weight = agv.mass * 9.81
    assert sum(load.values()) == pytest.approx(weight, rel=1e-3)
    wheels = [load[n] for n in consts.WHEEL_GEOMS]
    assert sum(wheels) > 0.7 * weight
    assert min(wheels) * 1.0 > agv.max_wheel_torque / agv.wheel_radius  # friction 1.0 on the wheels


def test_footprint_fits_half_metre_cells_and_refuses_smaller():
    agv = AgvParams()
    agv.check_fits(0.5)
    agv.check_fits(1.0)
    with pytest.raises(InputError, match="too small for the AGV"):
        agv.check_fits(0.45)
    sc = Scenario(parse_grid(["..."]), [[0, 0]], [[0, 2]], 0.4, "tiny")
    with pytest.raises(InputError, match="cell_size 0.4 m is too small"):
        build_scene(sc)


def test_missing_or_broken_asset_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        AgvParams(str(tmp_path / "nope.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='base'><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    with pytest.raises(InputError, match="no geom named 'collision_body'"):
        AgvParams(str(bad))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.floats(0.0, 1.0), st.integers(0, 10_000))
def test_obstacle_rectangles_cover_exactly_the_obstacle_cells(H, W, density, seed):
    obstacles = np.random.default_rng(seed).random((H, W)) < density
    cover = np.zeros((H, W), dtype=np.int64)
    for r0, r1, c0, c1 in obstacle_rectangles(obstacles):
        assert 0 <= r0 <= r1 < H and 0 <= c0 <= c1 < W
        cover[r0 : r1 + 1, c0 : c1 + 1] += 1
    np.testing.assert_array_equal(cover, obstacles.astype(np.int64))  # every obstacle once, nothing else


def test_rectangles_merge_runs_and_blocks():
    grid = parse_grid(["##..", "##..", "...#", "####"])
    rects = {tuple(r) for r in obstacle_rectangles(grid).tolist()}
    assert rects == {(0, 1, 0, 1), (2, 2, 3, 3), (3, 3, 0, 3)}


GRID = ["..#..", ".....", "#...#", "....."]


@pytest.fixture(scope="module")
def small_scene():
    sc = Scenario(parse_grid(GRID), [[0, 0], [3, 4], [1, 2]], [[3, 0], [0, 4], [2, 2]], 0.5, "small")
    return sc, build_scene(sc)


def _geom_ids(model, prefix):
    return [
        i
        for i in range(model.ngeom)
        if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "").startswith(prefix)
    ]


def test_scene_resolves_ids_and_places_robots_on_start_cells(small_scene):
    sc, scene = small_scene
    m, d = scene.model, scene.data
    assert scene.robot_names == ("agv0", "agv1", "agv2")
    xy = cell_to_world(sc.starts, sc.shape, sc.cell_size)
    for i in range(sc.num_agents):
        q = d.qpos[scene.qpos_adr[i] : scene.qpos_adr[i] + 7]
        np.testing.assert_allclose(q[:2], xy[i], atol=1e-12)
        np.testing.assert_allclose(q[3:], [1, 0, 0, 0], atol=1e-12)  # facing +x
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, scene.body[i]) == f"agv{i}/base"
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, scene.body_geom[i]) == f"agv{i}/collision_body"
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, scene.act_left[i]) == f"agv{i}/left_wheel"
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, scene.act_right[i]) == f"agv{i}/right_wheel"
        # every geom of the robot maps back to it; the painted deck carries the palette colour
        for g in _geom_ids(m, f"agv{i}/"):
            assert scene.geom_robot[g] == i
        rm = scene.render_model()
        np.testing.assert_allclose(rm.geom_rgba[rm.geom(f"agv{i}/deck").id], ROBOT_COLORS[i])
    assert (scene.geom_robot[_geom_ids(m, consts.OBSTACLE_PREFIX)] == -1).all()


def test_obstacle_boxes_and_walls_cover_their_cells(small_scene):
    sc, scene = small_scene
    m = scene.model
    H, W = sc.shape
    c = sc.cell_size
    covered = np.zeros((H + 2, W + 2), dtype=np.int64)  # with the wall ring
    for g in _geom_ids(m, consts.OBSTACLE_PREFIX):
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == consts.BODY_BIT
        centre, half = scene.data.geom_xpos[g][:2], m.geom_size[g][:2]
        lo, hi = centre - half, centre + half
        cols = np.arange(np.round(lo[0] / c), np.round(hi[0] / c)).astype(int)
        rows = (H - 1 - np.arange(np.round(lo[1] / c), np.round(hi[1] / c))).astype(int)
        assert np.allclose(lo / c, np.round(lo / c)) and np.allclose(hi / c, np.round(hi / c))  # on cell borders
        r0, r1, c0, c1 = scene.rects[scene.geom_rect[g]]
        assert (rows.min(), rows.max(), cols.min(), cols.max()) == (r0, r1, c0, c1)
        covered[rows.min() + 1 : rows.max() + 2, cols.min() + 1 : cols.max() + 2] += 1
    expect = np.ones((H + 2, W + 2), dtype=np.int64)
    expect[1:-1, 1:-1] = sc.obstacles
    np.testing.assert_array_equal(covered, expect)


def test_wall_contacts_are_named_by_the_cell_outside_the_map(small_scene):
    sc, scene = small_scene
    H, W = sc.shape
    walls = [g for g in _geom_ids(scene.model, consts.OBSTACLE_PREFIX + "wall")]
    assert len(walls) == 4
    top = next(g for g in walls if tuple(scene.rects[scene.geom_rect[g]][:2]) == (-1, -1))
    x, _ = cell_to_world(np.array([0, 1]), sc.shape, sc.cell_size)
    assert scene.obstacle_cell(top, np.array([x, H * sc.cell_size + 0.01])) == (-1, 1)
    right = next(g for g in walls if tuple(scene.rects[scene.geom_rect[g]][2:]) == (W, W))
    _, y = cell_to_world(np.array([2, W - 1]), sc.shape, sc.cell_size)
    assert scene.obstacle_cell(right, np.array([W * sc.cell_size + 0.01, y])) == (2, W)


def test_grid_lines_lie_on_cell_borders_and_goal_markers_do_not_collide(small_scene):
    sc, scene = small_scene
    m = scene.render_model()  # decorations live in the full scene only
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    H, W = sc.shape
    c = sc.cell_size
    lines = _geom_ids(m, consts.GRID_LINE_PREFIX)
    assert len(lines) == (H + 1) + (W + 1)
    ys = sorted(d.geom_xpos[g][1] for g in lines if m.geom_size[g][0] > m.geom_size[g][1])
    xs = sorted(d.geom_xpos[g][0] for g in lines if m.geom_size[g][0] < m.geom_size[g][1])
    np.testing.assert_allclose(ys, np.arange(H + 1) * c, atol=1e-12)
    np.testing.assert_allclose(xs, np.arange(W + 1) * c, atol=1e-12)
    goals = cell_to_world(sc.goals, sc.shape, c)
    for i in range(sc.num_agents):
        g = m.geom(f"{consts.GOAL_PREFIX}{i}").id
        np.testing.assert_allclose(d.geom_xpos[g][:2], goals[i], atol=1e-12)
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        np.testing.assert_allclose(m.geom_rgba[g][:3], ROBOT_COLORS[i][:3])
    for g in lines:
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0


def test_visual_and_collision_geoms_are_separated(small_scene):
    _, scene = small_scene
    m = scene.render_model()
    for g in _geom_ids(m, "agv0/"):
        if m.geom_group[g] == consts.GROUP_VISUAL:
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        else:
            assert m.geom_group[g] == consts.GROUP_COLLISION
    caster = m.geom("agv0/caster_front").id
    assert m.geom_priority[caster] == 1 and m.geom_condim[caster] == 1


def test_any_timestep_attaches_without_option_conflicts():
    import warnings

    sc = Scenario(parse_grid(["..."]), [[0, 0]], [[0, 2]], 0.5, "dt")
    for dt in (0.002, 0.005):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # MuJoCo reports attach conflicts as UserWarning
            scene = build_scene(sc, sim_dt=dt)
            assert scene.model.opt.timestep == dt
            assert scene.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
            assert "attach" not in scene.xml.lower()


def test_scene_xml_reloads_to_the_same_model(small_scene):
    _, scene = small_scene
    m2 = mujoco.MjModel.from_xml_string(scene.xml)
    m = scene.render_model()  # the xml is the full scene (what a saved run re-renders)
    assert (m2.nq, m2.nv, m2.nu, m2.ngeom, m2.nbody) == (m.nq, m.nv, m.nu, m.ngeom, m.nbody)
    np.testing.assert_allclose(m2.qpos0, m.qpos0)
    np.testing.assert_allclose(m2.geom_size, m.geom_size)


def _drive_randomly(scene, seconds: float, seed: int) -> None:
    m, d = scene.model, scene.data
    rng = np.random.default_rng(seed)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    per = int(round(0.1 / m.opt.timestep))  # a new random command every 0.1 s
    for k in range(int(round(seconds / m.opt.timestep))):
        if k % per == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)


SCENES = [
    ("random-8-cell0.5", lambda: random_scenario(1, 8, 3, 0.2, cell_size=0.5)),
    ("random-12-cell1", lambda: random_scenario(2, 12, 8, 0.3, cell_size=1.0)),
    ("random-6-dense", lambda: random_scenario(3, 6, 6, 0.1, cell_size=0.5)),
    ("dhc-40-16", lambda: load_dhc(40, 16)[0]),
]


@pytest.mark.parametrize("name,make", SCENES, ids=[s[0] for s in SCENES])
def test_every_generated_scene_steps_one_second_of_random_wheel_commands_without_warnings(name, make):
    scene = build_scene(make())
    _drive_randomly(scene, 1.0, seed=len(name))
    d = scene.data
    assert d.time == pytest.approx(1.0)
    assert np.all(d.warning.number == 0), {
        mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(d.warning.number) if n
    }
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    # nobody fell over or sank: bases stay upright on the floor
    z = d.qpos[scene.qpos_adr + 2]
    assert np.all(np.abs(z) < 0.01)


def test_the_physics_model_is_the_full_scene_without_what_never_collides(small_scene):
    _, scene = small_scene
    m, full = scene.model, scene.render_model()
    never = (m.geom_contype == 0) & (m.geom_conaffinity == 0)
    assert not never.any() and ((full.geom_contype == 0) & (full.geom_conaffinity == 0)).sum() > 0
    # the same bodies, joints and actuators in the same order: a qpos of one is a qpos of the other
    for obj, n in ((mujoco.mjtObj.mjOBJ_BODY, "nbody"), (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
                   (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu")):  # fmt: skip
        assert getattr(m, n) == getattr(full, n)
        assert [mujoco.mj_id2name(m, obj, k) for k in range(getattr(m, n))] == [
            mujoco.mj_id2name(full, obj, k) for k in range(getattr(full, n))
        ]
    for f in ("body_mass", "body_inertia", "body_parentid", "jnt_qposadr", "dof_armature", "body_mocapid"):
        assert np.array_equal(getattr(m, f), getattr(full, f)), f
    # and the same physics, bit for bit: both step the same commands to the same states
    da, db = mujoco.MjData(m), mujoco.MjData(full)
    for model, d in ((m, da), (full, db)):
        d.ctrl[scene.act_left], d.ctrl[scene.act_right] = [4.0, -3.0, 2.0], [5.0, 3.0, 2.0]
        mujoco.mj_step(model, d, 400)
    assert np.array_equal(da.qpos, db.qpos) and np.array_equal(da.qvel, db.qvel)
    # the trace's model.xml is the full scene
    assert "gridline/" in scene.xml and "agv0/deck" in scene.xml
