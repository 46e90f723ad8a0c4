"""Scenario -> MuJoCo scene, built with ``mujoco.MjSpec``.

Contents: a floor plane (contacts with wheels and casters only) with the cell grid drawn on it as thin
visual line boxes exactly on the cell borders; obstacles as collision boxes (cells merged into
maximal row runs, then runs stacked over identical column spans, so an 80x80 map compiles to a few
hundred boxes instead of ~1900; each box's name gives its cell range); a wall around the map (the
physical border, as in the observations' default ``border="wall"``); one flat, non-colliding goal
disc per robot in its colour; N AGVs instanced from ``assets/agv/agv.xml`` with prefixes "agv{i}/",
placed on their start cells facing +x (yaw 0).  All ids the executor and audit need are resolved once here,
so the control loop never looks up a name.

Two models of one scene: ``Scene.model`` (what MuJoCo steps) holds only what collides or has mass: the floor,
obstacles and the robots' collision geoms; the full scene (robot visuals, grid lines, goal discs) is built on
demand as ``Scene.render_spec()`` for ``xml`` (the trace's model.xml) and ``render_model()`` (videos).  Both have
the same bodies and joints in the same order, so a qpos of one is a qpos of the other; geoms that never collide
cost ``mj_step`` their kinematics every step (measured on a 64-robot 33x33 warehouse: 0.81 -> 0.67 ms a physics
step without them, the same trajectories bit for bit).

Contacts are what is physical: wheels and casters with the floor (casters frictionless: condim 1 with
priority), chassis boxes with chassis boxes and with obstacle boxes; nothing else is paired (contype /
conaffinity bits in :mod:`.consts`).  Constraint islands stay on (``mjDSBL_ISLAND`` is never set: every
robot is its own island unless it touches another).  Build time is linear in the number of robots
(:func:`_fleet_spec`): 1,024 robots on a 160x160 warehouse build in about 4 s, most of it ``compile``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..frames import cell_to_world
from ..scenario import Scenario
from ..viz.palette import ROBOT_COLORS
from . import consts
from .agv import AgvParams

OBSTACLE_HEIGHT = 0.3  # m: taller than the AGV (0.13 m + lidar), low enough to see over in a video
OBSTACLE_RGBA = (0.35, 0.37, 0.42, 1.0)
FLOOR_RGBA = (0.86, 0.86, 0.84, 1.0)
LINE_RGBA = (0.55, 0.55, 0.55, 1.0)
LINE_WIDTH = 0.008  # m (visual only)
TILE = 8  # cells per side of one static obstacle body


def robot_color(i: int) -> np.ndarray:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def obstacle_rectangles(obstacles: np.ndarray) -> np.ndarray:
    """Cover obstacle cells with disjoint rectangles int[M, 4] = (row0, row1, col0, col1), inclusive.

    Row runs first, then a run is stacked onto the rectangle above it when the column span matches.
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    H, W = obstacles.shape
    padded = np.zeros((H, W + 2), dtype=np.int8)
    padded[:, 1:-1] = obstacles
    edges = np.diff(padded, axis=1)  # +1 where a run starts, -1 one past where it ends
    rects: list[list[int]] = []
    open_by_span: dict[tuple[int, int], int] = {}  # (c0, c1) -> index of the rectangle ending on the previous row
    for r in range(H):
        starts = np.flatnonzero(edges[r] == 1)
        ends = np.flatnonzero(edges[r] == -1) - 1
        now: dict[tuple[int, int], int] = {}
        for c0, c1 in zip(starts.tolist(), ends.tolist()):
            k = open_by_span.get((c0, c1))
            if k is not None and rects[k][1] == r - 1:
                rects[k][1] = r
            else:
                k = len(rects)
                rects.append([r, r, c0, c1])
            now[(c0, c1)] = k
        open_by_span = now
    return np.array(rects, dtype=np.int64).reshape(-1, 4)


