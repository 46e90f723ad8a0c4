"""The safety functions of a driverless truck (ISO 3691-4), over the whole fleet at once.

What a real AGV does besides following its plan, as pure vectorised functions plus one small stateful
class (:class:`SafetyFunctions`); :class:`SafetyLayer` wires them to a MuJoCo scene and its scanner.

**Field sizing** (ISO 13855's form ``S = K x T + C``, for a moving truck plus its braking distance).  The
protective field of a robot driving at speed ``v`` reaches ``S(v) = v T + v^2 / (2 a) + C`` beyond its
footprint's leading edge, in the direction of travel, ``side_margin`` wider than the footprint on each side:

- ``K = v``: the approach speed is the truck's own (objects in a warehouse aisle stand or move slowly);
- ``T = t_scanner + control_dt + t_drive``: the scanner's response time (70 ms, data sheet), one control
  period for the safety controller to read it (10 ms) and the drive's reaction (``drive_reaction``, 20 ms),
  0.10 s in all;
- ``v^2 / (2 a)``: braking at the deceleration limit ``decel`` (1.5 m/s^2);
- ``C = TZ + supplement``: the scanner's measurement tolerance TZ (65 mm, data sheet) plus ``supplement``
  (0 by default: the cells leave 130 mm between a robot's front and the next shelf).

At 0.5 m/s: ``S = 0.05 + 0.083 + 0.065 = 0.198 m``.  **Field sets switched by speed**: as on a real scanner
(monitoring cases switched by the drive's safe speed), the fields are not recomputed continuously but taken
from the set of the speed band above the current speed (bands of ``band`` m/s).  The **warning field**
reaches ``warning_time`` s of travel and ``warning_margin`` m farther.  An in-place turn gets a disc: the
swept circle (circumradius) plus the rim's stopping distance and ``turn_margin``.

**Safety functions** (:class:`SafetyFunctions`): *protective stop* (an object in the protective field:
brake at ``decel``, hold until the field has been clear for ``hold_time``, then restart gently);
*warning-field speed cap* (``warning_speed``); *following-error stop* (the estimated pose more than
``following_error`` m from the reference for ``following_time`` s) and *wheel-slip stop* (wheel rim speed
and ground speed, from an optical ground-speed sensor, differ by more than ``slip_limit`` m/s for
``slip_time`` s); *localisation watchdog* (the odometry ran ``code_distance`` cells without reading a floor
code -- a missed expected code -- or ``code_time`` s moving without a correction: a navigation fault; the
robot stops, then creeps at ``creep_speed`` along its path to re-localise on the next code, and reports
itself stuck after ``creep_distance`` cells without one).  A robot stopped ``stuck_time`` s by its fields is
reported stuck too.  All of them act drive-side (a safety-rated path to the drives, not through the
navigation computer's command queue): a speed limit on the wheels that ramps down at ``decel``.  The
executor slows the robot's reference clock to the same speed, so a stopped robot is a *delayed* one: its
plan resumes where it stopped.

Every start and end of a stop, slowdown or fault is an event ``{"time", "robot", "kind", "cause", ...}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..errors import InputError
from .control import wrap_angle
from .scanner import Scanner, ScannerSpec

#: on: the whole layer; off: none (today's executor, bit for bit); control: the layer's control and localisation
#: alone (delay prediction, gyro heading, odometry self-calibration) without the scanner, its fields and the
#: safety functions: what the scanner and the safety functions cost is "on" against this (scripts/bench_safety.py)
SAFETY_MODES = ("on", "off", "control")

#: why a robot's drive is limited, in priority order (the first that applies names it)
CAUSES = ("stuck", "navigation_fault", "following_error", "wheel_slip", "protective_stop", "creep", "warning")


@dataclass(frozen=True)
class SafetySpec:
    """Safety settings (SI units); the module docstring says what each one is for."""

    decel: float = 1.5
    drive_reaction: float = 0.02
    supplement: float = 0.0
    band: float = 0.05
    side_margin: float = 0.03
    warning_time: float = 0.3
    warning_margin: float = 0.05
    warning_speed: float = 0.25
    turn_margin: float = 0.02
    hold_time: float = 0.5
    restart_accel: float = 1.0
    following_error: float = 0.06
    following_time: float = 0.2
    slip_limit: float = 0.15
    slip_time: float = 0.2
    code_distance: float = 1.6
    code_time: float = 15.0
    creep_speed: float = 0.05
    creep_distance: float = 1.5
    stuck_time: float = 60.0
    scanner: ScannerSpec = field(default_factory=ScannerSpec)

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if name == "scanner":
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"safety setting {name} must be a number >= 0, got {v!r}")
        for name in ("decel", "band", "hold_time", "restart_accel", "creep_speed"):
            if getattr(self, name) <= 0:
                raise InputError(f"safety setting {name} must be > 0, got {getattr(self, name)!r}")

    def reaction_time(self, control_dt: float) -> float:
        """T of ISO 13855: scanner response + one control period + the drive's reaction (s)."""
        return self.scanner.response_time + control_dt + self.drive_reaction

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "scanner"}
        d["scanner"] = self.scanner.to_dict()
        return d


