"""The vehicle side: every AGV of the MuJoCo scene is a VDA 5050 vehicle driven by its orders, in real time.

:class:`TwinExecutor` is an :class:`~tirl_phys.physics.executors.Executor` (same scene, contacts, safety monitor,
fleet, localisation, controller and trace) whose robots are not stepped by a plan but by their own
:class:`~.vehicle.VehicleLogic`: per control period each robot runs

    idle -> turn (in place, ruckig) -> move (one ruckig profile along a straight run of released nodes) -> settle

A move is extended on the fly (ruckig from the current position, velocity and acceleration) when an order update
releases further nodes on the same line, and braked (ruckig to zero velocity: the shortest stop the limits
allow) by ``cancelOrder`` or ``startPause``.  A node counts as traversed when the robot's *estimate* passes it
within its ``allowedDeviationXY`` (the last node of a run: once settled there).

:meth:`TwinExecutor.serve` paces the physics against the wall clock (``real_time_factor`` simulated seconds per
wall second), handles the messages the MQTT threads queued, and publishes ``state`` (on every event, every
``driving_state_interval`` s while driving, every ``state_interval`` s otherwise), ``visualization``
(``visualization_hz``), ``connection`` (ONLINE / OFFLINE, the broker's last will CONNECTIONBROKEN) and
``factsheet``.  The executed plan of the run (for the audit) has one step per cell centre a robot's estimate
reaches, in the order they happened.
"""

from __future__ import annotations

import json
import math
import queue
import time
from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from ..errors import InputError
from ..frames import world_to_cell
from ..physics.control import wrap_angle
from ..physics.executors import Executor, ExecutorConfig
from ..physics.motion import Limits, min_duration, profile
from ..plan import Plan
from ..rules import action_between
from .factsheet import factsheet
from .messages import DEFAULT_MANUFACTURER, Headers, incoming, outgoing, parameters, topic
from .schema import MessageError, check, check_version, fast_validator, parse
from .vehicle import OrderRejected, VehicleLogic, error

IDLE, TURN, MOVE, BRAKE, SETTLE = range(5)
PHASES = ("idle", "turn", "move", "brake", "settle")
COLLINEAR = 1e-6  # |cross product| (m) below which the next node continues a straight run
# cell-centre crossings are looked for every this many control periods: at 0.5 m/s a robot moves 2 cm in 4
# periods of 10 ms, well inside the 5 cm window (cell_tolerance) around a centre it drives through
CROSSING_EVERY = 4
YIELD_AFTER_PUBLISH = 0.0005  # s
INIT_POSITION_TOLERANCE = (0.25, 0.35)  # m, rad: an initPosition this far from what the sensors see is refused