@dataclass(eq=False)
class Scene:
    """A compiled scene and the ids resolved from it.

    Per robot i (arrays of length N): ``qpos_adr`` / ``qvel_adr`` of its free joint, ``body`` (base
    body id), ``body_geom`` (footprint box geom id), ``act_left`` / ``act_right`` (wheel actuators).
    Per geom: ``geom_robot`` int[ngeom] (robot index or -1) and ``geom_rect`` int[ngeom] (row of
    ``rects`` for obstacle and wall boxes, else -1).  ``rects`` int[M, 4] (row0, row1, col0, col1,
    inclusive; walls lie just outside the map).  ``xml``: the scene as MJCF (re-loadable).
    """

    scenario: Scenario
    agv: AgvParams
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    robot_names: tuple[str, ...]
    qpos_adr: np.ndarray
    qvel_adr: np.ndarray
    body: np.ndarray
    body_geom: np.ndarray
    act_left: np.ndarray
    act_right: np.ndarray
    geom_robot: np.ndarray
    geom_rect: np.ndarray
    rects: np.ndarray
    floor_geom: int
    #: builds the full scene's spec (``spec`` plus what never collides: robot visuals, grid lines, goal discs)
    full_spec: Callable[[], mujoco.MjSpec] | None = None
    _render: dict = field(default_factory=dict, repr=False)

    @property
    def num_robots(self) -> int:
        return len(self.robot_names)

    def render_spec(self) -> mujoco.MjSpec:
        """The full scene (built once, on first use); ``spec`` itself when the scene has no separate one."""
        if "spec" not in self._render:
            self._render["spec"] = self.spec if self.full_spec is None else self.full_spec()
        return self._render["spec"]

    def render_model(self) -> mujoco.MjModel:
        """The full scene compiled (videos): the physics model's bodies and joints, with the visual geoms."""
        if "model" not in self._render:
            self._render["model"] = self.render_spec().compile()
        return self._render["model"]

    @property
    def xml(self) -> str:
        return self.render_spec().to_xml()

    def robot_body_name(self, i: int) -> str:
        """Audit name of robot i's body: 'agv3/base'."""
        return f"{self.robot_names[i]}/{consts.BASE_BODY}"

    def obstacle_cell(self, geom: int, xy: np.ndarray) -> tuple[int, int]:
        """The obstacle cell of box ``geom`` nearest to world point ``xy`` (x, y)."""
        r0, r1, c0, c1 = self.rects[self.geom_rect[geom]]
        H = self.scenario.shape[0]
        c = self.scenario.cell_size
        col = int(np.clip(np.floor(xy[0] / c), c0, c1))
        row = int(np.clip(H - 1 - np.floor(xy[1] / c), r0, r1))
        return row, col


def _box(body, name: str, center_xy, half_xy, height: float, rgba, group: int, contype: int, conaffinity: int):
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[float(center_xy[0]), float(center_xy[1]), height / 2],
        size=[float(half_xy[0]), float(half_xy[1]), height / 2],
        rgba=list(rgba),
        group=group,
        contype=contype,
        conaffinity=conaffinity,
    )


def _simple_template(robot: mujoco.MjSpec) -> bool:
    """True when the asset holds only bodies, geoms, joints (sites, cameras, lights) and joint actuators."""
    extras = ("sensors", "tendons", "equalities", "excludes", "pairs", "flexes", "skins", "keys", "plugins")
    if any(len(getattr(robot, e)) for e in extras):
        return False
    return all(a.trntype == mujoco.mjtTrn.mjTRN_JOINT for a in robot.actuators)


def _subtree(body):
    """The body and every element below it (bodies depth first, then their geoms, joints, sites, ...)."""
    yield body
    for kind in ("joints", "geoms", "sites", "cameras", "lights"):
        yield from getattr(body, kind)
    for child in body.bodies:
        yield from _subtree(child)


def _fleet_spec(robot: mujoco.MjSpec, n: int) -> tuple[mujoco.MjSpec, list]:
    """A spec of ``n`` copies of the robot template, robot i's names prefixed "{i}/"; also the n base bodies.

    ``MjSpec.attach`` and every ``add_*`` cost time proportional to the size of the spec they grow (measured
    on mujoco 4.0.1: attaching the AGV once per robot took 10 ms a robot at 256 robots and 25 s for 1,024), so
    the fleet is grown by doubling: a block of 2^k robots is a copy of the 2^(k-1) block attached to itself,
    and the fleet is the blocks of n's binary digits; that is linear in n (0.2 s for 1,024 robots).  Elements
    come out robot by robot in the order of the per-robot attach (the compiled model is the same, field for
    field); the robots are then renamed "{i}/" in that order and the caller attaches the fleet once.
    """
    one = robot.copy()
    blocks = [one]  # blocks[k]: 2**k robots
    while 2 ** len(blocks) <= n:
        block = blocks[-1].copy()
        block.attach(blocks[-1].copy(), prefix=f"d{len(blocks)}/", frame=block.worldbody.add_frame())
        blocks.append(block)
    bits = [k for k in range(len(blocks) - 1, -1, -1) if n >> k & 1]
    fleet = blocks[bits[0]]
    for k in bits[1:]:
        fleet.attach(blocks[k].copy(), prefix=f"b{k}/", frame=fleet.worldbody.add_frame())
    roots = list(fleet.worldbody.bodies)  # robot order = tree order = compiled order
    per = len(robot.worldbody.bodies)
    acts = list(fleet.actuators)
    na = len(robot.actuators)
    for i in range(n):
        renamed: dict[str, str] = {}
        for top, tmpl in zip(roots[i * per : (i + 1) * per], robot.worldbody.bodies):
            for src, dst in zip(_subtree(tmpl), _subtree(top)):
                if src.name:
                    renamed[dst.name] = f"{i}/{src.name}"
                    dst.name = renamed[dst.name]
        for src, dst in zip(robot.actuators, acts[i * na : (i + 1) * na]):
            dst.name = f"{i}/{src.name}"
            dst.target = renamed[dst.target]
    return fleet, roots


