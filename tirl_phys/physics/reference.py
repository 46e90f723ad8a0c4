"""A recorded reproduction (``trajectories/real3/``): the executed plan and the sampled poses a fresh run must match.

``scripts/record_reference.py`` writes it; ``tests/test_reproduce_reference.py`` re-runs the reproduction and
compares (:meth:`Reference.compare`).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .. import __version__
from ..atomic import write_text_atomic
from ..errors import InputError
from ..plan import Plan
from ..resources import REAL3_DIR, data_root
from .control import wrap_angle
from .executors import ExecutorConfig
from .run import PhysicsRun, sha256_file

REFERENCE_DIR = REAL3_DIR  # the recorded reproduction (tirl_phys.resources)
REFERENCE_FORMAT = "tirl_phys.reference"
POSITION_TOLERANCE = 0.001  # m: a fresh run must match the recorded poses this closely ...
YAW_TOLERANCE = 0.5  # degrees: ... and headings (MuJoCo is deterministic on one machine; margin for others)


@dataclass(frozen=True)
class Reference:
    """A recorded reproduction: the executed plan, the sampled poses and how they were produced.

    On disk (``save(dir)``): ``plan.json`` (the executed discrete plan), ``poses.csv`` (one row per
    trace sample: time in s, decision step, then x, y in m and yaw in rad per robot) and
    ``meta.json`` (mode, policy path and sha256 or solver, seed, executor settings and kind, tolerances,
    versions, headline figures).  time float[K]; step int[K]; pose float[K, N, 3].
    """

    plan: object  # Plan
    time: object  # np.ndarray
    step: object
    pose: object
    meta: dict

    @classmethod
    def from_trace(cls, trace, meta: dict) -> Reference:
        return cls(trace.plan, trace.time, trace.step, trace.pose, meta)

    def save(self, directory: str | Path) -> None:
        d = Path(directory)
        self.plan.save(d / "plan.json")
        N = self.pose.shape[1]
        names = self.meta.get("robot_names") or [f"agv{i}" for i in range(N)]
        header = ["time", "step"] + [f"{n}_{c}" for n in names for c in ("x", "y", "yaw")]
        buf = io.StringIO()
        rows = np.column_stack([self.time, self.step, self.pose.reshape(len(self.time), -1)])
        # 0.1 um / 1 urad: far below the comparison tolerance, small enough to diff and read
        np.savetxt(
            buf, rows, fmt=["%.6f", "%d"] + ["%.7f"] * (3 * N), delimiter=",", header=",".join(header), comments=""
        )
        write_text_atomic(d / "poses.csv", buf.getvalue())
        write_text_atomic(d / "meta.json", json.dumps(self.meta, indent=1) + "\n")

    @classmethod
    def load(cls, directory: str | Path) -> Reference:
        d = Path(directory)
        for name in ("meta.json", "plan.json", "poses.csv"):
            if not (d / name).is_file():
                raise InputError(f"{d}: no recorded reference ({name} missing; run scripts/record_reference.py)")
        meta = json.loads((d / "meta.json").read_text())
        if meta.get("format") != REFERENCE_FORMAT:
            raise InputError(f"{d / 'meta.json'}: not a {REFERENCE_FORMAT} file")
        rows = np.loadtxt(d / "poses.csv", delimiter=",", skiprows=1, ndmin=2)
        plan = Plan.load(d / "plan.json")
        N = plan.num_agents
        if rows.shape[1] != 2 + 3 * N:
            raise InputError(f"{d / 'poses.csv'}: {rows.shape[1]} columns, expected {2 + 3 * N} for {N} robots")
        return cls(plan, rows[:, 0], rows[:, 1].astype(np.int64), rows[:, 2:].reshape(len(rows), N, 3), meta)

    def compare(self, trace) -> list[str]:
        """Differences between a fresh run and this reference, one line each (empty: it reproduces)."""
        problems = []
        a, b = self.plan, trace.plan
        if a.positions.shape != b.positions.shape or not np.array_equal(a.positions, b.positions):
            problems.append(f"executed cells differ: reference {a.horizon} steps, fresh run {b.horizon} steps")
        elif not np.array_equal(a.actions, b.actions):
            problems.append("commanded actions differ from the reference")
        if len(trace.time) != len(self.time):
            problems.append(f"{len(trace.time)} trace samples, the reference has {len(self.time)}")
            return problems
        if np.abs(trace.time - self.time).max() > 1e-6 or not np.array_equal(trace.step, self.step):
            problems.append("sample times or decision steps differ from the reference")
        dxy = np.linalg.norm(trace.pose[..., :2] - self.pose[..., :2], axis=-1)  # [K, N]
        dyaw = np.degrees(np.abs(wrap_angle(trace.pose[..., 2] - self.pose[..., 2])))
        tol_p = float(self.meta.get("tolerance", {}).get("position_m", POSITION_TOLERANCE))
        tol_y = float(self.meta.get("tolerance", {}).get("yaw_deg", YAW_TOLERANCE))
        if dxy.max() > tol_p:
            k, i = np.unravel_index(np.argmax(dxy), dxy.shape)
            problems.append(f"robot {i} is {dxy[k, i] * 1000:.3f} mm off the reference at t={self.time[k]:.2f} s")
        if dyaw.max() > tol_y:
            k, i = np.unravel_index(np.argmax(dyaw), dyaw.shape)
            problems.append(f"robot {i} heading is {dyaw[k, i]:.3f} deg off the reference at t={self.time[k]:.2f} s")
        return problems


def reference_meta(
    rep: PhysicsRun, *, mode: str, seed: int, policy: str | None = None, solver: str | None = None
) -> dict:
    """meta.json for a reproduction recorded as the reference (policy: path relative to the checkout)."""
    tr, r = rep.trace, rep.audit.to_dict()
    meta = {
        "format": REFERENCE_FORMAT,
        "version": 1,
        "scenario": tr.scenario.name,
        "mode": mode,
        "policy": None,
        "solver": solver,
        "seed": int(seed),
        "robot_names": list(tr.robot_names),
        "executor": ExecutorConfig().to_dict(),
        "executor_kind": str(tr.info.get("executor", "lockstep")),
        "tolerance": {"position_m": POSITION_TOLERANCE, "yaw_deg": YAW_TOLERANCE},
        "versions": {"tirl_phys": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__},
        "figures": {
            "success": bool(tr.success),
            "clean": bool(rep.audit.clean),
            "steps": int(tr.plan.horizon),
            "sum_of_costs": int(tr.plan.sum_of_costs(tr.scenario.goals)),
            "sim_time_s": round(float(tr.duration), 4),
            "contacts": len(tr.contacts),
            "min_clearance_m": r["clearance"]["min"],
            "max_tracking_error_m": r["tracking"]["max_overall"],
        },
    }
    if policy is not None:
        p = Path(policy)
        root = data_root()  # a shipped policy is recorded as policies/NAME.pt, wherever the data lives
        rel = p.resolve().relative_to(root) if p.resolve().is_relative_to(root) else p
        meta["policy"] = {"path": str(rel), "sha256": sha256_file(p)}
    return meta