@dataclass(frozen=True)
class TwinConfig:
    """The vehicle side's protocol settings (times in wall seconds)."""

    manufacturer: str = DEFAULT_MANUFACTURER
    version: str = "2.1.0"
    real_time_factor: float = 1.0
    state_interval: float = 30.0
    driving_state_interval: float = 1.0
    visualization_hz: float = 5.0
    exit_when_idle: float | None = None
    time_limit: float | None = None

    def __post_init__(self) -> None:
        check_version(self.version)
        if not (self.real_time_factor > 0 and math.isfinite(self.real_time_factor)):
            raise InputError(f"--real-time-factor must be a positive number, got {self.real_time_factor}")
        if "/" in self.manufacturer or not self.manufacturer:
            raise InputError(f"--manufacturer must be a non-empty name without '/', got {self.manufacturer!r}")
        for name in ("state_interval", "driving_state_interval"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be positive")
        if self.visualization_hz < 0:
            raise InputError("--visualization-hz must be >= 0")
        if self.exit_when_idle is not None and self.exit_when_idle < 0:
            raise InputError("--exit-when-idle must be >= 0")


def ruckig_from(p0: float, v0: float, a0: float, target: float | None, lim: Limits, dt: float):
    """Samples (pos, vel, acc float[J]) every ``dt`` of the time-optimal motion from (p0, v0, a0): to rest at
    ``target``, or with ``target`` None to rest as soon as the limits allow (velocity interface: braking)."""
    inp = InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [v0], [a0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim.velocity], [lim.acceleration], [lim.jerk]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    if target is None:
        inp.control_interface = ControlInterface.Velocity
    else:
        inp.target_position = [float(target)]
    traj = Trajectory(1)
    if Ruckig(1).calculate(inp, traj) not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not plan from ({p0}, {v0}, {a0}) to {target}")
    J = int(np.ceil(traj.duration / dt - 1e-9)) + 1
    s = np.array([np.concatenate(traj.at_time(min(k * dt, traj.duration))) for k in range(J)])  # [J, 3]
    if target is not None:
        s[-1] = (target, 0.0, 0.0)
    else:
        s[-1, 1:] = 0.0
    return s[:, 0].copy(), s[:, 1].copy(), s[:, 2].copy()


def _peek(payload: bytes, key: str) -> str | None:
    """``payload[key]`` as a string when the payload is a JSON object holding it (for error references)."""
    try:
        value = json.loads(payload).get(key)
    except (ValueError, AttributeError, UnicodeDecodeError):
        return None
    return value if isinstance(value, str) else None


def _scaled(lim: Limits, k: float) -> Limits:
    """Limits of a robot whose drive is ``k`` times as capable (the fleet's limit_scale)."""
    return lim if k == 1.0 else Limits(lim.velocity * k, lim.acceleration * k, lim.jerk * k)


class _Motion:
    """One robot's current motion: along a line (move / brake) or a turn in place, sampled every physics step."""

    __slots__ = ("kind", "origin", "u", "sign", "yaw", "pos", "vel", "acc", "clock", "through", "target", "revision")

    def __init__(self, kind, origin, u, sign, yaw, pos, vel, acc, through=(), target=None):
        self.kind, self.origin, self.u, self.sign, self.yaw = kind, origin, u, sign, yaw
        self.pos, self.vel, self.acc = pos, vel, acc
        # physics steps of the profile played so far: the robot's own clock, slowed or held by its safety layer
        self.clock = 0.0
        self.through = list(through)  # RouteNodes still to pass on this run (the last is the target)
        self.target = target  # s of the run's end (None: a brake)
        self.revision = -1  # the vehicle's order revision this run was last extended for

    def sample(self, j: int):
        j = min(j, len(self.pos) - 1)
        if self.kind == "turn":
            return (self.origin[0], self.origin[1], self.yaw + self.pos[j]), (0.0, self.vel[j])
        xy = self.origin + self.u * self.pos[j]
        return (xy[0], xy[1], self.yaw), (self.vel[j] * self.sign, 0.0)

    def done(self, j: int) -> bool:
        return j >= len(self.pos) - 1

    @property
    def index(self) -> int:
        """The sample the robot's clock is at."""
        return min(int(self.clock + 1e-9), len(self.pos) - 1)


class TwinExecutor(Executor):
    """The scenario's robots as VDA 5050 vehicles (see the module docstring)."""

    kind = "twin"

    def __init__(self, scenario, config: ExecutorConfig | None = None, agv=None, fleet=None,
                 twin: TwinConfig | None = None):  # fmt: skip
        super().__init__(scenario, config, agv, fleet)
        self.twin = twin or TwinConfig()
        self.map_id = scenario.name
        self.serials = tuple(self.scene.robot_names)
        N = self._N
        self.logic = [VehicleLogic(s, scenario, self.map_id) for s in self.serials]
        self.headers = [Headers() for _ in range(N)]
        self.inbox: queue.Queue = queue.Queue()
        self.publisher = None  # callable(robot, name, canonical message, qos, retain) set by the session
        cfg = self.config
        scale = self.fleet.limit_scale if self.fleet is not None else np.ones(N)
        self._lin = [_scaled(cfg.linear_limits(), float(k)) for k in scale]
        self._ang = [_scaled(cfg.angular_limits(), float(k)) for k in scale]
        for name in ("order", "instantActions", "state", "visualization", "connection", "factsheet"):
            fast_validator(self.twin.version, name)  # compile the schemas now, not inside the first period
        self.stats = {"orders": 0, "orders_rejected": 0, "order_updates": 0, "instant_actions": 0,
                      "invalid_in": 0, "sent": 0, "max_lag_s": 0.0}  # fmt: skip

    # ------------------------------------------------------------------ messages
    def topics(self, i: int) -> dict[str, str]:
        m, s, v = self.twin.manufacturer, self.serials[i], self.twin.version
        return {n: topic(m, s, n, v) for n in ("order", "instantActions", "state", "visualization", "connection",
                                               "factsheet")}  # fmt: skip

    def header(self, i: int, name: str) -> dict:
        return self.headers[i].header(name, self.twin.manufacturer, self.serials[i], self.twin.version)

    def wire(self, i: int, name: str, message: dict) -> dict:
        """Canonical -> wire form, validated against the shipped schema (an invalid one is our bug: raised)."""
        m = message if name == "factsheet" else outgoing(message, name, self.twin.version)
        return check(m, name, self.twin.version, self.serials[i])

    def connection(self, i: int, state: str) -> dict:
        return self.wire(i, "connection", {**self.header(i, "connection"), "connectionState": state})

    def factsheet(self, i: int) -> dict:
        hz = self.twin.visualization_hz
        fs = factsheet(self.header(i, "factsheet"), self.agv, self.config, self.twin.version, 1.0 / hz if hz else None)
        return self.wire(i, "factsheet", fs)

    def _publish(self, i: int, name: str, message: dict, qos: int = 0, retain: bool = False) -> None:
        if self.publisher is not None:
            self.publisher(i, name, message, qos, retain)
            self.stats["sent"] += 1

    # ------------------------------------------------------------------ serving
    def attach_safety(self, mode: str) -> None:
        """``on``: the safety layer of :mod:`tirl_phys.physics.safety` (scanner, protective / warning fields, stops
        and slowdowns; each robot's profile clock runs at the rate it allows, as in the adg executor), and
        ``safetyState.fieldViolation`` reports its protective field; ``off``: none."""
        if mode not in ("on", "off"):
            raise InputError(f"--safety must be on or off, got {mode!r}")
        if mode == "on":
            from ..physics.safety import SafetyLayer  # lazy: the scanner is built only when asked for

            self.safety = SafetyLayer(self)

    def start(self) -> None:
        """Reset the physics and the robots' motion; the scene stands at the scenario's start cells."""
        self._reset(False, 0)
        N = self._N
        self._phase = np.full(N, IDLE)
        self._motion: list[_Motion | None] = [None] * N
        self._hold = np.concatenate([self._ref_now[:, :2], self._yaw[:, None]], axis=1)  # [N, 3]
        self._period = 0
        self._settle_t0 = np.zeros(N)
        self._settle_node: list = [None] * N
        self._pending_pause: list[dict | None] = [None] * N
        self._cells = [tuple(c) for c in self.scenario.starts.tolist()]
        self._cell_events: list[tuple[float, int, tuple[int, int]]] = []
        self._last_state = np.full(N, -np.inf)
        self._last_vis = -np.inf
        self._since_code = np.zeros(N)
        self._prev_est = self._sensed()[:, :2].copy()
        self._est = self._sensed().copy()
        self.brakes: list[dict] = []  # every cancel / pause: where, how fast, the braking distance the limits allow

    def serve(self, stop=None, progress=None) -> None:
        """Run until interrupted (KeyboardInterrupt / ``stop`` set), the wall ``time_limit``, or with
        ``exit_when_idle`` until every vehicle is idle and nothing arrived for that many seconds."""
        tw = self.twin
        wall0 = time.perf_counter()
        sim0 = float(self.data.time)
        last_in = time.monotonic()
        try:
            while stop is None or not stop.is_set():
                now_wall = time.monotonic()
                got = self._drain()
                if got:
                    last_in = now_wall
                self._control_period()
                if self._publish_due(time.monotonic()):
                    # let the vehicles' network threads write what was just published: behind the clock the
                    # physics thread would otherwise hand them the GIL one at a time, 5 ms apart
                    time.sleep(YIELD_AFTER_PUBLISH)
                elapsed = time.perf_counter() - wall0
                if tw.time_limit is not None and elapsed >= tw.time_limit:
                    break
                if tw.exit_when_idle is not None and self.idle() and now_wall - last_in >= tw.exit_when_idle:
                    break
                ahead = (float(self.data.time) - sim0) / tw.real_time_factor - elapsed
                if ahead > 0.001:
                    time.sleep(ahead)
                else:
                    self.stats["max_lag_s"] = max(self.stats["max_lag_s"], -ahead)
                if progress is not None:
                    progress(self)
        except KeyboardInterrupt:
            pass
        self.stats["wall_s"] = time.perf_counter() - wall0
        self.stats["sim_s"] = float(self.data.time) - sim0
        self.stats["real_time_factor"] = self.stats["sim_s"] / max(self.stats["wall_s"], 1e-9)

    def idle(self) -> bool:
        return bool(np.all(self._phase == IDLE)) and not any(
            lg.executing() or lg.cancelling for lg in self.logic
        )  # fmt: skip

    # ------------------------------------------------------------------ incoming
    def _drain(self) -> int:
        n = 0
        for _ in range(10000):  # bounded per period; the rest waits for the next one
            try:
                i, name, payload = self.inbox.get_nowait()
            except queue.Empty:
                break
            n += 1
            self.handle(i, name, payload)
        return n

    def handle(self, i: int, name: str, payload: bytes) -> None:
        """One received message for robot ``i`` (``order`` or ``instantActions``): validated, then applied."""
        lg, v = self.logic[i], self.twin.version
        try:
            msg = incoming(parse(payload, name, v, self.serials[i]), name, v)
        except MessageError as exc:
            self.stats["invalid_in"] += 1
            refs = {"topic": name, "field": exc.field}
            oid = _peek(payload, "orderId")  # the master can tell which of its orders failed
            if oid is not None:
                refs["orderId"] = oid
            lg.reject(error("validationError", str(exc), refs))
            if name == "order":
                self.stats["orders_rejected"] += 1
            return
        if name == "order":
            self._order(i, msg)
        else:
            self.stats["instant_actions"] += len(msg["actions"])
            for a in msg["actions"]:
                self._instant(i, a)

    def _order(self, i: int, msg: dict) -> None:
        lg = self.logic[i]
        same = msg["orderId"] == lg.order_id and not lg.cancelled
        if not same and self._phase[i] != IDLE:
            lg.reject(error("orderError", f"new order {msg['orderId']} while the vehicle is still moving",
                            {"orderId": msg["orderId"], "topic": "order"}))  # fmt: skip
            self.stats["orders_rejected"] += 1
            return
        try:
            took = lg.receive_order(msg, self._sensed()[i, :2])
        except OrderRejected:
            self.stats["orders_rejected"] += 1
            return
        if took:
            self.stats["order_updates" if same else "orders"] += 1

    def _instant(self, i: int, a: dict) -> None:
        lg, kind = self.logic[i], a["actionType"]
        if kind == "cancelOrder":
            if lg.start_cancel(a):
                self._brake(i)
        elif kind == "startPause":
            lg.paused = True
            lg.instant(a, "RUNNING")
            self._pending_pause[i] = a
            self._brake(i)
        elif kind == "stopPause":
            lg.paused = False
            if self._pending_pause[i] is not None:  # a pause that never came to rest
                lg.instant(self._pending_pause[i], "FINISHED")
                self._pending_pause[i] = None
            lg.instant(a, "FINISHED")
        elif kind == "initPosition":
            self._init_position(i, a)
        elif kind == "factsheetRequest":
            self._publish(i, "factsheet", self.factsheet(i), retain=True)
            lg.instant(a, "FINISHED")
        elif kind == "stateRequest":
            lg.instant(a, "FINISHED")  # lg.changed: the state goes out this period
        else:
            lg.instant(a, "FAILED", f"instant action {kind} is not supported")
            lg.reject(error("instantActionError", f"instant action {kind} is not supported",
                            {"actionId": a["actionId"], "actionType": kind}))  # fmt: skip

    def _init_position(self, i: int, a: dict) -> None:
        lg, p = self.logic[i], parameters(a)
        try:
            x, y, th = float(p["x"]), float(p["y"]), float(p["theta"])
            map_id, last = str(p["mapId"]), str(p["lastNodeId"])
        except (KeyError, TypeError, ValueError):
            lg.instant(a, "FAILED", "initPosition needs x, y, theta, mapId and lastNodeId")
            lg.reject(error("validationError", "initPosition needs x, y, theta, mapId and lastNodeId",
                            {"actionId": a["actionId"]}))  # fmt: skip
            return
        true = self._pose()[i]
        dp = math.hypot(x - true[0], y - true[1])
        dth = abs(float(wrap_angle(th - true[2])))
        if (
            map_id != self.map_id
            or self._phase[i] != IDLE
            or dp > INIT_POSITION_TOLERANCE[0]
            or (dth > INIT_POSITION_TOLERANCE[1])
        ):
            why = (
                f"map {map_id!r} is not {self.map_id!r}" if map_id != self.map_id else
                "the vehicle is moving" if self._phase[i] != IDLE else
                f"the pose is {dp:.3f} m / {dth:.2f} rad from what the sensors see"
            )  # fmt: skip
            lg.instant(a, "FAILED", why)
            lg.reject(error("initPositionError", f"initPosition refused: {why}", {"actionId": a["actionId"]}))
            return
        if self._estimator is not None:
            self._estimator.pose[i] = (x, y, th)
        self._hold[i] = (x, y, th)
        self._yaw[i] = th
        lg.last_node_id = last
        lg.instant(a, "FINISHED")

    # ------------------------------------------------------------------ motion
    def _brake(self, i: int) -> None:
        """Stop robot ``i`` as soon as its limits allow: a move becomes a ruckig brake; a turn ends first."""
        m = self._motion[i]
        event = {"time": float(self.data.time), "robot": self.serials[i], "phase": PHASES[self._phase[i]],
                 "pose": self._sensed()[i].tolist(), "speed": 0.0, "braking_distance": 0.0}  # fmt: skip
        self.brakes.append(event)
        if self._phase[i] != MOVE or m is None:
            return
        j = m.index
        s, v, acc = float(m.pos[j]), float(m.vel[j]), float(m.acc[j])
        pos, vel, ac = ruckig_from(s, v, acc, None, self._lin[i], self.config.sim_dt)
        event.update(speed=v, acceleration=acc, braking_distance=float(pos[-1] - s))
        if m.target is not None and pos[-1] >= m.target:
            event["braking_distance"] = float(m.target - s)
            return  # the run's own end comes first: it already stops there
        self._motion[i] = _Motion("brake", m.origin, m.u, m.sign, m.yaw, pos, vel, ac, m.through)
        self._phase[i] = BRAKE

    def _start(self, i: int) -> bool:
        """Idle robot ``i``: start the next turn or straight run towards its released nodes (False: nothing)."""
        lg = self.logic[i]
        if lg.paused or lg.cancelling:
            return False
        route = lg.route()
        if not route:
            return False
        here = self._hold[i, :2]
        n1 = route[0]
        d = np.asarray(n1.xy) - here
        dist = float(np.hypot(*d))
        if dist < 1e-6:
            lg.traverse(n1.sequence_id)
            return True
        u = d / dist
        run, end = [n1], np.asarray(n1.xy)
        for n in route[1:]:
            if not self._continues(lg, run[-1], here, u, n):
                break
            run.append(n)
            end = np.asarray(n.xy)
        heading = math.atan2(u[1], u[0])
        delta = float(wrap_angle(heading - self._yaw[i]))
        sign = 1.0
        if self.config.allow_reverse and abs(delta) > 0.75 * math.pi:
            delta, sign = float(wrap_angle(delta + math.pi)), -1.0
        if abs(delta) > 1e-4:
            lim = self._ang[i]
            p = profile(abs(delta), lim, min_duration(abs(delta), lim), self.config.sim_dt)
            sg = math.copysign(1.0, delta)
            self._motion[i] = _Motion("turn", here.copy(), None, 1.0, float(self._yaw[i]), p.pos * sg, p.vel * sg,
                                      p.acc * sg)  # fmt: skip
            self._phase[i] = TURN
            return True
        total = float(np.hypot(*(end - here)))
        lim = self._lin[i]
        p = profile(round(total, 9), lim, min_duration(round(total, 9), lim), self.config.sim_dt)  # cached per length
        pos, vel, acc = p.pos, p.vel, p.acc
        self._motion[i] = _Motion("move", here.copy(), u, sign, float(self._yaw[i]), pos, vel, acc, run,
                                  total)  # fmt: skip
        self._phase[i] = MOVE
        return True

    @staticmethod
    def _continues(lg, last, origin, u, n) -> bool:
        """Node ``n`` extends a straight run along ``u`` past ``last`` (no stop needed at ``last``)."""
        step = np.asarray(n.xy) - np.asarray(last.xy)
        along = float(step @ u)
        cross = abs(float(step[0] * u[1] - step[1] * u[0]))
        node = next((x for x in lg.nodes if x["sequenceId"] == last.sequence_id), None)
        return along > 0 and cross < COLLINEAR and (node is None or not node["_actions"])

    def _extend(self, i: int) -> None:
        """A move whose order got further nodes on its line: replan from the current state to the new end."""
        m, lg = self._motion[i], self.logic[i]
        if lg.paused or lg.cancelling or m.revision == lg.revision:
            return
        m.revision = lg.revision  # looked at once per order (update): nothing new can appear in between
        route = lg.route()
        if not m.through or not route:
            return
        last = m.through[-1]
        ahead = [n for n in route if n.sequence_id > last.sequence_id]
        new = []
        for n in ahead:
            if not self._continues(lg, (new or [last])[-1], m.origin, m.u, n):
                break
            new.append(n)
        if not new:
            return
        j = m.index
        target = float((np.asarray(new[-1].xy) - m.origin) @ m.u)
        pos, vel, acc = ruckig_from(float(m.pos[j]), float(m.vel[j]), float(m.acc[j]), target, self._lin[i],
                                    self.config.sim_dt)  # fmt: skip
        self._motion[i] = _Motion("move", m.origin, m.u, m.sign, m.yaw, pos, vel, acc, m.through + new,
                                  target)  # fmt: skip
        self._motion[i].revision = lg.revision

    def _control_period(self) -> None:
        cfg = self.config
        sub = cfg.substeps
        est = self._est = self._sensed().copy()  # this period's estimates (the messages report them)
        now = float(self.data.time)
        for i in range(self._N):
            lg = self.logic[i]
            for _ in range(4):  # a few transitions per period (idle -> turn, turn end -> idle -> move)
                ph = self._phase[i]
                m = self._motion[i]
                j = m.index if m is not None else 0
                if ph == IDLE:
                    if lg.cancelling:
                        lg.finish_cancel()
                    if self._pending_pause[i] is not None:
                        lg.instant(self._pending_pause[i], "FINISHED")
                        self._pending_pause[i] = None
                    if not self._start(i):
                        break
                elif ph == TURN:
                    if not m.done(j):
                        break
                    self._yaw[i] = wrap_angle(m.yaw + m.pos[-1])
                    self._hold[i, 2] = self._yaw[i]
                    self._motion[i] = None
                    self._phase[i] = IDLE
                elif ph in (MOVE, BRAKE):
                    self._pass_nodes(i, m, est[i])
                    if ph == MOVE and not m.done(j):
                        self._extend(i)
                    m = self._motion[i]
                    j = m.index
                    if not m.done(j):
                        break
                    xy = m.origin + m.u * m.pos[-1]
                    self._hold[i] = (xy[0], xy[1], m.yaw)
                    self._settle_node[i] = m.through[-1] if (ph == MOVE and m.through) else None
                    if ph == BRAKE:
                        self._stopped(i, xy)
                    self._motion[i] = None
                    self._phase[i] = SETTLE
                    self._settle_t0[i] = now
                elif ph == SETTLE:
                    e, h = est[i], self._hold[i]
                    dx, dy = h[0] - e[0], h[1] - e[1]
                    along = abs(math.cos(e[2]) * dx + math.sin(e[2]) * dy)
                    eth = abs(float(wrap_angle(h[2] - e[2])))
                    waited = now - self._settle_t0[i]
                    if not (along < cfg.settle_position and eth < cfg.settle_heading) and (
                        waited < cfg.step_timeout - 1e-9
                    ):
                        break
                    self._settle.append(waited)
                    n = self._settle_node[i]
                    if n is not None and any(x["sequenceId"] == n.sequence_id for x in lg.nodes):
                        lg.traverse(n.sequence_id)
                    self._phase[i] = IDLE
        if self._period % CROSSING_EVERY == 0:
            self._cell_crossings(est, now)
        if self.fleet is not None and self.fleet.localisation == "odometry":
            self._odometry_age(est)
        # the references of this period, then the physics steps
        ref_now, vel_now = self._refs(0)
        self._command(ref_now, vel_now)

        def ref_at(s: int) -> np.ndarray:
            # the reference is only needed at the physics step that records a sample
            due = float(self.data.time) + cfg.sim_dt >= self._next_record - 1e-9
            return self._refs(s + 1)[0] if due else ref_now

        self._steps(sub, ref_at)  # the executor's physics steps (nothing-due steps in one mj_step call)
        # every robot's profile clock advances one period, at the rate its safety layer allows (1 without one)
        rate = self.safety.rate if self.safety is not None and self.safety.enabled else None
        for i, m in enumerate(self._motion):
            if m is not None:
                m.clock += sub * (1.0 if rate is None else float(rate[i]))
        self._period += 1

    def _stopped(self, i: int, xy) -> None:
        """A brake ended: the last brake event of robot ``i`` gets where it stopped."""
        for ev in reversed(self.brakes):
            if ev["robot"] == self.serials[i]:
                ev["stop"] = [float(xy[0]), float(xy[1])]
                ev["stop_time"] = float(self.data.time)
                break

    def _refs(self, offset: int) -> tuple[np.ndarray, np.ndarray]:
        ref, vel = self._hold.copy(), np.zeros((self._N, 2))
        for i, m in enumerate(self._motion):
            if m is not None:
                r, v = m.sample(m.index + offset)
                ref[i], vel[i] = r, v
        return ref, vel

    def _pass_nodes(self, i: int, m: _Motion, est: np.ndarray) -> None:
        """Traverse the run's intermediate nodes the estimate has passed (the run's last node: when settled)."""
        lg = self.logic[i]
        while len(m.through) > (1 if m.kind == "move" else 0):
            n = m.through[0]
            rel = est[:2] - np.asarray(n.xy)
            if float(rel @ m.u) < -n.deviation or abs(float(rel[0] * m.u[1] - rel[1] * m.u[0])) > n.deviation:
                break
            m.through.pop(0)
            if any(x["sequenceId"] == n.sequence_id for x in lg.nodes):
                lg.traverse(n.sequence_id)

    def _cell_crossings(self, est: np.ndarray, now: float) -> None:
        sc = self.scenario
        cells, err = world_to_cell(est[:, :2], sc.shape, sc.cell_size)
        for i in np.flatnonzero(err <= self.config.cell_tolerance):
            c = (int(cells[i, 0]), int(cells[i, 1]))
            if c != self._cells[i]:
                self._cells[i] = c
                self._cell_events.append((now, int(i), c))
                self._step = len(self._cell_events)
                self._step_start.append(now)

    def _odometry_age(self, est: np.ndarray) -> None:
        """Distance each robot's estimate has moved since it last read a floor code (odometry only)."""
        moved = np.hypot(*(est[:, :2] - self._prev_est).T)
        self._prev_est = est[:, :2].copy()
        self._since_code += moved
        c = self.scenario.cell_size
        f = est[:, :2] / c - 0.5
        near = np.hypot(*(f - np.round(f)).T) * c < self.fleet.spec.code_radius
        self._since_code[near] = 0.0

    def localization_score(self, i: int) -> float:
        """1 for ground truth; for odometry it falls with the distance driven since the last floor code (one cell
        -> 0.5); for a noisy external localisation it is fixed by its noise."""
        fl = self.fleet
        if fl is None or fl.localisation == "truth":
            return 1.0
        if fl.localisation == "gaussian":
            return float(1.0 / (1.0 + fl.spec.pose_noise[0] / 0.01))
        return float(1.0 / (1.0 + self._since_code[i] / self.scenario.cell_size))

    # ------------------------------------------------------------------ outgoing
    def _velocity(self, i: int) -> dict:
        qv = self.data.qvel[self._vidx[i]]
        yaw = float(self._est[i, 2])
        c, s = math.cos(yaw), math.sin(yaw)
        return {"vx": float(c * qv[0] + s * qv[1]), "vy": float(-s * qv[0] + c * qv[1]), "omega": float(qv[5])}

    def _position(self, i: int) -> dict:
        e = self._est[i]
        return {"x": float(e[0]), "y": float(e[1]), "theta": float(wrap_angle(e[2])), "mapId": self.map_id,
                "positionInitialized": True, "localizationScore": self.localization_score(i)}  # fmt: skip

    def state(self, i: int) -> dict:
        lg = self.logic[i]
        m = self._motion[i]
        near_end = (
            self._phase[i] == MOVE and m is not None and lg.has_horizon() and m.target is not None
            and m.target - float(m.pos[m.index])
            < self.scenario.cell_size
        )  # fmt: skip
        msg = {
            **self.header(i, "state"),
            "maps": [{"mapId": self.map_id, "mapVersion": "1", "mapStatus": "ENABLED"}],
            **lg.order_part(),
            "driving": bool(self._phase[i] in (TURN, MOVE, BRAKE)),
            "newBaseRequest": bool(near_end),
            "operatingMode": "AUTOMATIC",
            "agvPosition": self._position(i),
            "velocity": self._velocity(i),
            "loads": [],
            "batteryState": {"batteryCharge": 100.0, "charging": False},
            "safetyState": {"eStop": "NONE", "fieldViolation": self.field_violation(i)},
            "information": [],
        }
        return self.wire(i, "state", msg)

    def field_violation(self, i: int) -> bool:
        """The safety layer's protective field (its scanner sees something inside it), False without a layer."""
        safety = self.safety
        return bool(safety.protective[i]) if safety is not None and safety.enabled else False

    def visualization(self, i: int, state_header: int) -> dict:
        msg = {**self.header(i, "visualization"), "agvPosition": self._position(i), "velocity": self._velocity(i),
               "referenceStateHeaderId": state_header}  # fmt: skip
        return self.wire(i, "visualization", msg)

    def _publish_due(self, now: float) -> int:
        """Publish the states and visualizations due; returns how many."""
        tw = self.twin
        sent = self.stats["sent"]
        for i, lg in enumerate(self.logic):
            driving = self._phase[i] != IDLE
            interval = tw.driving_state_interval if driving else tw.state_interval
            if lg.changed or now - self._last_state[i] >= interval:
                lg.changed = False
                self._last_state[i] = now
                self._publish(i, "state", self.state(i))
        if tw.visualization_hz and now - self._last_vis >= 1.0 / tw.visualization_hz:
            self._last_vis = now
            for i in range(self._N):
                self._publish(i, "visualization", self.visualization(i, self.headers[i].last("state")))
        return self.stats["sent"] - sent

    # ------------------------------------------------------------------ the run's trace
    def executed_plan(self) -> Plan:
        """One step per cell centre reached (in time order): the robots' cell sequences on a common axis."""
        sc = self.scenario
        pos = [sc.starts.copy()]
        for _, i, c in self._cell_events:
            nxt = pos[-1].copy()
            nxt[i] = c
            pos.append(nxt)
        positions = np.array(pos, dtype=np.int64)
        acts = action_between(positions[:-1], positions[1:]) if len(positions) > 1 else np.zeros((0, self._N))
        return Plan(positions, np.maximum(np.asarray(acts, dtype=np.int64), 0).reshape(-1, self._N), "vda5050")

    def finish(self, info: dict | None = None):
        """The PhysicsTrace of the session (mode ``plan``; success: every robot on its scenario goal)."""
        plan = self.executed_plan()
        out = {
            "vda5050": {
                "version": self.twin.version,
                "manufacturer": self.twin.manufacturer,
                "real_time_factor": self.twin.real_time_factor,
                "serials": list(self.serials),
                "stats": dict(self.stats),
                "traversed": {s: [[q, n] for q, n in lg.traversed] for s, lg in zip(self.serials, self.logic)},
                "errors": {s: lg.errors for s, lg in zip(self.serials, self.logic)},
                "brakes": self.brakes,
            },
            **(info or {}),
        }
        return self._finish(plan, "plan", out)