def _place_robots(spec: mujoco.MjSpec, robot: mujoco.MjSpec, starts_xy: np.ndarray) -> None:
    """N copies of ``robot`` on ``starts_xy`` float[N, 2] (z 0, facing +x), named "agv{i}/..." and painted."""
    n = len(starts_xy)
    if n == 0:
        return
    coloured = set(consts.COLOURED_GEOMS) & {g.name for g in robot.geoms}  # (a physics template has no visuals)
    if not _simple_template(robot):  # sensors, tendons, ...: name references the renaming does not follow
        for i, (x, y) in enumerate(starts_xy):
            prefix = consts.ROBOT_PREFIX.format(i)
            frame = spec.worldbody.add_frame(pos=[float(x), float(y), 0.0])
            spec.attach(robot.copy(), prefix=prefix, frame=frame)  # a copy: a spec attaches by reference once
            for gname in coloured:
                spec.geom(prefix + gname).rgba = list(robot_color(i))
        return
    fleet, roots = _fleet_spec(robot, n)
    per = len(robot.worldbody.bodies)
    for k, top in enumerate(roots):
        i = k // per
        top.pos = [float(starts_xy[i, 0]), float(starts_xy[i, 1]), 0.0] + np.asarray(top.pos)
        for el in _subtree(top):
            if el.name.split("/", 1)[1] in coloured and hasattr(el, "rgba"):
                el.rgba = list(robot_color(i))
    prefix = consts.ROBOT_PREFIX.format("")
    spec.attach(fleet, prefix=prefix.removesuffix("/"), frame=spec.worldbody.add_frame())


def _new_spec(scenario: Scenario, sim_dt: float) -> mujoco.MjSpec:
    """An empty scene spec: options, render quality and the statistics the free camera frames."""
    H, W = scenario.shape
    c = scenario.cell_size
    spec = mujoco.MjSpec()
    spec.modelname = f"tirl_phys {scenario.name}"
    spec.compiler.degree = False
    spec.option.timestep = float(sim_dt)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # visual quality settings that keep CPU (llvmpipe) rendering at interactive rates
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 1024
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.stat.center = [W * c / 2, H * c / 2, 0.0]
    spec.stat.extent = float(max(H, W) * c)
    return spec


def _add_floor_light_camera(world, H: int, W: int, c: float) -> None:
    # floor: only wheels and casters touch it (FLOOR_BIT); margin of one cell around the map.  The chassis box
    # (15 mm above the floor) is not paired with it: a box-plane test per robot and physics step that never
    # finds a contact while a robot stands (a robot that tips over shows in the monitor's tilt instead)
    world.add_geom(
        name=consts.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[W * c / 2, H * c / 2, 0.0],
        # size[2] is the plane's render tessellation spacing: at the cell size, not 5 cm, it is a few
        # hundred quads instead of ~200k on 40x40 (about 40 ms a frame on llvmpipe)
        size=[W * c / 2 + 2 * c, H * c / 2 + 2 * c, c],
        rgba=list(FLOOR_RGBA),
        contype=0,
        conaffinity=consts.FLOOR_BIT,
        group=consts.GROUP_SCENE,
    )
    world.add_light(
        name="sun",
        pos=[W * c / 2, H * c / 2, 10.0],
        dir=[0.3, 0.2, -1.0],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=False,
    )
    fovy = 45.0
    cam_h = 0.55 * max(H, W) * c / np.tan(np.radians(fovy / 2)) + OBSTACLE_HEIGHT
    world.add_camera(name="overview", pos=[W * c / 2, H * c / 2, cam_h], fovy=fovy)


