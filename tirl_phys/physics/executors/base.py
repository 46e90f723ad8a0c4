"""The shared step machinery of every executor (lockstep, adg, orca): one scenario's robots in MuJoCo.

:class:`Executor` owns the scene, the sensing (true pose, the fleet's estimate), the tracking controller and
the actuation delay line, the physics step with its contact scan and safety monitor, the trace record and
the trace itself; a concrete executor only decides *what* references the robots follow.
:class:`GridExecutor` adds what the two grid executors share: the closed decision loop of a policy
(observe, decide, apply the step rules, execute the step) and the plan check before any robot moves.

Time: physics steps of ``sim_dt``; the controller runs every ``control_dt`` (a whole multiple);
samples are recorded every ``record_dt`` (at the first physics step at or after each sample time).
Every physics step is scanned for robot-robot and robot-obstacle contacts, and the safety monitor
(:mod:`..monitor`) measures footprint clearances at every physics step.

A :class:`~..fleet.Fleet` (``fleet=``) makes the robots imperfect while the executor stays unaware: each
robot runs its own scaled limits and start delays, its servos are weaker or stronger and see its commands
through a delay line, the wheel-floor friction is its own, and the controller, the cell mapping and the
settle check see the localisation's estimate (never the true pose) when one is set.  An ideal fleet (or
none) runs exactly the historical code path.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from tqdm import tqdm

from ...distance import UNREACHABLE, distance_tables
from ...errors import InputError
from ...frames import cell_to_world, world_to_cell
from ...identity import check_identity
from ...judge import executable_violations
from ...judge import validate as judge_plan
from ...observation import BatchObserver
from ...plan import Plan
from ...rollout import decision_step, new_decision_state, rollout
from ...rules import default_max_steps
from ...scenario import Scenario
from ..agv import AgvParams
from ..control import Gains, tracking_errors, wheel_command, yaw_from_quat
from ..fleet import Fleet, apply_fleet
from ..localisation import make_estimator
from ..monitor import Monitor
from ..motion import Limits
from ..scene import Scene, build_scene
from ..trace import ContactEvent, PhysicsTrace


@dataclass(frozen=True)
class ExecutorConfig:
    """Settings of the physical execution (SI units: s, m, rad).

    sim_dt: physics timestep; control_dt: controller period (a whole multiple of sim_dt);
    record_dt: trace sampling period.  v_max/a_max/jerk_max: straight-move limits (m/s, m/s^2, m/s^3);
    omega_max/alpha_max/angular_jerk_max: in-place turn limits (rad/s, rad/s^2, rad/s^3).
    gains: tracking feedback.  settle_position/settle_heading: a robot has settled when its position
    and heading errors to the step's final pose are below these; step_timeout: longest hold after the
    reference motion before the next decision anyway.  cell_tolerance: largest distance from a cell
    centre at which a robot still counts as being on that cell.  max_steps: decision-step limit
    (None: the grid world's, 256 / 386).  allow_reverse: a robot that must go the way it faces away
    from drives backwards instead of turning 180 degrees (diff-drive AGVs are bidirectional).
    check_fit: refuse an AGV too large for the cells (False only to study unsafe footprints).
    sleep: robots standing still sleep in MuJoCo (``build_scene(sleep=True)``) and are woken when commanded
    (a wheel command above ``WAKE_BELOW`` rad/s); off by default (the historical, bit-identical physics).
    With it a holding robot parks as a real AGV does once it is in position: while its reference stays at rest
    and its estimated along-track and heading errors have come within ``PARK_WINDOW`` of the settle
    tolerances, its drives get zero speed (no answer to the floor codes' reading noise), so it can sleep; it
    unparks when the reference moves or the estimate leaves the settle tolerances.
    """

    sim_dt: float = 0.005
    control_dt: float = 0.01
    record_dt: float = 1.0 / 30.0
    v_max: float = 0.5
    a_max: float = 1.0
    jerk_max: float = 5.0
    omega_max: float = 1.5
    alpha_max: float = 3.0
    angular_jerk_max: float = 15.0
    gains: Gains = field(default_factory=Gains)
    settle_position: float = 0.005
    settle_heading: float = math.radians(1.0)
    cell_tolerance: float = 0.05
    step_timeout: float = 2.0
    max_steps: int | None = None
    allow_reverse: bool = True
    check_fit: bool = True
    sleep: bool = False

    def __post_init__(self) -> None:
        for name in ("sim_dt", "control_dt", "record_dt", "settle_position", "settle_heading", "cell_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"executor setting {name} must be a positive number, got {v!r}")
        ratio = self.control_dt / self.sim_dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise InputError(
                f"control_dt {self.control_dt:g} s is not a whole multiple of sim_dt {self.sim_dt:g} s "
                f"(ratio {ratio:.6g})"
            )
        if self.step_timeout < 0:
            raise InputError(f"step_timeout must be >= 0, got {self.step_timeout!r}")
        if self.max_steps is not None and self.max_steps < 0:
            raise InputError(f"max_steps must be >= 0, got {self.max_steps!r}")
        try:
            self.linear_limits()
            self.angular_limits()
        except ValueError as exc:
            raise InputError(str(exc)) from None

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control_dt / self.sim_dt))

    def linear_limits(self) -> Limits:
        return Limits(self.v_max, self.a_max, self.jerk_max)

    def angular_limits(self) -> Limits:
        return Limits(self.omega_max, self.alpha_max, self.angular_jerk_max)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if not self.sleep:  # the historical physics: listed only when on, so earlier runs' settings compare equal
            del d["sleep"]
        return d


#: rad/s: a wheel command at most this small leaves a sleeping robot asleep (ExecutorConfig.sleep)
WAKE_BELOW = 1e-3
#: A holding robot parks (zero wheel commands) once its estimated errors are within this fraction of the settle
#: tolerances, and stays parked until its reference moves or its estimate leaves the settle tolerances: an
#: in-position window inside the settle test, so a parked robot has always settled; with the realistic fleet's
#: floor-code noise (1 mm, 0.2 deg) the estimate leaves the tolerances only when the robot is really off its pose.
PARK_WINDOW = 0.5

MONITOR_ARRAYS = ("clearance", "clearance_pair", "obstacle_clearance", "obstacle_robot", "tilt", "slip")


class Executor:
    """Runs one scenario's robots in MuJoCo; every ``run`` call starts from the scenario's start cells.

    Subclasses set ``kind`` (the name the registry lists them by) and implement :meth:`run`; :meth:`reference`
    is the grid plan a run is compared with (None: the executor has no discrete steps)."""

    #: the name ``--executor`` selects this class by (see :mod:`.registry`)
    kind = ""

    def __init__(
        self,
        scenario: Scenario,
        config: ExecutorConfig | None = None,
        agv: AgvParams | None = None,
        fleet: Fleet | None = None,
    ):
        self.scenario = scenario
        self.config = config or ExecutorConfig()
        cfg = self.config
        agv = agv or AgvParams()
        if cfg.v_max > agv.max_speed():
            raise InputError(f"v_max {cfg.v_max:g} m/s exceeds what the AGV's wheels allow ({agv.max_speed():g} m/s)")
        self.scene: Scene = build_scene(scenario, agv, sim_dt=cfg.sim_dt, check_fit=cfg.check_fit, sleep=cfg.sleep)
        self.agv = agv
        self.model: mujoco.MjModel = self.scene.model
        self.data: mujoco.MjData = self.scene.data
        sc = self.scene
        N = sc.num_robots
        self._qidx = sc.qpos_adr[:, None] + np.arange(7)  # [N, 7] free-joint qpos (x y z qw qx qy qz)
        self._act = np.stack([sc.act_left, sc.act_right], axis=1)  # [N, 2]
        # geoms whose contacts matter: robot chassis boxes (the only robot geoms that touch robots/obstacles)
        self._watch = np.zeros(self.model.ngeom, dtype=bool)
        self._watch[sc.body_geom] = True
        self._N = N
        self._xml: str | None = None
        self._pose_at: float | None = None  # sim time of the cached pose (see _pose)
        wheel_joint = self.model.actuator_trnid[self._act, 0]  # [N, 2] the hinge each wheel servo drives
        self._wheel_qadr = self.model.jnt_qposadr[wheel_joint]  # [N, 2] wheel angles (the odometry's encoders)
        self._wheel_vadr = self.model.jnt_dofadr[wheel_joint]
        self._vidx = sc.qvel_adr[:, None] + np.arange(6)  # [N, 6]
        self.monitor = Monitor(
            scenario, agv.half_length, agv.half_width, agv.wheel_radius, agv.track, 2 * agv.max_speed() * cfg.sim_dt
        )
        if fleet is not None and fleet.num_robots != N:
            raise InputError(f"the fleet has {fleet.num_robots} robots, the scenario {N}")
        # an ideal fleet is no fleet: the historical code path, bit for bit
        self.fleet: Fleet | None = None if fleet is None or fleet.is_ideal else fleet
        if self.fleet is not None:
            apply_fleet(self.model, sc, self.fleet)
        self.safety = None  # the safety layer: tirl_phys.physics.safety.attach (None: no scanner, today's executor)

    # ------------------------------------------------------------------ public
    @property
    def model_xml(self) -> str:
        if self._xml is None:
            self._xml = self.scene.xml
        return self._xml

    def run(self, *, policy=None, plan: Plan | None = None, seed: int = 0, max_steps: int | None = None,
            progress: bool = False) -> PhysicsTrace:  # fmt: skip
        """Execute the scenario (with ``policy`` or ``plan`` where the executor takes one) -> its trace."""
        raise NotImplementedError

    def reference(self, trace: PhysicsTrace, *, policy=None, plan: Plan | None = None, seed: int = 0) -> Plan | None:
        """The grid plan the run's cells must equal (None: nothing to compare with)."""
        return None

    # ------------------------------------------------------------------ setup
    def video_view(self, trace: PhysicsTrace) -> PhysicsTrace:
        """The trace as the video should caption it (the trace itself unless the executor has no grid steps)."""
        return trace

    def _limit(self, max_steps: int | None) -> int:
        if max_steps is not None:
            return int(max_steps)
        if self.config.max_steps is not None:
            return int(self.config.max_steps)
        return default_max_steps(self.scenario.shape)

    def _reset(self, progress: bool, total: int, unit: str = "step", estimate: bool = False) -> None:
        """Start a run from the start cells; ``total``: the progress bar's length (with ``estimate``: a limit,
        and the bar starts at the longest shortest path instead, growing past it when the run takes longer)."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._pose_at = None  # the cached pose belongs to the previous run
        N = self._N
        self._yaw = np.zeros(N)  # nominal heading of each robot (the scene places them facing +x)
        self._failure = ""
        self._step = 0
        self._physics_wall = 0.0  # s spent inside mj_step (the rest is control, sensing, logging)
        self._wall0 = time.perf_counter()
        self._next_record = 0.0
        keys = ("time", "step", "robot_step", "pose", "est_pose", "ref_pose", "qpos", *MONITOR_ARRAYS)
        self._rec = {k: [] for k in keys}
        self._step_start: list[float] = []
        self._settle: list[float] = []
        self._events: list[ContactEvent] = []
        self._active: dict[tuple, dict] = {}
        xy = cell_to_world(self.scenario.starts, self.scenario.shape, self.scenario.cell_size)
        self._ref_now = np.concatenate([xy, self._yaw[:, None]], axis=1)  # [N, 3]
        self._tree = self.model.body_treeid[self.scene.body]  # [N] each robot's kinematic tree (what MuJoCo sleeps)
        self._parked = np.zeros(N, dtype=bool)  # robots holding still in position (config.sleep: _park)
        self._park_ref = np.full((N, 3), np.nan)  # the last period's references (nan: none yet)
        self.monitor.reset()
        self.monitor.physics_step(self._pose())
        fl = self.fleet
        self._estimator = make_estimator(fl, self._pose(), self.agv, self.scenario)
        self._events_rng = fl.rng("events") if fl is not None else None
        self._pauses = 0  # random pauses that happened (fleet pause_probability)
        if fl is not None:
            lag = np.rint(fl.latency / self.config.control_dt).astype(np.int64)  # [N] control periods
            self._lag = lag
            self._delay_line = np.zeros((int(lag.max()) + 1, N, 2))  # ring buffer of wheel commands
            self._tick = 0
        if self.safety is not None:
            self.safety.reset()  # the safety layer (tirl_phys.physics.safety), when one is attached
        # physics steps may run in one mj_step(nstep) call while the monitor proves nothing is within reach: only
        # when the watched contacts are the chassis boxes the monitor bounds (no unplanned obstacles in the scene)
        self._batch_ok = self.safety is None or not getattr(self.safety, "drops", ())
        self._timestep = float(self.model.opt.timestep)
        self._check_contacts()  # robots placed overlapping touch before the first physics step
        self._record()
        self._bar = None
        if progress:
            if estimate:
                total = min(total, self._estimated_steps())
            self._bar = tqdm(total=max(int(total), 1), unit=unit, desc=f"physics {self.scenario.name}", leave=False)

    # ------------------------------------------------------------------ sensing
    def _pose(self) -> np.ndarray:
        """Measured poses float[N, 3] (x, y, yaw); computed once per physics step (the monitor, the controller,
        the estimator and the record all read it), so callers must not write into it."""
        t = self.data.time
        if self._pose_at != t:
            q = self.data.qpos[self._qidx]  # [N, 7]
            pose = np.empty((self._N, 3))
            pose[:, :2] = q[:, :2]
            pose[:, 2] = yaw_from_quat(q[:, 3:7])
            self._q_now, self._pose_now, self._pose_at = q, pose, t
        return self._pose_now

    def _sensed(self) -> np.ndarray:
        """The poses the controller believes float[N, 3]: the estimator's, or the true ones without one."""
        return self._pose() if self._estimator is None else self._estimator.pose

    def _step_done(self) -> None:
        """A decision step (lockstep, adg policy mode) or a nominal cell-move period (orca) ended: count it."""
        self._step += 1
        if self._bar is not None:
            self._advance_bar(1)
            self._bar.set_postfix(sim=f"{self.data.time:.1f}s", refresh=False)

    def _advance_bar(self, n: int) -> None:
        """Count ``n`` units on the progress bar; an estimated total grows when the run takes longer."""
        bar = self._bar
        if bar.n + n > bar.total:
            bar.total = bar.n + n
        bar.update(n)

    def _estimated_steps(self) -> int:
        """The longest shortest path of any robot (cell moves): the progress bar's total when no plan gives it."""
        sc = self.scenario
        dist = distance_tables(sc.obstacles, sc.goals)  # [N, H, W]
        d = dist[np.arange(sc.num_agents), sc.starts[:, 0], sc.starts[:, 1]]
        return int(d[d < UNREACHABLE].max(initial=1))

    def _track(self, ref: np.ndarray, vel: np.ndarray) -> None:
        """Follow references float[J, N, 3] / velocities float[J, N, 2] sampled every sim_dt."""
        sub = self.config.substeps
        steps = ref.shape[0] - 1
        pad = (-steps) % sub  # hold the final (rest) sample to finish the last control period
        if pad:
            ref = np.concatenate([ref, np.repeat(ref[-1:], pad, axis=0)])
            vel = np.concatenate([vel, np.zeros((pad,) + vel.shape[1:])])
        for j in range(0, ref.shape[0] - 1, sub):
            self._command(ref[j], vel[j])
            self._steps(sub, ref[j + 1 : j + sub + 1].__getitem__)

    def _command(self, ref: np.ndarray, vel: np.ndarray, ahead: tuple | None = None) -> None:
        """One control period: sense (estimator), monitor tilt / slip, command the wheels (through the delay line).

        With a safety layer: its one call per period (scanner, safety functions, the estimate predicted over the
        nominal actuation delay); ``ahead``: the reference that far ahead, which the command is for."""
        agv, d = self.agv, self.data
        pose = self._pose()
        if self._estimator is not None:
            self._estimator.update(pose, d.qpos[self._wheel_qadr])
        cs = self.monitor.control_step(self._q_now, d.qvel[self._vidx], d.qvel[self._wheel_vadr], pose[:, 2])
        sensed = self._sensed()
        if self.safety is not None:
            sensed = self.safety.control_period(sensed, ref, vel)
            if ahead is not None and self.safety.enabled:
                ref, vel = ahead[0], ahead[1] * self.safety.rate[:, None]
        # the monitor's cos / sin of the true yaw serve the controller when it steers on the true pose
        cs = cs if sensed is pose else None
        errors = tracking_errors(sensed, ref, cs) if self.config.sleep else None  # the controller's and parking's
        wheels = wheel_command(sensed, ref, vel, self.config.gains, agv.wheel_radius, agv.track, agv.max_wheel_speed,
                               cs, errors)  # fmt: skip
        if errors is not None:
            self._park(errors, ref, vel, wheels)
        self._drive(wheels)

    def _park(self, errors: tuple, ref: np.ndarray, vel: np.ndarray, wheels: np.ndarray) -> None:
        """Zero the wheel commands float[N, 2] (in place) of the parked robots: reference at rest and unchanged
        since the last period, and the estimate in position (:data:`PARK_WINDOW`) now, or within the settle
        tolerances since the robot parked.  ``errors``: the estimate's ``tracking_errors`` to ``ref``."""
        cfg = self.config
        rest = ~vel.any(axis=1) & (ref == self._park_ref).all(axis=1)  # [N]
        parked = self._parked & rest
        ask = np.flatnonzero(rest)
        if len(ask):
            along, heading = np.abs(errors[0][ask]), np.abs(errors[2][ask])
            # hysteresis: park inside the window, stay parked until the estimate leaves the settle tolerances (a
            # floor code that shows the robot off its pose unparks it, and the hold corrects it)
            near = (along < PARK_WINDOW * cfg.settle_position) & (heading < PARK_WINDOW * cfg.settle_heading)
            inside = (along < cfg.settle_position) & (heading < cfg.settle_heading)
            parked[ask] = (parked[ask] & inside) | near
        self._parked = parked
        self._park_ref = ref.copy()
        wheels[parked] = 0.0

    def _drive(self, wheels: np.ndarray) -> None:
        """Wheel speed commands float[N, 2] to the servos, through the fleet's actuation delay line when it has one."""
        if self.fleet is not None:
            # actuation latency: robot i's servos get the command issued lag[i] control periods ago
            line = self._delay_line
            L = len(line)
            line[self._tick % L] = wheels
            issued, wheels = wheels, line[(self._tick - self._lag) % L, np.arange(self._N)]
            self._tick += 1
        else:
            issued = wheels
        if self.safety is not None:
            wheels = self.safety.drive(issued, wheels)  # drive-side: the safe speed limit, past the delay line
        if self.config.sleep:
            self._wake(wheels)
        self.data.ctrl[self._act] = wheels

    def _wake(self, wheels: np.ndarray) -> None:
        """Wake the sleeping robots whose servos get a command: MuJoCo wakes a tree whose qvel is written (a
        nudge of 1e-12 rad/s on its yaw rate); a sleeping robot's tiny feedback commands are left unapplied."""
        wake = (self.data.tree_awake[self._tree] == 0) & (np.abs(wheels).max(axis=1) > WAKE_BELOW)
        if wake.any():
            self.data.qvel[self._vidx[wake, 5]] += 1e-12

    def _steps(self, count: int, ref_at) -> None:
        """``count`` physics steps of one control period (the commands stay as they are); ``ref_at(s)``: the
        reference at step s (0-based), asked for just before the step runs and recorded if that step records.

        Steps after which nothing is due (no monitor check, no sample, no contact open) run in one
        ``mj_step(nstep)`` call: the same physics, step for step, without Python between them."""
        s = 0
        while s < count:
            k = self._free_steps(count - s)
            if k:
                t0 = time.perf_counter()
                mujoco.mj_step(self.model, self.data, k)
                self._physics_wall += time.perf_counter() - t0
                self.monitor.skip(k)
                s += k
            else:
                self._physics_step(ref_at(s))
                s += 1

    def _free_steps(self, limit: int) -> int:
        """How many of the next ``limit`` physics steps need nothing after them: the monitor skips them (every
        footprint provably farther than its exact band from everything, so no chassis contact can begin), no
        contact is open and no sample falls due (MuJoCo advances time by adding the timestep, as here)."""
        if self._active or not self._batch_ok:
            return 0
        n = min(limit, self.monitor.free_steps(self._N))
        t, dt, due = float(self.data.time), self._timestep, self._next_record - 1e-9
        k = 0
        while k < n:
            t += dt
            if t >= due:
                break
            k += 1
        return k

    def _physics_step(self, ref_now: np.ndarray) -> None:
        m, d = self.model, self.data
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        self._physics_wall += time.perf_counter() - t0
        self.monitor.physics_step(self._pose())
        self._check_contacts()
        if d.time >= self._next_record - 1e-9:
            self._ref_now = ref_now
            self._record()

    # ------------------------------------------------------------------ logging
    def _record(self) -> None:
        d, r = self.data, self._rec
        pose = self._pose()
        r["time"].append(float(d.time))
        r["step"].append(self._step)
        r["pose"].append(pose)
        r["ref_pose"].append(self._ref_now.copy())
        r["qpos"].append(d.qpos.copy())
        r["robot_step"].append(self._robot_steps())
        r["est_pose"].append(np.array(self._sensed(), copy=True))
        self.monitor.physics_step(pose, exact=True)
        m = self.monitor.take()  # extremes over every physics step since the previous sample
        r["clearance"].append(m["clearance"])
        r["clearance_pair"].append(m["pair"])
        r["obstacle_clearance"].append(m["obstacle"])
        r["obstacle_robot"].append(m["obstacle_robot"])
        r["tilt"].append(m["tilt"])
        r["slip"].append(m["slip"])
        if self.safety is not None:
            self.safety.record(r)  # the clearance to unplanned obstacles joins the sample's obstacle clearance
        self._next_record += self.config.record_dt

    def _check_contacts(self) -> None:
        d = self.data
        # fast path: no chassis box in any contact (wheels/casters on the floor only)
        if d.ncon and self._watch[d.contact.geom].any():
            self._scan_contacts()
        elif self._active:
            self._close_contacts(set())

    def _scan_contacts(self) -> None:
        sc, d = self.scene, self.data
        n = d.ncon
        con = d.contact
        geom = np.asarray(con.geom[:n])
        dist = np.asarray(con.dist[:n])
        pos = np.asarray(con.pos[:n])
        ra, rb = sc.geom_robot[geom[:, 0]], sc.geom_robot[geom[:, 1]]
        oa, ob = sc.geom_rect[geom[:, 0]], sc.geom_rect[geom[:, 1]]
        not_floor = (geom[:, 0] != sc.floor_geom) & (geom[:, 1] != sc.floor_geom)
        rr = (ra >= 0) & (rb >= 0) & (ra != rb) & not_floor
        ro = (((ra >= 0) & (ob >= 0)) | ((rb >= 0) & (oa >= 0))) & not_floor
        seen: set[tuple] = set()
        for k in np.flatnonzero(rr | ro):
            if rr[k]:
                i, j = sorted((int(ra[k]), int(rb[k])))
                key = ("robot-robot", i, j)
            else:
                i, g = (int(ra[k]), int(geom[k, 1])) if ra[k] >= 0 else (int(rb[k]), int(geom[k, 0]))
                key = ("robot-obstacle", i, g)
            depth = max(0.0, -float(dist[k]))
            seen.add(key)
            ev = self._active.get(key)
            if ev is None:
                if key[0] == "robot-robot":
                    other = sc.robot_body_name(key[2])
                else:
                    r_, c_ = sc.obstacle_cell(key[2], pos[k])
                    other = f"obstacle({r_},{c_})"
                ev = {
                    "time": float(d.time),
                    "step": self._step,
                    "kind": key[0],
                    "body_a": sc.robot_body_name(key[1]),
                    "body_b": other,
                    "depth": -1.0,
                    "position": (0.0, 0.0, 0.0),
                }
                self._active[key] = ev
            if depth > ev["depth"]:
                ev["depth"] = depth
                ev["position"] = tuple(float(v) for v in pos[k])
            ev["last"] = float(d.time)
        self._close_contacts(seen)

    def _close_contacts(self, keep: set) -> None:
        for key in [k for k in self._active if k not in keep]:
            ev = self._active.pop(key)
            last = ev.pop("last")
            self._events.append(ContactEvent(**ev, duration=last - ev["time"] + self.config.sim_dt))

    def _robot_steps(self) -> np.ndarray:
        """int[N]: the plan step each robot is executing (the executor's one step: a global clock)."""
        return np.full(self._N, self._step, dtype=np.int64)

    def _true_cells(self) -> np.ndarray:
        """Cells int[N, 2] under the robots' TRUE poses (MuJoCo's): what the verdict is judged on."""
        sc = self.scenario
        return world_to_cell(self._pose()[:, :2], sc.shape, sc.cell_size)[0]

    def _finish(self, plan: Plan, mode: str, info: dict, estimated: np.ndarray | None = None) -> PhysicsTrace:
        """The trace; ``plan``: the cells the robots truly stood on; ``estimated``: int[T+1, N, 2], the cells the
        robots believed they stood on (their localisation's), compared with the truth and kept when they differ."""
        self._close_contacts(set())
        if self._bar is not None:
            self._bar.total = self._bar.n  # the run is over: the bar ends full, whatever the estimate was
            self._bar.refresh()
            self._bar.close()
        r = self._rec
        sc = self.scenario
        N = self._N
        unsettled = [t for t, s in enumerate(self._settle) if s >= self.config.step_timeout - 1e-9]
        info = {
            **info,
            "config": self.config.to_dict(),
            "agv": self.agv.xml,
            "agv_footprint": [self.agv.half_length, self.agv.half_width],
            "unsettled_steps": unsettled,
            "sim_time": float(self.data.time),
            "wall_s": time.perf_counter() - self._wall0,
            "physics_wall_s": self._physics_wall,
            "executor": self.kind,
            "fleet": None if self.fleet is None else self.fleet.to_dict(),
            "pauses": self._pauses,
        }
        if estimated is not None:
            info["localisation"] = localisation_record(plan.positions, estimated)
        if self.safety is not None:
            info["safety"] = self.safety.report(float(self.data.time))
        success = not self._failure and bool(np.all(plan.positions[-1] == sc.goals))
        pose, ref_pose = np.array(r["pose"]).reshape(-1, N, 3), np.array(r["ref_pose"]).reshape(-1, N, 3)
        return PhysicsTrace(
            scenario=sc,
            robot_names=self.scene.robot_names,
            sim_dt=self.config.sim_dt,
            control_dt=self.config.control_dt,
            record_dt=self.config.record_dt,
            time=np.array(r["time"]),
            step=np.array(r["step"], dtype=np.int64),
            pose=pose,
            ref_pose=ref_pose,
            qpos=np.array(r["qpos"]).reshape(-1, self.model.nq),
            clearance=np.array(r["clearance"]),
            clearance_pair=np.array(r["clearance_pair"], dtype=np.int64).reshape(-1, 2),
            obstacle_clearance=np.array(r["obstacle_clearance"]),
            obstacle_robot=np.array(r["obstacle_robot"], dtype=np.int64),
            tilt=np.array(r["tilt"]),
            slip=np.array(r["slip"]),
            # distance to the reference at each sample, for all samples at once (the same numbers as per sample)
            track_error=np.linalg.norm(pose[..., :2] - ref_pose[..., :2], axis=-1).reshape(-1, N),
            robot_step=np.array(r["robot_step"], dtype=np.int64).reshape(-1, N),
            est_pose=np.array(r["est_pose"]).reshape(-1, N, 3),
            contacts=tuple(sorted(self._events, key=lambda e: (e.time, e.body_a, e.body_b))),
            plan=plan,
            step_start=np.array(self._step_start),
            settle_time=np.array(self._settle),
            success=success,
            model_xml=self.model_xml,
            failure=self._failure,
            mode=mode,
            info=info,
        )


class GridExecutor(Executor):
    """An executor of grid decisions: a plan's steps or a policy's closed-loop decisions (lockstep, adg).

    A subclass implements ``run_plan(plan, progress)`` and ``_execute_step(cells, target)`` (one decision
    step's motion); the policy loop, the plan check and the cell mapping are here."""

    def run(self, *, policy=None, plan: Plan | None = None, seed: int = 0, max_steps: int | None = None,
            progress: bool = False) -> PhysicsTrace:  # fmt: skip
        if (policy is None) == (plan is None):
            raise ValueError("pass exactly one of policy and plan")
        if policy is not None:
            return self.run_policy(policy, seed=seed, max_steps=max_steps, progress=progress)
        return self.run_plan(plan, progress=progress)

    def reference(self, trace: PhysicsTrace, *, policy=None, plan: Plan | None = None, seed: int = 0) -> Plan | None:
        """The plan itself (plan mode) or the pure grid rollout of the same policy, seed and step limit."""
        if policy is None:
            return plan
        return grid_reference(self.scenario, policy, seed, trace.info["max_steps"])

    def run_policy(self, policy, seed: int = 0, max_steps: int | None = None, progress: bool = False) -> PhysicsTrace:
        """Closed loop with a PolicyLike (``border``, ``act(obs, rng)``); rng = np.random.default_rng(seed)."""
        sc = self.scenario
        limit = self._limit(max_steps)
        rng = np.random.default_rng(seed)
        observer = BatchObserver(getattr(policy, "border", "wall"))
        observer.reset(sc.obstacles[None], sc.goals[None])
        self._reset(progress, limit, estimate=True)
        cells = self._localise()
        prev = np.zeros(self._N, dtype=np.int64)
        history, truth, actions = [cells], [self._true_cells()], []  # believed (decisions) / true (verdict)
        done = bool(np.all(cells == sc.goals))
        state = new_decision_state(policy, 1, self._N)  # the collision shield's priorities (None without one)
        while not done and len(actions) < limit and not self._failure:
            a, res = decision_step(
                policy, observer, sc.obstacles[None], cells[None], prev[None], sc.goals[None], rng, state
            )
            a, target = a[0], res.positions[0]
            self._execute_step(cells, target)
            cells = self._localise()
            history.append(cells)
            truth.append(self._true_cells())
            actions.append(a)
            prev = a
            done = bool(np.all(cells == sc.goals))
        plan = Plan(np.array(truth), np.array(actions, dtype=np.int64).reshape(-1, self._N), type(policy).__name__)
        info = {"seed": int(seed), "max_steps": int(limit), "policy": type(policy).__name__}
        return self._finish(plan, "policy", info, np.array(history))

    def run_plan(self, plan: Plan, progress: bool = False) -> PhysicsTrace:
        raise NotImplementedError

    def _execute_step(self, cells: np.ndarray, target: np.ndarray) -> None:
        """Move every robot from ``cells`` to ``target`` (int[N, 2]): one decision step."""
        raise NotImplementedError

    #: plan faults (judge kinds) this executor refuses before any robot moves, beyond the undrivable ones
    refuses: tuple[str, ...] = ()

    def _check_plan(self, plan: Plan) -> None:
        check_plan(self.scenario, plan, self.refuses)

    def _localise(self) -> np.ndarray:
        """Cells int[N, 2] of the robots; sets the failure when one is off its cell centre."""
        sc = self.scenario
        cells, err = world_to_cell(self._sensed()[:, :2], sc.shape, sc.cell_size)
        bad = np.flatnonzero(err > self.config.cell_tolerance)
        if len(bad) and not self._failure:
            i = int(bad[0])
            self._failure = (
                f"decision step {self._step}: robot {i} is {err[i]:.3f} m from the centre of cell "
                f"{tuple(cells[i].tolist())} (tolerance {self.config.cell_tolerance:g} m)"
            )
        return cells


def check_plan(scenario: Scenario, plan: Plan, refuses: tuple[str, ...] = ()) -> None:
    """Judge ``plan`` against ``scenario`` before any robot moves: a plan stamped for another scenario, or one
    robots cannot even try (wrong start, a jump, off the map, or a fault of a kind in ``refuses``), is an
    InputError; the remaining conflicts are driven as they are (see the executor)."""
    check_identity(plan, scenario)
    bad = executable_violations(scenario, plan)
    bad += [v for v in judge_plan(scenario, plan) if v.kind in refuses]
    if bad:
        raise InputError(f"plan: {min(bad, key=lambda v: v.time).message}")


def localisation_record(true: np.ndarray, estimated: np.ndarray) -> dict:
    """Whether the believed cells int[T+1, N, 2] are the true ones at every decision; the first place they are
    not and (then) the believed cells, for the audit to flag."""
    agrees = bool(np.array_equal(true, estimated))
    first = None
    if not agrees:
        t, i = (int(v) for v in np.argwhere(np.any(true != estimated, axis=-1))[0])
        first = {"step": t, "robot": i, "estimated": estimated[t, i].tolist(), "true": true[t, i].tolist()}
    return {
        "agrees": agrees,
        "first_disagreement": first,
        "estimated_positions": None if agrees else estimated.tolist(),
    }


def grid_reference(scenario: Scenario, policy, seed: int, max_steps: int) -> Plan:
    """The pure grid rollout of ``policy`` with the run's seed and step limit: what a policy run must equal."""
    return rollout(scenario, policy, int(max_steps), np.random.default_rng(int(seed)))[0]


def _scaled(lim: Limits, k: float) -> Limits:
    """Limits of a robot whose drive is ``k`` times as capable (speed, acceleration and jerk alike)."""
    return lim if k == 1.0 else Limits(lim.velocity * k, lim.acceleration * k, lim.jerk * k)
