"""Fleet model: how real robots differ from the ideal AGV (per robot, seeded), and what the controller senses.

A :class:`FleetSpec` is a distribution (a preset name or a JSON file); ``spec.sample(num_robots, seed)``
draws a :class:`Fleet`, the concrete per-robot values of one Monte-Carlo run.  Every field, its unit and
what it models (README "Fleet model" has the table with the sources):

- ``limit_scale`` [lo, hi]: the robot's own trajectory limits (speed, acceleration, jerk, linear and
  angular) relative to the nominal ones; the executor does not know them (a worn drive, a heavy load).
- ``slow_probability`` / ``slow_scale``: chance that a robot is a degraded one whose limits are scaled by
  ``slow_scale`` on top (the "30% slower robot" that breaks lockstep execution).
- ``motor_scale`` [lo, hi]: wheel servo strength, applied to the velocity actuators' gain ``kv`` and
  ``forcerange`` (never ``gear``: for a velocity servo that changes the wheel speed, not the strength).
- ``latency`` [lo, hi] s: actuation delay, a delay line on the wheel commands (whole control periods).
- ``friction`` [lo, hi] or null: sliding friction of the wheel-floor contact.  MuJoCo takes the larger of
  the two geoms' coefficients, so the floor is set to 0 and each robot's wheels carry the pair's value.
- ``start_skew`` [lo, hi] s: each robot starts each of its moves this much late (uniform per move).
- ``pause_probability`` / ``pause_duration`` [lo, hi] s: per move, a robot halts before it (blocked or
  faulty) with this probability, for a uniform duration; a ``robots`` entry may give one robot its own
  ``pause_probability`` / ``pause_duration``.
- ``localisation``: ``truth`` (the simulator's pose, the ideal), ``odometry`` (wheel odometry from the
  wheel joint encoders with a per-wheel radius error ``wheel_radius_error`` (relative sigma) and encoder
  noise ``encoder_noise`` (relative sigma of each increment), reset to a floor-code reading whenever the
  robot is within ``code_radius`` m of a cell centre, with reading noise ``code_noise`` (m, rad)), or
  ``gaussian`` (truth plus i.i.d. noise ``pose_noise`` (m, rad) every control period).  With anything but
  ``truth`` the controller, the executor's cell mapping and the dependency checks never see ground truth.

Bad values raise :class:`~tirl_phys.errors.InputError` naming the field (and the file).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..json_config import check_keys, read_json
from . import consts

LOCALISATIONS = ("truth", "odometry", "gaussian")
_RANGES = ("limit_scale", "motor_scale", "latency", "friction", "start_skew", "pause_duration")
_PER_ROBOT = (
    "limit_scale",
    "motor_scale",
    "latency",
    "friction",
    "start_skew",
    "slow",
    "pause_probability",
    "pause_duration",
)  # what a "robots" entry may fix


@dataclass(frozen=True)
class FaultKind:
    """One kind of fleet imperfection, declared once (a new fault is one entry of :data:`FAULTS` and its test).

    name: what a campaign's "verdicts per fault kind" calls it; sampling: the spec fields that draw it;
    acts: where it acts on the robots; attribution: when a run counts under it; present: the robots of a
    sampled :class:`Fleet` that have it, bool[N] (None: an event, counted by the executor when it happens,
    under ``trace.info[event]``); example: spec fields that give every robot the fault (its test)."""

    name: str
    sampling: str
    acts: str
    attribution: str
    present: Callable[[Fleet], np.ndarray] | None
    example: dict
    event: str | None = None


#: Every fault kind; a run counts under each kind its fleet has (``present``) or its executor saw (``event``).
FAULTS: tuple[FaultKind, ...] = (
    FaultKind("slow", "slow_probability, slow_scale", "the robot's own limits (executors: Fleet.limit_scale)",
              "a degraded robot was drawn", lambda f: f.slow, {"slow_probability": 1.0}),
    FaultKind("weak_motor", "motor_scale", "the wheel servos' kv and forcerange (apply_fleet)",
              "a servo below 90% strength", lambda f: f.motor_scale < 0.9, {"motor_scale": 0.8}),
    FaultKind("high_latency", "latency", "the actuation delay line of the wheel commands (executors)",
              "an actuation delay above 50 ms", lambda f: f.latency > 0.05, {"latency": 0.1}),
    FaultKind("low_friction", "friction", "the wheel-floor sliding friction (apply_fleet)",
              "a wheel-floor coefficient below 0.7",
              lambda f: np.zeros(f.num_robots, bool) if f.friction is None else f.friction < 0.7, {"friction": 0.5}),
    FaultKind("skew", "start_skew", "each move's start delay (executors: Fleet.delays)",
              "a start skew above 50 ms possible", lambda f: f.start_skew[:, 1] > 0.05, {"start_skew": [0.0, 0.2]}),
    FaultKind("pause", "pause_probability, pause_duration", "a halt before a move (executors: Fleet.delays)",
              "a pause happened in the run", None, {"pause_probability": 1.0, "pause_duration": 0.5},
              event="pauses"),
)  # fmt: skip
FAULT_KINDS = tuple(k.name for k in FAULTS)


def run_faults(info: dict) -> list[str]:
    """The fault kinds of one run from its trace's info: the sampled fleet's (``info["fleet"]["faults"]``, so
    the fleet is not sampled again) and the events its executor counted (``info["pauses"]``, ...)."""
    fleet = info.get("fleet") or {}
    seen = set(fleet.get("faults", ())) | {k.name for k in FAULTS if k.event and info.get(k.event)}
    return [k.name for k in FAULTS if k.name in seen]


def _range(value, field: str, where: str) -> tuple[float, float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo = hi = float(value)
    elif (
        isinstance(value, (list, tuple))
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        lo, hi = float(value[0]), float(value[1])
    else:
        raise InputError(f"{where}fleet field {field} must be a number or [lo, hi], got {value!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise InputError(f"{where}fleet field {field} must be finite with lo <= hi, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class FleetSpec:
    """A distribution of fleets (see the module docstring for every field)."""

    name: str = "ideal"
    limit_scale: tuple[float, float] = (1.0, 1.0)
    slow_probability: float = 0.0
    slow_scale: float = 0.7
    motor_scale: tuple[float, float] = (1.0, 1.0)
    latency: tuple[float, float] = (0.0, 0.0)
    friction: tuple[float, float] | None = None
    start_skew: tuple[float, float] = (0.0, 0.0)
    pause_probability: float = 0.0
    pause_duration: tuple[float, float] = (0.0, 0.0)
    localisation: str = "truth"
    wheel_radius_error: float = 0.0
    encoder_noise: float = 0.0
    code_radius: float = 0.02
    code_noise: tuple[float, float] = (0.0, 0.0)
    pose_noise: tuple[float, float] = (0.0, 0.0)
    robots: tuple[dict, ...] | None = None  # per-robot fixed values (len == number of robots)
    source: str = ""  # file the spec came from ("" for a preset)

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        for f in _RANGES:
            v = getattr(self, f)
            if v is None and f == "friction":
                continue
            object.__setattr__(self, f, _range(v, f, where))
        positive = {"limit_scale": 0.05, "motor_scale": 0.01, "friction": 0.0}
        for f, low in positive.items():
            v = getattr(self, f)
            if v is not None and v[0] <= low:
                raise InputError(f"{where}fleet field {f} must be > {low:g}, got {list(v)}")
        for f in ("latency", "start_skew", "pause_duration"):
            if getattr(self, f)[0] < 0:
                raise InputError(f"{where}fleet field {f} must be >= 0 s, got {list(getattr(self, f))}")
        for f in ("slow_probability", "pause_probability"):
            p = getattr(self, f)
            if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
                raise InputError(f"{where}fleet field {f} must be a probability in [0, 1], got {p!r}")
        if not (isinstance(self.slow_scale, (int, float)) and 0.05 < self.slow_scale <= 1.0):
            raise InputError(f"{where}fleet field slow_scale must be in (0.05, 1], got {self.slow_scale!r}")
        if self.localisation not in LOCALISATIONS:
            raise InputError(
                f"{where}fleet field localisation must be one of {', '.join(LOCALISATIONS)}, got {self.localisation!r}"
            )
        for f in ("wheel_radius_error", "encoder_noise", "code_radius"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{where}fleet field {f} must be a number >= 0, got {v!r}")
        for f in ("code_noise", "pose_noise"):
            v = getattr(self, f)
            if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
                raise InputError(f"{where}fleet field {f} must be [metres, radians], got {v!r}")
            if min(v) < 0:
                raise InputError(f"{where}fleet field {f} must be >= 0, got {list(v)}")
            object.__setattr__(self, f, (float(v[0]), float(v[1])))
        if self.robots is not None:
            if not isinstance(self.robots, (list, tuple)) or not all(isinstance(r, dict) for r in self.robots):
                raise InputError(f"{where}fleet field robots must be a list of objects, one per robot")
            for k, r in enumerate(self.robots):
                for key, v in r.items():
                    if key not in _PER_ROBOT:
                        raise InputError(
                            f"{where}fleet field robots[{k}].{key} is unknown (per robot: {', '.join(_PER_ROBOT)})"
                        )
                    if key == "slow":
                        if not isinstance(v, bool):
                            raise InputError(f"{where}fleet field robots[{k}].slow must be true or false")
                        continue
                    if key == "pause_probability":  # one robot that halts (blocked, faulty) more often
                        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= 1.0):
                            raise InputError(f"{where}fleet field robots[{k}].pause_probability must be in [0, 1]")
                        continue
                    if key == "pause_duration":
                        if _range(v, f"robots[{k}].pause_duration", where)[0] < 0:
                            raise InputError(f"{where}fleet field robots[{k}].pause_duration must be >= 0 s")
                        continue
                    lo, _ = _range(v, f"robots[{k}].{key}", where)
                    if key in ("latency", "start_skew") and lo < 0:
                        raise InputError(f"{where}fleet field robots[{k}].{key} must be >= 0 s, got {v!r}")
                    if key not in ("latency", "start_skew") and lo <= 0:
                        raise InputError(f"{where}fleet field robots[{k}].{key} must be > 0, got {v!r}")
            object.__setattr__(self, "robots", tuple(dict(r) for r in self.robots))

    # ------------------------------------------------------------------ io
    @classmethod
    def from_dict(cls, d: dict, source: str = "") -> FleetSpec:
        where = f"{source}: " if source else ""
        if not isinstance(d, dict):
            raise InputError(f"{where}a fleet file must hold a JSON object")
        d = dict(d)
        base: dict = {}
        if "preset" in d:
            base = dataclasses.asdict(preset(d.pop("preset")))
            base.pop("source", None)
        names = {f.name for f in dataclasses.fields(cls)} - {"source"}
        check_keys(d, names, source, "fleet field")
        base.update(d)
        if "name" not in d:  # a file is named by itself, also when it starts from a preset
            base["name"] = Path(source).stem if source else "custom"
        return cls(**base, source=source)

    @classmethod
    def load(cls, path: str | Path) -> FleetSpec:
        p = Path(path)
        return cls.from_dict(read_json(p, "fleet file"), str(p))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("source")
        d["robots"] = list(self.robots) if self.robots is not None else None
        return d

    # ------------------------------------------------------------------ sampling
    @property
    def is_ideal(self) -> bool:
        """True when every robot is the nominal one: the executor then runs exactly its historical code path."""
        return self.sample(1, 0).is_ideal and self.robots is None

    def sample(self, num_robots: int, seed: int) -> Fleet:
        """The fleet of one run: per-robot values drawn from ``default_rng([seed, 0x f1ee7])``."""
        if self.robots is not None and len(self.robots) != num_robots:
            where = f"{self.source}: " if self.source else ""
            raise InputError(
                f"{where}fleet field robots has {len(self.robots)} entries, the scenario has {num_robots} robots"
            )
        rng = np.random.default_rng([int(seed), 0xF1EE7])
        N = int(num_robots)

        def draw(r: tuple[float, float]) -> np.ndarray:
            return rng.uniform(r[0], r[1], N) if r[1] > r[0] else np.full(N, r[0])

        limit = draw(self.limit_scale)
        slow = rng.random(N) < self.slow_probability
        motor = draw(self.motor_scale)
        latency = draw(self.latency)
        friction = draw(self.friction) if self.friction is not None else None
        skew = np.tile(np.array(self.start_skew, dtype=np.float64), (N, 1))  # [N, 2] per-move range
        radius_err = (
            rng.normal(0.0, self.wheel_radius_error, (N, 2)) if self.wheel_radius_error > 0 else np.zeros((N, 2))
        )
        for i, r in enumerate(self.robots or ()):
            if "limit_scale" in r:
                limit[i] = (
                    r["limit_scale"] if not isinstance(r["limit_scale"], list) else rng.uniform(*r["limit_scale"])
                )
            if "slow" in r:
                slow[i] = r["slow"]
            if "motor_scale" in r:
                motor[i] = (
                    r["motor_scale"] if not isinstance(r["motor_scale"], list) else rng.uniform(*r["motor_scale"])
                )
            if "latency" in r:
                latency[i] = r["latency"] if not isinstance(r["latency"], list) else rng.uniform(*r["latency"])
            if "start_skew" in r:
                skew[i] = _range(r["start_skew"], "start_skew", "")
            if "friction" in r:
                if friction is None:
                    friction = np.full(N, np.nan)
                friction[i] = r["friction"] if not isinstance(r["friction"], list) else rng.uniform(*r["friction"])
        limit = np.where(slow, limit * self.slow_scale, limit)
        pause_p = pause_d = None  # per-robot pauses (robots entries); None: the spec's, the same for all
        if any("pause_probability" in r or "pause_duration" in r for r in self.robots or ()):
            pause_p = np.full(N, float(self.pause_probability))
            pause_d = np.tile(np.array(self.pause_duration, dtype=np.float64), (N, 1))
            for i, r in enumerate(self.robots):
                if "pause_probability" in r:
                    pause_p[i] = float(r["pause_probability"])
                if "pause_duration" in r:
                    pause_d[i] = _range(r["pause_duration"], "pause_duration", "")
        return Fleet(
            spec=self,
            seed=int(seed),
            limit_scale=limit,
            slow=slow,
            motor_scale=motor,
            latency=latency,
            friction=friction,
            start_skew=skew,
            wheel_radius_error=radius_err,
            pause_probability=pause_p,
            pause_duration=pause_d,
        )


@dataclass(frozen=True, eq=False)
class Fleet:
    """One run's robots: per-robot arrays float[N] (``wheel_radius_error`` float[N, 2]) plus the spec's
    per-move and sensing settings.  ``rng(stream)`` gives the run's seeded generators for the random events
    (start skew and pauses: "events"; sensor noise: "sensing")."""

    spec: FleetSpec
    seed: int
    limit_scale: np.ndarray
    slow: np.ndarray
    motor_scale: np.ndarray
    latency: np.ndarray
    friction: np.ndarray | None
    start_skew: np.ndarray
    wheel_radius_error: np.ndarray
    pause_probability: np.ndarray | None = None  # float[N] per robot (robots entries), None: the spec's
    pause_duration: np.ndarray | None = None  # float[N, 2] s

    @property
    def num_robots(self) -> int:
        return len(self.limit_scale)

    @property
    def localisation(self) -> str:
        return self.spec.localisation

    @property
    def is_ideal(self) -> bool:
        s = self.spec
        return bool(
            np.all(self.limit_scale == 1.0)
            and np.all(self.motor_scale == 1.0)
            and np.all(self.latency == 0.0)
            and self.friction is None
            and not np.any(self.start_skew)
            and s.pause_probability == 0.0
            and (self.pause_probability is None or not np.any(self.pause_probability))
            and s.localisation == "truth"
        )

    def delays(self, rng: np.random.Generator, robots) -> tuple[np.ndarray, np.ndarray]:
        """(start skew, pause) float[len(robots)] each (s) for a move of each of ``robots``; pause 0 unless drawn."""
        robots = np.asarray(robots, dtype=np.int64).reshape(-1)
        lo, hi = self.start_skew[robots, 0], self.start_skew[robots, 1]
        skew = lo + (hi - lo) * rng.random(len(robots))
        pause = np.zeros(len(robots))
        if self.pause_probability is not None:  # per-robot pauses: the same draws, each robot's own odds
            hit = rng.random(len(robots)) < self.pause_probability[robots]
            lo_p, hi_p = self.pause_duration[robots, 0], self.pause_duration[robots, 1]
            pause = hit * (lo_p + (hi_p - lo_p) * rng.random(len(robots)))
        elif self.spec.pause_probability > 0:
            hit = rng.random(len(robots)) < self.spec.pause_probability
            lo_p, hi_p = self.spec.pause_duration
            pause = hit * (lo_p + (hi_p - lo_p) * rng.random(len(robots)))
        return skew, pause

    def rng(self, stream: str) -> np.random.Generator:
        code = {"events": 1, "sensing": 2}[stream]
        return np.random.default_rng([self.seed, 0xF1EE7, code])

    def faults(self) -> list[str]:
        """The sampled fault kinds of :data:`FAULTS` this run's robots have (events such as pauses are counted by
        the executor when they happen: :func:`run_faults`); [] when none."""
        return [k.name for k in FAULTS if k.present is not None and bool(np.any(k.present(self)))]

    def to_dict(self) -> dict:
        return {
            "name": self.spec.name,
            "seed": self.seed,
            "limit_scale": [round(float(v), 6) for v in self.limit_scale],
            "slow": [bool(v) for v in self.slow],
            "motor_scale": [round(float(v), 6) for v in self.motor_scale],
            "latency": [round(float(v), 6) for v in self.latency],
            "friction": None if self.friction is None else [round(float(v), 6) for v in self.friction],
            "localisation": self.spec.localisation,
            "faults": self.faults(),
        }


#: Presets (README "Fleet model" gives each number's physical meaning and source).
PRESETS: dict[str, FleetSpec] = {
    "ideal": FleetSpec(name="ideal"),
    "realistic": FleetSpec(
        name="realistic",
        limit_scale=(0.9, 1.0),
        slow_probability=0.05,
        slow_scale=0.7,
        motor_scale=(0.85, 1.15),
        latency=(0.02, 0.06),
        friction=(0.6, 1.0),
        start_skew=(0.0, 0.1),
        pause_probability=0.01,
        pause_duration=(0.5, 2.0),
        localisation="odometry",
        wheel_radius_error=0.001,
        encoder_noise=0.01,
        code_radius=0.03,
        code_noise=(0.001, math.radians(0.2)),
    ),
    "harsh": FleetSpec(
        name="harsh",
        limit_scale=(0.7, 1.0),
        slow_probability=0.2,
        slow_scale=0.6,
        motor_scale=(0.6, 1.2),
        latency=(0.05, 0.15),
        friction=(0.3, 0.7),
        start_skew=(0.0, 0.3),
        pause_probability=0.05,
        pause_duration=(1.0, 5.0),
        localisation="odometry",
        wheel_radius_error=0.01,
        encoder_noise=0.03,
        code_radius=0.02,
        code_noise=(0.003, math.radians(0.5)),
    ),
}


def preset(name: str) -> FleetSpec:
    if name not in PRESETS:
        raise InputError(f"unknown fleet preset {name!r} (known: {', '.join(PRESETS)}; or a .json file)")
    return PRESETS[name]


def resolve(value: str | FleetSpec | None) -> FleetSpec:
    """A preset name, a JSON file path or a spec -> FleetSpec (None: ideal)."""
    if value is None:
        return PRESETS["ideal"]
    if isinstance(value, FleetSpec):
        return value
    text = str(value)
    if text in PRESETS:
        return PRESETS[text]
    if text.endswith(".json") or Path(text).exists():
        return FleetSpec.load(text)
    return preset(text)


def apply_fleet(model, scene, fleet: Fleet) -> None:
    """Write the fleet's plant changes into a compiled model (motor strength, wheel-floor friction).

    Velocity servos: force = kv (ctrl - qvel), clamped to forcerange; kv is gainprm[0] and -biasprm[2].
    Friction: MuJoCo uses max(geom1, geom2) per coefficient, so the floor goes to 0 and each robot's wheel
    spheres carry the pair's sliding friction (torsional and rolling keep the wheel's values).
    """
    import mujoco  # lazy: fleet specs are read by commands that never simulate (eval, train)

    for i in range(fleet.num_robots):
        k = float(fleet.motor_scale[i])
        for act in (scene.act_left[i], scene.act_right[i]):
            model.actuator_gainprm[act, 0] *= k
            model.actuator_biasprm[act, 2] *= k
            model.actuator_forcerange[act] *= k
    if fleet.friction is not None:
        model.geom_friction[scene.floor_geom] = 0.0
        for i, name in enumerate(scene.robot_names):
            mu = fleet.friction[i]
            for g in consts.WHEEL_GEOMS:
                gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}/{g}")
                if np.isfinite(mu):
                    model.geom_friction[gid, 0] = float(mu)