def _add_grid_lines(body, H: int, W: int, c: float) -> None:
    """Grid lines on the cell borders (visual; thin boxes 1 mm above the floor)."""
    line_h = 0.001
    for k in range(H + 1):
        y = k * c
        _box(
            body,
            f"{consts.GRID_LINE_PREFIX}h{k}",
            (W * c / 2, y),
            (W * c / 2, LINE_WIDTH / 2),
            2 * line_h,
            LINE_RGBA,
            consts.GROUP_SCENE,
            0,
            0,
        )
    for k in range(W + 1):
        x = k * c
        _box(
            body,
            f"{consts.GRID_LINE_PREFIX}v{k}",
            (x, H * c / 2),
            (LINE_WIDTH / 2, H * c / 2),
            2 * line_h,
            LINE_RGBA,
            consts.GROUP_SCENE,
            0,
            0,
        )


def _add_obstacles(world, scenario: Scenario) -> tuple[np.ndarray, list]:
    """Obstacles and the border wall: collision boxes robots' bodies hit (BODY_BIT) -> (rectangles, geoms)."""
    H, W = scenario.shape
    c = scenario.cell_size
    rects = obstacle_rectangles(scenario.obstacles)
    walls = np.array([[-1, -1, -1, W], [H, H, -1, W], [0, H - 1, -1, -1], [0, H - 1, W, W]], dtype=np.int64)
    all_rects = np.concatenate([rects, walls])
    # Obstacles are spread over static "tile" bodies of TILE x TILE cells: the broadphase then pairs a
    # robot only with the tiles near it, where one world body holding every box is paired with every
    # robot body (measured on DHC 80x80 with 64 robots: collision 640 -> 226 us per physics step).
    tiles: dict[tuple[int, int], object] = {}
    rect_geoms = []
    for k, (r0, r1, c0, c1) in enumerate(all_rects.tolist()):
        key = ((r0 + r1) // 2 // TILE, (c0 + c1) // 2 // TILE)
        if key not in tiles:
            tiles[key] = world.add_body(name=f"{consts.OBSTACLE_PREFIX}tile{key[0]}_{key[1]}")
        lo = cell_to_world(np.array([r1, c0]), (H, W), c) - c / 2  # bottom-left corner (x, y)
        hi = cell_to_world(np.array([r0, c1]), (H, W), c) + c / 2
        kind = "wall" if k >= len(rects) else "box"
        name = f"{consts.OBSTACLE_PREFIX}{kind}{k}_r{r0}-{r1}_c{c0}-{c1}"
        g = _box(
            tiles[key],
            name,
            (lo + hi) / 2,
            (hi - lo) / 2,
            OBSTACLE_HEIGHT,
            OBSTACLE_RGBA,
            consts.GROUP_SCENE,
            0,
            consts.BODY_BIT,
        )
        rect_geoms.append(g)
    return all_rects, rect_geoms


def _add_goal_markers(body, scenario: Scenario) -> None:
    """Goal markers: flat discs in the robot's colour, never in contact."""
    goals_xy = cell_to_world(scenario.goals, scenario.shape, scenario.cell_size)
    for i, (x, y) in enumerate(goals_xy):
        rgba = robot_color(i).copy()
        rgba[3] = 0.55
        body.add_geom(
            name=f"{consts.GOAL_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=[float(x), float(y), 0.002],
            size=[0.3 * scenario.cell_size, 0.001, 0],
            rgba=list(rgba),
            contype=0,
            conaffinity=0,
            group=consts.GROUP_MARKERS,
        )


def _physics_template(robot: mujoco.MjSpec) -> mujoco.MjSpec:
    """The robot asset without the geoms that never collide, unless that changes a body's mass or inertia (a
    visual geom with density and no ``inertial`` element): then the asset as it is."""
    stripped = robot.copy()
    for g in [g for g in stripped.geoms if g.contype == 0 and g.conaffinity == 0]:
        stripped.delete(g)
    a, b = robot.copy().compile(), stripped.copy().compile()
    same = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("body_mass", "body_inertia", "body_ipos"))
    return stripped if same else robot


def _allow_sleep(spec: mujoco.MjSpec) -> None:
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    for b in spec.worldbody.bodies:
        if b.name.startswith(consts.ROBOT_PREFIX.format("").rstrip("/")) and b.name.endswith("/" + consts.BASE_BODY):
            b.sleep = mujoco.mjtSleepPolicy.mjSLEEP_ALLOWED  # actuated trees never sleep unless allowed


