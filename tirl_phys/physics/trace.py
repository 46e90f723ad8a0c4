"""The record of one physics run: sampled poses, references, contacts and the executed cell sequence.

A :class:`PhysicsTrace` is a plain frozen dataclass of numpy arrays (no MuJoCo objects), so it can
be saved, reloaded, audited again and re-rendered (``model_xml`` is the compiled scene as MJCF).

On disk (``save(dir)``), all files written atomically (temporary file + rename):
- ``trace.npz``: the sampled arrays (names as the fields) + ``plan_positions``/``plan_actions``;
- ``trace.json``: scalars, the scenario, robot names, contacts, the plan's solver/info;
- ``model.xml``: ``model_xml``.

Units: metres, radians, seconds.  ``K`` = number of samples (every ``record_dt``), ``N`` robots,
``T`` decision steps executed, ``nq`` MuJoCo position coordinates.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic, write_text_atomic
from ..errors import InputError
from ..plan import Plan
from ..scenario import Scenario

CONTACT_KINDS = ("robot-robot", "robot-obstacle")
_ARRAYS = ("time", "step", "pose", "ref_pose", "qpos", "clearance", "track_error", "step_start", "settle_time")
#: arrays of the continuous monitor (absent in traces written before it: load fills them in)
_MONITOR = ("clearance_pair", "obstacle_clearance", "obstacle_robot", "tilt", "slip")
#: per-robot arrays (absent in traces written before them: load derives them from ``step`` / ``pose``)
_PER_ROBOT = ("robot_step", "est_pose")
TRACE_VERSION = 1


@dataclass(frozen=True)
class ContactEvent:
    """One contact between two robots or a robot and an obstacle (floor contacts are never recorded).

    A contact that persists over consecutive physics steps is ONE event: ``time``/``step`` are when it
    began, ``depth`` (metres, >= 0) is the deepest penetration seen and ``position`` (world x, y, z) is
    where that deepest point was; ``duration`` (s) is how long the pair stayed in contact.
    ``body_a`` is always a robot body ("agv3/base"); ``body_b`` a robot body or "obstacle(r,c)".
    """

    time: float
    step: int
    kind: str  # "robot-robot" | "robot-obstacle"
    body_a: str
    body_b: str
    depth: float
    position: tuple[float, float, float]
    duration: float = 0.0

    def to_dict(self) -> dict:
        return {
            "time": self.time,
            "step": self.step,
            "kind": self.kind,
            "body_a": self.body_a,
            "body_b": self.body_b,
            "depth": self.depth,
            "position": list(self.position),
            "duration": self.duration,
        }

    @classmethod
    def from_dict(cls, d: dict) -> ContactEvent:
        return cls(
            float(d["time"]),
            int(d["step"]),
            str(d["kind"]),
            str(d["body_a"]),
            str(d["body_b"]),
            float(d["depth"]),
            tuple(float(v) for v in d["position"]),  # type: ignore[arg-type]
            float(d.get("duration", 0.0)),
        )


@dataclass(frozen=True, eq=False)
class PhysicsTrace:
    """Everything measured in one run.

    time float[K] (s); step int[K]: decision step being executed at that sample (0-based);
    pose float[K, N, 3]: measured (x, y, yaw); ref_pose float[K, N, 3]: the reference at that time;
    qpos float[K, nq]: full MuJoCo qpos (for rendering); clearance float[K]: minimum distance between
    any two robot footprints (m; negative = penetration depth; inf with one robot);
    track_error float[K, N]: position error to the reference (m); step_start float[T]: time each
    decision step began; settle_time float[T]: time from the end of that step's reference motion until
    every robot was within the settle tolerances (the step timeout when it never was);
    plan: the executed cell sequence (cells measured at each decision, the actions commanded);
    success: all robots on their goals at the end (and no failure); failure: "" or why the run stopped
    early (a robot that left its cell, a timeout); mode: "policy" or "plan"; info: run settings.

    Continuous monitor (every physics step, :mod:`tirl_phys.physics.monitor`): ``clearance`` is the
    minimum robot-robot footprint distance over the physics steps since the previous sample (not at the
    sample), ``clearance_pair`` int[K, 2] the two robots (-1 with one robot); ``obstacle_clearance``
    float[K] the same to obstacle / wall cells and ``obstacle_robot`` int[K] the robot; ``tilt`` float[K]
    the largest body tilt (rad) and ``slip`` float[K] the largest wheel slip (m/s) in the interval.

    Per robot: ``robot_step`` int[K, N] the plan step each robot is executing at the sample (the adg executor
    has no global step: robots run different steps at once; ``step`` is the lowest one); ``est_pose``
    float[K, N, 3] the pose the robot's localisation believed (= ``pose`` without an estimator).  The plan is
    the cells the robots TRULY stood on; ``info["localisation"]`` says whether the believed cells agreed.
    """

    scenario: Scenario
    robot_names: tuple[str, ...]
    sim_dt: float
    control_dt: float
    record_dt: float
    time: np.ndarray
    step: np.ndarray
    pose: np.ndarray
    ref_pose: np.ndarray
    qpos: np.ndarray
    clearance: np.ndarray
    track_error: np.ndarray
    contacts: tuple[ContactEvent, ...]
    plan: Plan
    step_start: np.ndarray
    settle_time: np.ndarray
    success: bool
    model_xml: str
    failure: str = ""
    mode: str = "policy"
    info: dict = field(default_factory=dict)
    clearance_pair: np.ndarray | None = None
    obstacle_clearance: np.ndarray | None = None
    obstacle_robot: np.ndarray | None = None
    tilt: np.ndarray | None = None
    slip: np.ndarray | None = None
    robot_step: np.ndarray | None = None
    est_pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        K = len(self.time)
        fill = {
            "clearance_pair": np.full((K, 2), -1, dtype=np.int64),
            "obstacle_clearance": np.full(K, np.inf),
            "obstacle_robot": np.full(K, -1, dtype=np.int64),
            "tilt": np.zeros(K),
            "slip": np.zeros(K),
            "robot_step": np.repeat(np.asarray(self.step, dtype=np.int64).reshape(-1, 1), len(self.robot_names), 1),
            "est_pose": self.pose,
        }
        for k, v in fill.items():
            if getattr(self, k) is None:
                object.__setattr__(self, k, v)

    @property
    def num_robots(self) -> int:
        return len(self.robot_names)

    @property
    def duration(self) -> float:
        """Simulated time covered (s)."""
        return float(self.time[-1]) if len(self.time) else 0.0

    # ------------------------------------------------------------------ io
    def save(self, directory: str | os.PathLike) -> None:
        """Write trace.npz, trace.json and model.xml into ``directory`` (created if needed), atomically."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: np.asarray(getattr(self, name)) for name in (*_ARRAYS, *_MONITOR, *_PER_ROBOT)}
        arrays["plan_positions"] = self.plan.positions
        arrays["plan_actions"] = self.plan.actions
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        write_bytes_atomic(d / "trace.npz", buf.getvalue())
        meta = {
            "version": TRACE_VERSION,
            "scenario": self.scenario.to_dict(),
            "robot_names": list(self.robot_names),
            "sim_dt": self.sim_dt,
            "control_dt": self.control_dt,
            "record_dt": self.record_dt,
            "contacts": [c.to_dict() for c in self.contacts],
            "plan_solver": self.plan.solver,
            "plan_info": self.plan.info,
            "success": self.success,
            "failure": self.failure,
            "mode": self.mode,
            "info": self.info,
        }
        write_text_atomic(d / "model.xml", self.model_xml)
        # trace.json last: its presence marks a complete trace
        write_text_atomic(d / "trace.json", json.dumps(meta, indent=1) + "\n")

    @classmethod
    def load(cls, directory: str | os.PathLike) -> PhysicsTrace:
        d = Path(directory)
        for name in ("trace.json", "trace.npz", "model.xml"):
            if not (d / name).is_file():
                raise InputError(f"{d}: not a saved physics run (no {name})")
        try:
            meta = json.loads((d / "trace.json").read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"{d / 'trace.json'}: invalid JSON ({exc.msg} at line {exc.lineno})") from None
        if meta.get("version") != TRACE_VERSION:
            raise InputError(f"{d / 'trace.json'}: trace version {meta.get('version')!r}, expected {TRACE_VERSION}")
        try:
            with np.load(d / "trace.npz") as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise InputError(f"{d / 'trace.npz'}: not a readable .npz ({exc})") from None
        missing = [k for k in (*_ARRAYS, "plan_positions", "plan_actions") if k not in arrays]
        if missing:
            raise InputError(f"{d / 'trace.npz'}: missing array(s) {', '.join(missing)}")
        scenario = Scenario.from_dict(meta["scenario"], str(d / "trace.json"))
        plan = Plan(
            arrays["plan_positions"], arrays["plan_actions"], meta.get("plan_solver", ""), meta.get("plan_info")
        )
        return cls(
            scenario=scenario,
            robot_names=tuple(meta["robot_names"]),
            sim_dt=float(meta["sim_dt"]),
            control_dt=float(meta["control_dt"]),
            record_dt=float(meta["record_dt"]),
            contacts=tuple(ContactEvent.from_dict(c) for c in meta["contacts"]),
            plan=plan,
            success=bool(meta["success"]),
            model_xml=(d / "model.xml").read_text(),
            failure=str(meta.get("failure", "")),
            mode=str(meta.get("mode", "policy")),
            info=dict(meta.get("info", {})),
            **{k: arrays[k] for k in _ARRAYS},
            **{k: arrays[k] for k in (*_MONITOR, *_PER_ROBOT) if k in arrays},
        )