# ---------------------------------------------------------------------------------------------- pure functions
def field_speed(speed: np.ndarray, band: float) -> np.ndarray:
    """The speed of the field set in use float[N]: the band's upper edge at or above |speed| (m/s)."""
    return np.ceil(np.abs(np.asarray(speed, dtype=np.float64)) / band - 1e-9).clip(min=0) * band


def protective_length(speed: np.ndarray, spec: SafetySpec, control_dt: float) -> np.ndarray:
    """S = K T + K^2 / (2 a) + C float[N] (m) beyond the footprint, for speeds float[N] (m/s, K = the speed)."""
    v = np.abs(np.asarray(speed, dtype=np.float64))
    return v * spec.reaction_time(control_dt) + v * v / (2 * spec.decel) + spec.scanner.tolerance + spec.supplement


def field_lengths(speed: np.ndarray, spec: SafetySpec, control_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(protective, warning) reach float[N] each (m beyond the footprint) of the field set for ``speed``."""
    v = field_speed(speed, spec.band)
    prot = protective_length(v, spec, control_dt)
    return prot, prot + v * spec.warning_time + spec.warning_margin


def turn_radius(omega: np.ndarray, circumradius: float, spec: SafetySpec, control_dt: float) -> np.ndarray:
    """Protective disc radius float[N] (m, from the robot centre) for an in-place turn at ``omega`` (rad/s)."""
    rim = np.abs(np.asarray(omega, dtype=np.float64)) * circumradius  # the footprint corner's speed
    return circumradius + rim * spec.reaction_time(control_dt) + rim * rim / (2 * spec.decel) + spec.turn_margin


def field_hits(points: np.ndarray, direction: np.ndarray, half_length: float, half_width: float,
               prot: np.ndarray, warn: np.ndarray, side_margin: float,
               turn: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Which robots see something in their fields.

    points float[N, B, 2]: scan returns in each robot's frame (inf: none); direction float[N]: +1 forward,
    -1 reverse, 0 standing (no travel field); prot / warn float[N]: field reaches beyond the footprint (m);
    turn float[N] or None: protective disc radius of robots turning in place (0 or nan: not turning).
    Returns (protective bool[N], warning bool[N], nearest float[N]: the closest return inside the
    warning field, m beyond the footprint's leading edge, inf when none)."""
    x = points[..., 0] * np.where(direction == 0, 1.0, direction)[:, None]  # [N, B] along the travel direction
    y = points[..., 1]
    lateral = np.abs(y) <= half_width + side_margin
    ahead = x - half_length  # [N, B] beyond the leading edge
    moving = (direction != 0)[:, None]
    in_warn = moving & lateral & (ahead > -1e-9) & (ahead <= warn[:, None])
    in_prot = in_warn & (ahead <= prot[:, None])
    if turn is not None:
        r = np.hypot(points[..., 0], points[..., 1])
        tr = np.nan_to_num(np.asarray(turn, dtype=np.float64), nan=0.0)
        in_prot = in_prot | ((tr > 0)[:, None] & (r <= tr[:, None]))
    nearest = np.where(in_warn, ahead, np.inf).min(axis=1)
    return in_prot.any(axis=1), in_warn.any(axis=1), nearest


def field_hits_ranges(ranges: np.ndarray, cos: np.ndarray, sin: np.ndarray, direction: np.ndarray,
                      half_length: float, half_width: float, prot: np.ndarray, warn: np.ndarray, side_margin: float,
                      turn: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`field_hits` straight from the scan: ranges float[N, B] (inf: none) and the beams' cos / sin float[B]
    (robot frame), without building the points.  Returns (protective bool[N], warning bool[N]).

    Only the returns are evaluated (a beam that saw nothing is in no field): a travel field's scan holds a few
    dozen among thousands of beams."""
    N, B = ranges.shape
    flat = np.flatnonzero(np.isfinite(ranges))  # [H] the returns
    row, col = flat // B, flat % B
    r = ranges.reshape(-1)[flat]
    d = direction[row]
    ahead = r * cos[col] * np.where(d == 0, 1.0, d) - half_length  # [H] beyond the leading edge, along the travel
    in_warn = np.abs(r * sin[col]) <= half_width + side_margin
    in_warn &= (ahead > -1e-9) & (ahead <= warn[row]) & (d != 0)
    in_prot = in_warn & (ahead <= prot[row])
    if turn is not None:
        tr = np.asarray(turn, dtype=np.float64)[row]
        in_prot |= (tr > 0) & (r <= tr)  # (a NaN radius is no disc: NaN > 0 is False)
    hit_p, hit_w = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
    hit_p[row[in_prot]] = True
    hit_w[row[in_warn]] = True
    return hit_p, hit_w


def ramp_limit(current: np.ndarray, target: np.ndarray, down: float, up: float, dt: float) -> np.ndarray:
    """The drive's speed limit float[N] moved towards ``target`` by at most down*dt (lower) / up*dt (higher)."""
    cur = np.where(np.isfinite(current), current, np.maximum(target, 0.0))
    cap = np.where(np.isfinite(target), target, np.inf)
    lower = np.maximum(cur - down * dt, cap)
    higher = np.minimum(cur + up * dt, cap)
    return np.where(cap < cur, lower, higher)


def limit_wheels(wheels: np.ndarray, rim_limit: np.ndarray, wheel_radius: float) -> np.ndarray:
    """Wheel speeds float[N, 2] (rad/s) scaled down together so no rim exceeds rim_limit float[N] (m/s)."""
    rim = np.abs(wheels).max(axis=1) * wheel_radius  # [N]
    scale = np.where(rim > rim_limit, rim_limit / np.maximum(rim, 1e-12), 1.0)
    return wheels * scale[:, None]


def ground_slip(yaw: np.ndarray, qvel_base: np.ndarray, wheel_vel: np.ndarray, wheel_radius: float,
                track: float) -> np.ndarray:  # fmt: skip
    """Per robot float[N]: largest |wheel rim speed - ground speed at the wheel| (m/s)."""
    v = qvel_base[:, 0] * np.cos(yaw) + qvel_base[:, 1] * np.sin(yaw)
    w = qvel_base[:, 5]
    rim = wheel_vel * wheel_radius  # [N, 2]
    return np.maximum(np.abs(rim[:, 0] - (v - w * track / 2)), np.abs(rim[:, 1] - (v + w * track / 2)))


# ---------------------------------------------------------------------------------------------- the state machine
RUN, STOPPED = 0, 1
#: the latched faults (SafetyFunctions.code indexes this)
FAULTS = ("", "following_error", "wheel_slip", "navigation_fault", "stuck")
FOLLOWING, SLIP, NAV, STUCK = 1, 2, 3, 4


class SafetyFunctions:
    """Per-robot safety state over a run: feed :meth:`update` once per control period.

    It returns every robot's drive speed target (m/s; inf: no limit) and logs events.  A protective stop is
    held until the protective field has been clear ``hold_time`` s; a fault (following error, slip,
    navigation) latches until its condition has cleared (navigation: a floor code read), after the same hold.
    """

    def __init__(self, num_robots: int, spec: SafetySpec, cell_size: float):
        self.spec = spec
        self.N = int(num_robots)
        self.cell = float(cell_size)
        self.events: list[dict] = []
        N = self.N
        self.stop = np.zeros(N, dtype=bool)  # protective stop latched
        self.clear_since = np.full(N, -np.inf)  # time the protective field became clear
        self.stop_since = np.full(N, np.inf)
        self.warn = np.zeros(N, dtype=bool)
        self.code = np.zeros(N, dtype=np.int8)  # the latched fault, an index into FAULTS (0: none)
        self.fault_since = np.zeros(N)
        self.creep = np.zeros(N, dtype=bool)
        self.creep_from = np.zeros(N)  # odometry distance since the last code when the creep began
        self.follow_t = np.zeros(N)  # how long each condition has held (s)
        self.slip_t = np.zeros(N)
        self.stuck: list[tuple[int, str]] = []  # robots that gave up, with the reason

    def _log(self, t: float, i: int, kind: str, cause: str, **extra) -> None:
        self.events.append({"time": round(float(t), 4), "robot": int(i), "kind": kind, "cause": cause, **extra})

    @property
    def fault(self) -> np.ndarray:
        """Each robot's latched fault object[N]: "", following_error, wheel_slip, navigation_fault or stuck."""
        return np.array(FAULTS, dtype=object)[self.code]

    def update(self, t: float, dt: float, protective: np.ndarray, warning: np.ndarray, seen: list[str],
               follow_err: np.ndarray, slip: np.ndarray, since_code: np.ndarray | None,
               moving_since_code: np.ndarray | None, code_read: np.ndarray | None) -> np.ndarray:  # fmt: skip
        """One control period at time t (s).  protective / warning bool[N]: something in the field;
        seen: per robot what the nearest object in its fields is ("" none); follow_err float[N] (m);
        slip float[N] (m/s); since_code float[N] (cells of odometry since the last floor code), moving_since_code
        float[N] (s moving since it), code_read bool[N] (a code read this period); the last three None without
        floor-code localisation.  Returns the drive speed targets float[N] (m/s, inf: no limit).

        Vectorised over the robots (they are independent): each rule below is one mask over the fleet, applied
        in the order a robot's own rules apply; a period's events are logged in robot order."""
        sp, N = self.spec, self.N
        target = np.full(N, np.inf)
        code = self.code
        over_f, over_s = follow_err > sp.following_error, slip > sp.slip_limit
        # most robots, most periods, have nothing going on but (at most) their warning field: then only the
        # slowdowns change (the full rules below would give the same, at several times the cost)
        other = protective | self.stop | self.creep | (code != 0) | over_f | over_s
        other |= (self.follow_t > 0) | (self.slip_t > 0)
        odo = since_code is not None
        if odo:
            other |= (since_code > sp.code_distance) | (moving_since_code > sp.code_time)
        if not other.any():
            flip = warning != self.warn
            if flip.any():
                for i in np.flatnonzero(flip):
                    if warning[i]:
                        self._log(t, i, "slowdown", seen[i] or "object")
                    else:
                        self._log(t, i, "slowdown_end", "clear")
                self.warn = warning.copy()
            target[self.warn] = sp.warning_speed
            return target
        log: list = []  # (robot, rule, kind, cause, extra): sorted by robot, then rule, and logged
        alive = code != STUCK  # robots still driving (one that gives up this period leaves the later rules)
        # protective field
        hit = protective & alive
        self.clear_since[hit] = np.inf
        start = hit & ~self.stop
        if start.any():
            self.stop_since[start] = t
            self.stop |= start
            log += [(i, 0, "protective_stop", seen[i] or "object", {}) for i in np.flatnonzero(start)]
        clear = ~protective & alive & self.stop
        if clear.any():
            self.clear_since[clear & np.isinf(self.clear_since)] = t
            end = clear & (t - self.clear_since >= sp.hold_time - 1e-9)
            self.stop &= ~end
            log += [(i, 1, "protective_stop_end", "clear", {"duration": round(t - self.stop_since[i], 4)})
                    for i in np.flatnonzero(end)]  # fmt: skip
        give_up = alive & self.stop & (t - self.stop_since > sp.stuck_time)
        if give_up.any():
            for i in np.flatnonzero(give_up):
                what = seen[i] or "object"
                self._give_up_logged(t, i, 2, log, f"protective stop for {sp.stuck_time:g} s ({what} in the field)")
            alive &= ~give_up
        # warning field
        flip = alive & (warning != self.warn)
        if flip.any():
            for i in np.flatnonzero(flip):
                log.append(
                    (i, 3, "slowdown", seen[i] or "object", {}) if warning[i] else (i, 4, "slowdown_end", "clear", {})
                )
            self.warn = np.where(flip, warning, self.warn)
        # following error / wheel slip (a robot's timers only run while its condition holds)
        self.follow_t = np.where(over_f & alive, self.follow_t + dt, np.where(alive, 0.0, self.follow_t))
        self.slip_t = np.where(over_s & alive, self.slip_t + dt, np.where(alive, 0.0, self.slip_t))
        was = code.copy()
        none = alive & (was == 0)
        fe = none & (self.follow_t >= sp.following_time - 1e-9)
        ws = none & ~fe & (self.slip_t >= sp.slip_time - 1e-9)
        for i in np.flatnonzero(fe):
            self._fault_logged(t, i, FOLLOWING, 5, log, f"{follow_err[i]:.3f} m from the reference")
        for i in np.flatnonzero(ws):
            self._fault_logged(t, i, SLIP, 5, log, f"{slip[i]:.3f} m/s wheel slip")
        latched = alive & ((was == FOLLOWING) | (was == SLIP))
        if latched.any():
            ok = latched & (t - self.fault_since >= sp.hold_time)
            ok &= np.where(was == FOLLOWING, follow_err < 0.5 * sp.following_error, slip < 0.5 * sp.slip_limit)
            for i in np.flatnonzero(ok):
                log.append((i, 6, f"{FAULTS[was[i]]}_end", "cleared", {"duration": round(t - self.fault_since[i], 4)}))
            code[ok] = 0
        # localisation watchdog
        if odo:
            nav = code == NAV
            reloc = alive & code_read & (self.creep | nav)
            if reloc.any():
                log += [(i, 7, "relocalised", "floor code read", {"duration": round(t - self.fault_since[i], 4)})
                        for i in np.flatnonzero(reloc)]  # fmt: skip
                self.creep &= ~reloc
                code[reloc & nav] = 0
            idle = alive & ~reloc & (code == 0) & ~self.creep
            missed = idle & (since_code > sp.code_distance)
            late = idle & ~missed & (moving_since_code > sp.code_time)
            for i in np.flatnonzero(missed):
                self._fault_logged(t, i, NAV, 8, log, f"missed the expected floor code ({since_code[i]:.2f} cells)")
            for i in np.flatnonzero(late):
                self._fault_logged(t, i, NAV, 8, log, f"{moving_since_code[i]:.1f} s without a correction")
            self.creep_from = np.where(missed | late, since_code, self.creep_from)
            creep = alive & ~reloc & nav & (t - self.fault_since >= sp.hold_time)
            if creep.any():
                code[creep] = 0
                self.creep |= creep  # stopped and held: now creep on to the next code
                log += [(i, 9, "creep", "re-localising", {}) for i in np.flatnonzero(creep)]
            lost = alive & self.creep & (since_code - self.creep_from > sp.creep_distance)
            if lost.any():
                for i in np.flatnonzero(lost):
                    self._give_up_logged(t, i, 10, log, f"no floor code within {sp.creep_distance:g} cells of creeping")
                alive &= ~lost
        # the drive's target
        target[alive & self.warn] = sp.warning_speed
        target[alive & self.creep] = sp.creep_speed
        target[~alive | (code != 0) | self.stop] = 0.0
        if log:
            log.sort(key=lambda e: (e[0], e[1]))
            for i, _, kind, cause, extra in log:
                self._log(t, i, kind, cause, **extra)
        return target

    def _fault_logged(self, t: float, i: int, code: int, rule: int, log: list, detail: str) -> None:
        self.code[i] = code
        self.fault_since[i] = t
        log.append((i, rule, FAULTS[code], detail, {}))

    def _give_up_logged(self, t: float, i: int, rule: int, log: list, why: str) -> None:
        self.code[i] = STUCK
        self.fault_since[i] = t
        self.stuck.append((int(i), why))
        log.append((i, rule, "stuck", why, {}))

    def cause(self, i: int) -> str:
        """Why robot i's drive is limited now ("" when it is not)."""
        if self.code[i]:
            return FAULTS[self.code[i]]
        if self.stop[i]:
            return "protective_stop"
        if self.creep[i]:
            return "creep"
        return "warning" if self.warn[i] else ""


class SafetyLayer:
    """The safety layer of one executor: scanner, fields, safety functions, delay prediction, obstacles.

    The executor calls :meth:`control_period` once per control period (before its tracking controller) and
    :meth:`drive` on the wheel commands that reach the servos; it advances robot i's reference clock by
    ``rate[i]`` control periods per period (0: stopped, a delayed robot).  ``attach`` builds one onto an
    executor (adding the unplanned obstacles to its scene first).
    """

    def __init__(self, executor, spec: SafetySpec | None = None, drops=(), seed: int = 0, enabled: bool = True,
                 functions: bool = True):  # fmt: skip
        from .obstacles import ObstacleDropper, add_obstacles  # lazy: obstacles imports this module's siblings

        ex = executor
        self.spec = spec or SafetySpec()
        self.ex = ex
        self.enabled = bool(enabled)  # False: only the unplanned obstacles (``--safety off`` with obstacles)
        self.functions_on = bool(functions)  # False: no scanner, fields or safety functions (mode "control")
        if drops:
            scene = add_obstacles(ex.scene, drops)
            ex.scene, ex.model, ex.data = scene, scene.model, scene.data
            ex._xml = None
            ex._watch = np.zeros(ex.model.ngeom, dtype=bool)
            ex._watch[scene.body_geom] = True
            if ex.fleet is not None:
                from .fleet import apply_fleet  # lazy: only with a fleet on a rebuilt scene

                apply_fleet(ex.model, scene, ex.fleet)
        sc = ex.scene
        self.drops = tuple(drops)
        self.dropper = ObstacleDropper(ex.model, self.drops, ex.scenario, ex.agv.circumradius) if drops else None
        self.scanner = Scanner(
            ex.model, sc.body, sc.geom_robot, self.spec.scanner, np.random.default_rng([seed, 0x5AFE])
        )
        N = sc.num_robots
        self.N = N
        cfg = ex.config
        self.dt = cfg.control_dt
        # the nominal actuation delay of each robot (control periods): what the fleet model says, not the sample
        self.lag = nominal_lag(ex.fleet, N, cfg.control_dt)
        self.reset()

    def reset(self) -> None:
        N, sp = self.N, self.spec
        self.functions = SafetyFunctions(N, sp, self.ex.scenario.cell_size)
        self.scanner.reset()
        if self.dropper is not None:
            self.dropper.reset()
        self.rate = np.ones(N)  # reference clock rate of each robot (0..1)
        self.limit = np.full(N, np.inf)  # the drive's rim-speed limit (m/s)
        self.pending = np.zeros((int(self.lag.max()) + 1, N, 2))  # last commands, oldest first
        L = len(self.pending)
        live = self.lag[None, :] > (L - 1 - np.arange(L))[:, None]  # [L, N] commands still in the delay line
        self._live = live.astype(np.float64) if live.any() else None
        self.moving_since_code = np.zeros(N)
        self.protective = np.zeros(N, dtype=bool)  # the scanners' outputs of the last scan cycle
        self.warning = np.zeros(N, dtype=bool)
        self.seen = [""] * N
        self._labels: dict[int, str] = {}  # geom -> what the events call it
        self._evaluated = -1
        self.prot_len = np.zeros(N)
        self.warn_len = np.zeros(N)
        self.direction = np.zeros(N)
        self.min_unplanned = (np.inf, -1)  # over the current record interval
        self.unplanned_min = np.inf  # over the run
        self.scan_wall = 0.0  # s spent scanning and in the safety functions
        self.limited_periods = np.zeros(N, dtype=np.int64)  # control periods with the drive limited
        # coordinated groups (a rotation cycle moving as one): members mute each other in their fields and
        # stop together (the fleet controller synchronises them; a lagging member trips its following error)
        self.group = np.full(N, -1, dtype=np.int64)
        est = getattr(self.ex, "_estimator", None)  # made by the executor's reset, which calls this again
        if self.enabled and est is not None and hasattr(est, "calibrate"):
            est.calibrate = True  # odometry self-calibration from code-to-code distances
            est.gyro = True  # heading from the IMU's yaw-rate gyro (QR code + inertial navigation)
            est.control_dt = self.dt

    # ------------------------------------------------------------------ per control period
    def control_period(self, sensed: np.ndarray, ref: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Run the safety functions on this period; returns the pose to control from (the estimate predicted over
        each robot's nominal actuation delay).  ``ref`` / ``vel`` float[N, 3] / [N, 2]: the reference now."""
        import time as _time  # lazy: wall-clock accounting only

        t0 = _time.perf_counter()
        ex, sp, N = self.ex, self.spec, self.N
        d, agv = ex.data, ex.agv
        t = float(d.time)
        true = ex._pose()
        if self.dropper is not None and self.dropper.update(d, t, true[:, :2]):
            mujoco.mj_kinematics(ex.model, d)  # the scanner sees it now (mj_step recomputes it anyway)
        if not self.enabled:
            return sensed
        if not self.functions_on:  # mode "control": the delay prediction only (the drive is never limited)
            pose = self._predict(sensed)
            self.scan_wall += _time.perf_counter() - t0
            return pose
        wheel_vel = d.qvel[ex._wheel_vadr]  # [N, 2] rad/s (the encoders' rates)
        v_meas = 0.5 * agv.wheel_radius * (wheel_vel[:, 0] + wheel_vel[:, 1])
        w_meas = agv.wheel_radius * (wheel_vel[:, 1] - wheel_vel[:, 0]) / agv.track
        v_ref, w_ref = vel[:, 0], vel[:, 1]
        if self.scanner.due(t):  # a scan cycle: the fields of the current speeds, the scan, their evaluation
            speed = np.maximum(np.abs(v_meas), np.abs(v_ref))
            direction = np.where(np.abs(v_meas) > 0.02, np.sign(v_meas), np.sign(v_ref))
            direction = np.where(speed > 1e-3, direction, 0.0)
            prot, warn = field_lengths(speed, sp, self.dt)
            turning = (np.abs(v_ref) < 0.05) & (np.maximum(np.abs(w_meas), np.abs(w_ref)) > 0.1)
            turn = np.where(
                turning, turn_radius(np.maximum(np.abs(w_meas), np.abs(w_ref)), agv.circumradius, sp, self.dt), 0.0
            )
            # each robot's rays are cut at its largest field (its farthest field point, from the centre)
            lane = agv.half_width + sp.side_margin
            reach = np.maximum(np.maximum(np.hypot(warn + agv.half_length, lane), turn), agv.circumradius) + 0.05
            # standing robots have no travel field: only moving or turning ones scan
            # a travel field only uses the beams towards it (its corners seen from the centre, plus two beams)
            half = math.atan2(agv.half_width + sp.side_margin, agv.half_length) + 2 * (2 * math.pi / sp.scanner.beams)
            sector = np.where(turn > 0, 0.0, direction)
            active = (direction != 0) | (turn > 0)
            ranges = self.scanner.scan(
                d, true, t, cutoff=reach, active=active, sector=sector, half_angle=half, lane=lane
            )
            if np.any(self.group >= 0):
                owner = ex.scene.geom_robot[np.maximum(self.scanner.hit_geom, 0)]  # [N, B] robot hit (-1: none)
                partner = (owner >= 0) & (self.scanner.hit_geom >= 0)
                partner &= (self.group[:, None] >= 0) & (self.group[np.maximum(owner, 0)] == self.group[:, None])
                ranges = np.where(partner, np.inf, ranges)
            # the scanner evaluates its fields once per scan cycle, on the robots that scanned (a standing robot
            # has no field and no returns)
            hit_p, hit_w = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
            a = np.flatnonzero(active)
            if len(a):
                sc = self.scanner
                hit_p[a], hit_w[a] = field_hits_ranges(
                    ranges[a], sc.cos, sc.sin, direction[a], agv.half_length, agv.half_width, prot[a], warn[a],
                    sp.side_margin, turn[a],
                )  # fmt: skip
            self.protective, self.warning = hit_p, hit_w
            self.prot_len, self.warn_len, self.direction = prot, warn, direction
            self.seen = [""] * N
            for i in np.flatnonzero(hit_p | hit_w):
                self.seen[i] = self._what(i)
        hit_p, hit_w, seen = self.protective, self.warning, self.seen
        # following error: the estimate against the reference (what the drive controller knows)
        follow = np.hypot(sensed[:, 0] - ref[:, 0], sensed[:, 1] - ref[:, 1])
        slip = ground_slip(true[:, 2], d.qvel[ex._vidx], wheel_vel, agv.wheel_radius, agv.track)
        est = ex._estimator
        odo = est is not None and hasattr(est, "since_code")
        if odo:
            moving = np.abs(v_meas) > 0.02
            self.moving_since_code = np.where(est.code_read, 0.0, self.moving_since_code + moving * self.dt)
        target = self.functions.update(
            t, self.dt, hit_p, hit_w, seen, follow, slip,
            est.since_code / ex.scenario.cell_size if odo else None,
            self.moving_since_code if odo else None,
            est.code_read if odo else None,
        )  # fmt: skip
        # the drive's limit ramps down at the braking deceleration and up at the restart acceleration (nothing to
        # ramp while no robot is limited: every limit and target inf, every clock at rate 1)
        if np.isfinite(target).any() or np.isfinite(self.limit).any():
            if not np.array_equal(self.limit, target):  # (at its target the ramp leaves a limit as it is)
                self.limit = ramp_limit(self.limit, target, sp.decel, sp.restart_accel, self.dt)
            limited = np.isfinite(self.limit)
            self.limited_periods += limited
            rim_ref = np.abs(v_ref) + np.abs(w_ref) * agv.track / 2
            self.rate = np.where(
                limited,
                np.where(
                    rim_ref > 1e-9, np.clip(self.limit / np.maximum(rim_ref, 1e-9), 0.0, 1.0), (self.limit > 0) * 1.0
                ),
                1.0,
            )
        else:
            self.rate = np.ones(N)
        grouped = self.group >= 0
        if grouped.any():
            for g in np.unique(self.group[grouped]):
                members = self.group == g
                self.rate[members] = self.rate[members].min()  # a group moves as one: the slowest member's clock
        if self.functions.stuck and not ex._failure:
            i, why = self.functions.stuck[0]
            ex._failure = f"robot {i} is stuck: {why}"
        pose = self._predict(sensed)
        self.scan_wall += _time.perf_counter() - t0
        return pose

    def _predict(self, sensed: np.ndarray) -> np.ndarray:
        """The estimate predicted over each robot's nominal delay: ``control.predict_pose`` (the same arithmetic,
        tested equal), with the delay line's live mask made once per run instead of every period."""
        out = np.array(sensed, dtype=np.float64)  # [N, 3]
        W = self._live  # [L, N] 1 where a pending command is still on its way
        if W is None:
            return out
        agv, dt, p = self.ex.agv, self.dt, self.pending
        v = 0.5 * agv.wheel_radius * (p[..., 0] + p[..., 1]) * W  # [L, N]
        om = agv.wheel_radius * (p[..., 1] - p[..., 0]) / agv.track * W
        turned = np.cumsum(om, axis=0) * dt  # [L, N] heading change after each pending command
        mid = out[None, :, 2] + turned - 0.5 * om * dt
        out[:, 0] += (v * np.cos(mid)).sum(axis=0) * dt
        out[:, 1] += (v * np.sin(mid)).sum(axis=0) * dt
        out[:, 2] = wrap_angle(out[:, 2] + turned[-1])
        return out

    def _what(self, i: int) -> str:
        """What robot i's nearest return in its fields is: robot k, shelf, wall or an unplanned obstacle."""
        r = self.scanner.ranges[i]
        return self._label(self.scanner.hit(i, int(np.argmin(r))))  # (no return reads inf: argmin finds a hit)

    def _label(self, g: int) -> str:
        """The name of what geom g is, as the events give it (made once per geom)."""
        out = self._labels.get(g)
        if out is None:
            sc = self.ex.scene
            if g < 0:
                out = "object"
            elif sc.geom_robot[g] >= 0:
                out = f"robot {int(sc.geom_robot[g])}"
            else:
                name = mujoco.mj_id2name(sc.model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
                if name.startswith("unplanned/"):
                    k = int(name.split("/")[1])
                    out = f"unplanned {self.drops[k].kind} {list(self.drops[k].cell)}"
                else:
                    out = "wall" if "wall" in name else "shelf"
            self._labels[g] = out
        return out

    def drive(self, issued: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """issued: this period's wheel commands float[N, 2] (before the delay line, kept for the prediction);
        applied: what reaches the servos now.  Returns it limited to the drive's safe speed."""
        if not self.enabled:
            return applied
        self.pending[:-1] = self.pending[1:]  # oldest first: shift in place (np.roll would copy the whole line)
        self.pending[-1] = issued
        if not np.isfinite(self.limit).any():
            return applied  # no robot limited
        return limit_wheels(applied, self.limit, self.ex.agv.wheel_radius)

    def ahead(self) -> np.ndarray:
        """Physics steps of reference lookahead per robot int[N]: its nominal delay (a command issued now acts then)."""
        return self.lag * self.ex.config.substeps if self.enabled else np.zeros(self.N, dtype=np.int64)

    def coordinate(self, robots, group: int) -> None:
        """Robots that start a synchronised group move (a rotation cycle) together; ``release`` each at its end."""
        self.group[np.asarray(list(robots), dtype=np.int64)] = int(group)

    def release(self, robot: int) -> None:
        self.group[int(robot)] = -1

    def holding(self) -> bool:
        """True while some robot is held by a safety function (its plan is delayed, not deadlocked)."""
        return bool(np.any(self.rate == 0.0))

    # ------------------------------------------------------------------ records
    def record(self, rec: dict) -> None:
        """At each trace sample: fold the clearance to unplanned obstacles into the sample's obstacle clearance."""
        if self.dropper is None:
            return
        gap, who = self.dropper.clearance(self.ex._pose(), self.ex.agv.half_length, self.ex.agv.half_width)
        self.unplanned_min = min(self.unplanned_min, gap)
        if gap < rec["obstacle_clearance"][-1]:
            rec["obstacle_clearance"][-1] = gap
            rec["obstacle_robot"][-1] = who

    def report(self, end_time: float) -> dict:
        events = sorted(self.functions.events + (self.dropper.events if self.dropper else []), key=lambda e: e["time"])
        return {
            "mode": ("on" if self.functions_on else "control") if self.enabled else "off",
            "spec": self.spec.to_dict(),
            "nominal_lag_periods": [int(v) for v in self.lag],
            "summary": summarise(events, end_time),
            "events": events,
            "stuck": [{"robot": i, "why": w} for i, w in self.functions.stuck],
            "obstacles": [d.to_dict() for d in self.drops],
            "unplanned_min_clearance": None if not np.isfinite(self.unplanned_min) else round(self.unplanned_min, 5),
            "scans": self.scanner.scans,
            "safety_wall_s": round(self.scan_wall, 4),
            "limited_time_s": [round(float(v) * self.dt, 3) for v in self.limited_periods],
        }


def nominal_lag(fleet, num_robots: int, control_dt: float) -> np.ndarray:
    """Each robot's nominal actuation delay int[N] (control periods): a robots entry's fixed latency, else the
    middle of the spec's range.  The fleet model knows this; the sampled delay of the run it does not."""
    if fleet is None:
        return np.zeros(num_robots, dtype=np.int64)
    spec = fleet.spec
    lat = np.full(num_robots, 0.5 * (spec.latency[0] + spec.latency[1]))
    for i, r in enumerate(spec.robots or ()):
        v = r.get("latency")
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            lat[i] = float(v)
        elif isinstance(v, (list, tuple)) and len(v) == 2:
            lat[i] = 0.5 * (float(v[0]) + float(v[1]))
    return np.rint(lat / control_dt).astype(np.int64)


def stop_cause(event: dict) -> str:
    """The category a stop or fault event counts under in reports: robot, shelf, wall, unplanned obstacle, or the
    fault's kind (following_error, wheel_slip, navigation_fault, stuck)."""
    if event["kind"] != "protective_stop":
        return event["kind"]
    c = str(event["cause"])
    return "robot" if c.startswith("robot") else "unplanned obstacle" if c.startswith("unplanned") else c


def safety_columns(info: dict | None) -> dict:
    """A campaign record's safety columns from ``trace.info["safety"]`` ({} without a safety layer, so records of
    runs without one stay as they were)."""
    if not info or info.get("mode") != "on":
        return {}
    s = info["summary"]
    causes: dict[str, int] = {}
    for e in info["events"]:
        if e["kind"] in ("protective_stop", "following_error", "wheel_slip", "navigation_fault", "stuck"):
            k = stop_cause(e)
            causes[k] = causes.get(k, 0) + 1
    return {
        "safety": "on",
        "protective_stops": s["protective_stop"]["count"],
        "slowdowns": s["slowdown"]["count"],
        "following_errors": s["following_error"]["count"],
        "wheel_slips": s["wheel_slip"]["count"],
        "navigation_faults": s["navigation_fault"]["count"],
        "stuck": s["stuck"]["count"],
        "stop_time_s": round(s["protective_stop"]["time_s"], 3),
        "slowdown_time_s": round(s["slowdown"]["time_s"], 3),
        "stop_causes": dict(sorted(causes.items())),
        "unplanned_min_clearance": info.get("unplanned_min_clearance"),
        "safety_wall_s": info.get("safety_wall_s"),
    }


def default_mode(executor: str) -> str:
    """``--safety``'s default: on wherever the executor can delay one robot while the others go on (adg), off for
    the executors that cannot (lockstep's global phases, orca's velocity obstacles): a safety engineer would not
    run a fleet without its safety functions, and where they cannot act the run must say so (``off``)."""
    return "on" if executor == "adg" else "off"


def attach(executor, mode: str = "on", spec: SafetySpec | None = None, drops=(), seed: int = 0):
    """Give ``executor`` its safety layer (``mode`` on), its control part alone (``control``: see SAFETY_MODES) or none
    (off: today's executor, bit for bit); returns it."""
    if mode not in SAFETY_MODES:
        raise InputError(f"--safety must be one of {', '.join(SAFETY_MODES)}, got {mode!r}")
    if mode == "off" and not drops:
        executor.safety = None
        return None
    if mode != "off" and getattr(executor, "kind", "") != "adg":
        raise InputError(
            f"--safety {mode} needs --executor adg (the {getattr(executor, 'kind', '?')} executor cannot delay one "
            "robot while the others go on); use --safety off"
        )
    executor.safety = SafetyLayer(executor, spec, drops, seed, enabled=mode != "off", functions=mode == "on")
    return executor.safety


def summarise(events: list[dict], end_time: float) -> dict:
    """Counts and total durations per kind (a stop still on at the end counts up to ``end_time``)."""
    kinds = ("protective_stop", "slowdown", "following_error", "wheel_slip", "navigation_fault", "stuck")
    out = {k: {"count": 0, "time_s": 0.0} for k in kinds}
    open_: dict[tuple[int, str], float] = {}
    for e in events:
        k = e["kind"]
        if k in out:
            out[k]["count"] += 1
            open_[(e["robot"], k)] = e["time"]
        elif k.endswith("_end") and (e["robot"], k[:-4]) in open_:
            out[k[:-4]]["time_s"] += e["time"] - open_.pop((e["robot"], k[:-4]))
        elif k == "relocalised" and (e["robot"], "navigation_fault") in open_:
            out["navigation_fault"]["time_s"] += e["time"] - open_.pop((e["robot"], "navigation_fault"))
    for (_, k), t0 in open_.items():
        if k != "stuck":
            out[k]["time_s"] += end_time - t0
    for v in out.values():
        v["time_s"] = round(v["time_s"], 3)
    return out


__all__ = [
    "CAUSES",
    "SAFETY_MODES",
    "SafetyFunctions",
    "SafetyLayer",
    "SafetySpec",
    "attach",
    "default_mode",
    "safety_columns",
    "stop_cause",
    "nominal_lag",
    "Scanner",
    "field_hits",
    "field_hits_ranges",
    "field_lengths",
    "field_speed",
    "ground_slip",
    "limit_wheels",
    "protective_length",
    "ramp_limit",
    "summarise",
    "turn_radius",
]