def build_scene(
    scenario: Scenario,
    agv: AgvParams | None = None,
    sim_dt: float = 0.005,
    check_fit: bool = True,
    sleep: bool = False,
) -> Scene:
    """The MuJoCo scene of ``scenario`` with one ``agv`` per robot.

    ``sleep``: robots that stand still fall asleep (``mjENBL_SLEEP``, each robot's tree allowed to sleep
    although it is actuated; MuJoCo then skips it until a contact or the executor wakes it): a robot at rest
    costs almost nothing (measured, 256 robots on 64x64: 3.6 ms a physics step awake, 0.5 ms asleep).

    ``sim_dt`` is the physics timestep written into the model (the executor passes its setting).
    ``check_fit``: refuse (InputError) an AGV whose footprint is not safe on the scenario's cells
    (:meth:`AgvParams.check_fits`); False only to study unsafe footprints.
    """
    agv = agv or AgvParams()
    if check_fit:
        agv.check_fits(scenario.cell_size)
    spec, all_rects, rect_geoms = scene_spec(scenario, agv, sim_dt, sleep, visual=False)
    names = [consts.ROBOT_PREFIX.format(i).rstrip("/") for i in range(scenario.num_agents)]
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = _scene(scenario, agv, spec, model, data, names, all_rects, rect_geoms)
    scene.full_spec = lambda: scene_spec(scenario, agv, sim_dt, sleep, visual=True)[0]
    return scene


def scene_spec(scenario: Scenario, agv: AgvParams, sim_dt: float, sleep: bool, visual: bool):
    """The scene's spec -> (spec, obstacle rectangles, their geoms); ``visual``: with the geoms that never
    collide (robot visuals, grid lines, goal discs), else only what MuJoCo's physics needs."""
    H, W = scenario.shape
    c = scenario.cell_size
    spec = _new_spec(scenario, sim_dt)
    world = spec.worldbody
    _add_floor_light_camera(world, H, W, c)
    if visual:  # in the world body: the full scene is only rendered, and so keeps the physics model's bodies
        _add_grid_lines(world, H, W, c)
    all_rects, rect_geoms = _add_obstacles(world, scenario)
    if visual:
        _add_goal_markers(world, scenario)

    # robots: the asset instanced once per robot (grown by doubling, then attached once)
    robot_spec = mujoco.MjSpec.from_file(agv.xml)
    if not visual:
        robot_spec = _physics_template(robot_spec)
    starts_xy = cell_to_world(scenario.starts, (H, W), c)
    _place_robots(spec, robot_spec, starts_xy)
    if sleep:
        _allow_sleep(spec)
    return spec, all_rects, rect_geoms


def _scene(scenario: Scenario, agv: AgvParams, spec, model, data, names: list[str], all_rects, rect_geoms) -> Scene:
    """The compiled model's index tables for the executors, the monitor and the audit."""

    def gid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

    N = scenario.num_agents
    root = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}/{consts.ROOT_JOINT}") for n in names]
    body = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{n}/{consts.BASE_BODY}") for n in names])
    geom_robot = np.full(model.ngeom, -1, dtype=np.int64)
    # every geom in a robot's subtree belongs to that robot
    root_of_body = model.body_rootid
    body_to_robot = np.full(model.nbody, -1, dtype=np.int64)
    body_to_robot[body] = np.arange(N)
    geom_robot[:] = body_to_robot[root_of_body[model.geom_bodyid]]
    geom_rect = np.full(model.ngeom, -1, dtype=np.int64)
    for k, g in enumerate(rect_geoms):
        geom_rect[gid(g.name)] = k
    act = lambda n, a: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}/{a}")  # noqa: E731
    return Scene(
        scenario=scenario,
        agv=agv,
        spec=spec,
        model=model,
        data=data,
        robot_names=tuple(names),
        qpos_adr=model.jnt_qposadr[root].astype(np.int64),
        qvel_adr=model.jnt_dofadr[root].astype(np.int64),
        body=body.astype(np.int64),
        body_geom=np.array([gid(f"{n}/{consts.BODY_GEOM}") for n in names], dtype=np.int64),
        act_left=np.array([act(n, consts.WHEEL_ACTUATORS[0]) for n in names], dtype=np.int64),
        act_right=np.array([act(n, consts.WHEEL_ACTUATORS[1]) for n in names], dtype=np.int64),
        geom_robot=geom_robot,
        geom_rect=geom_rect,
        rects=all_rects,
        floor_geom=gid(consts.FLOOR_GEOM),
    )
