"""``tirl-phys reproduce``: the paper's three-robot experiment, in MuJoCo, headless, in one command.

The scenario (``trajectories/real3/scenario.json``: 6 columns x 4 rows, three AGVs whose shortest
paths conflict) runs closed loop with the shipped policy on simulated differential-drive AGVs.
Written to ``--out`` (default ``out/real3``):

- ``video.mp4``      offscreen render: the whole layout, goal markers, robot trails, step and time;
- ``recording.rrd``  offline rerun recording (cells, obstacles, poses, references, cell path,
                     contacts, tracking error and clearance; timelines ``step`` and ``sim_time``);
- ``audit.json``     the collision / tracking / grid audit (schema: tirl_phys.physics.audit);
- ``plan.json``      the executed discrete plan; plus the trace (trace.npz, trace.json, model.xml)
                     and ``reference.json`` (the pure grid rollout the run is compared with).

Exit status: 0 iff every robot reached its goal and the audit is clean; 1 otherwise; 2 on bad
input (a missing policy file, a bad scenario).  ``--solver odrmstar`` executes the expert's plan
instead of the policy (a check of the physics layer that needs no trained policy).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

NAME = "reproduce"
HELP = (
    "run the three-robot reproduction (trajectories/real3) in physics with the shipped policy: video, recording, audit"
)

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SCENARIO = Path("trajectories") / "real3" / "scenario.json"
DEFAULT_POLICY = Path("policies") / "tirl.pt"
DEFAULT_OUT = Path("out") / "real3"
MAX_VIDEO_SECONDS = 60.0  # longer runs are sped up so the video stays short to render and to watch


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` produced: the run, its audit, the files written and the wall time (s)."""

    out: Path
    trace: object  # PhysicsTrace
    audit: object  # Audit
    source: str
    video: object | None  # VideoInfo
    recording: Path | None
    wall_s: float
    timings: dict = dataclasses.field(default_factory=dict)  # wall seconds per phase

    @property
    def ok(self) -> bool:
        """Every robot on its goal and a clean audit: the command's exit 0."""
        return bool(self.trace.success and self.audit.clean)


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _default(path: Path) -> Path:
    """A default input path: relative to the working directory when it exists there, else to the checkout."""
    return path if path.exists() else REPO_ROOT / path


def video_speed(sim_seconds: float, limit: float = MAX_VIDEO_SECONDS) -> float:
    """Real time for runs up to ``limit`` seconds; faster (a round factor) so longer runs fit in ``limit``."""
    if sim_seconds <= limit:
        return 1.0
    return float(-(-sim_seconds // limit))  # ceil: 2x, 3x, ... so sim time on screen stays readable


def reproduce(
    scenario,
    out: str | Path,
    *,
    policy=None,
    plan=None,
    seed: int = 0,
    max_steps: int | None = None,
    video: bool = True,
    rerun: bool = True,
    size: tuple[int, int] = (640, 480),
    speed: float | None = None,
    source: str = "",
    progress: bool = True,
) -> Reproduction:
    """Run ``scenario`` in physics with ``policy`` (PolicyLike; closed loop) or ``plan`` and write the outputs.

    The audit compares the executed cells with the pure grid rollout of the same policy and seed
    (policy mode) or with the plan itself (plan mode).  ``speed``: sim seconds per video second
    (default: real time up to a minute of simulated time, faster beyond).
    """
    import numpy as np

    from ..physics.audit import audit, write_run
    from ..physics.executor import Executor
    from ..rollout import rollout

    if (policy is None) == (plan is None):
        raise ValueError("pass exactly one of policy and plan")
    if video:
        from ..physics import gl

        gl.require()  # fail before minutes of simulation, not after
    t0, c0 = time.perf_counter(), time.process_time()
    timings = {}  # wall seconds per phase, and CPU seconds (all threads) where contention matters
    ex = Executor(scenario)
    if policy is not None:
        trace = ex.run_policy(policy, seed=seed, max_steps=max_steps, progress=progress)
        reference, _ = rollout(scenario, policy, trace.info["max_steps"], np.random.default_rng(seed))
    else:
        trace = ex.run_plan(plan, progress=progress)
        reference = plan
    timings["physics_s"] = time.perf_counter() - t0
    timings["physics_cpu_s"] = time.process_time() - c0
    trace = dataclasses.replace(trace, info={**trace.info, "source": source})
    t = time.perf_counter()
    result = audit(trace, reference)
    out = write_run(out, trace, result)
    timings["audit_s"] = time.perf_counter() - t
    info = None
    if video:
        from ..physics.render import render_video

        width, height = size
        t, c = time.perf_counter(), time.process_time()
        info = render_video(
            ex.model,
            trace,
            out / "video.mp4",
            width=width,
            height=height,
            speed=speed or video_speed(trace.duration),
            progress=progress,
        )
        timings["video_s"] = time.perf_counter() - t
        timings["video_cpu_s"] = time.process_time() - c
    recording = None
    if rerun:
        from ..viz.rerun_log import record

        agv = ex.agv
        footprint = (2 * agv.half_length, 2 * agv.half_width, agv.height)
        t = time.perf_counter()
        recording = record(trace, out / "recording.rrd", application_id="tirl_phys_reproduce", footprint=footprint)
        timings["rerun_s"] = time.perf_counter() - t
    return Reproduction(out, trace, result, source, info, recording, time.perf_counter() - t0, timings)


def summary(rep: Reproduction) -> str:
    """A short multi-line report of a reproduction."""
    import numpy as np

    tr, r = rep.trace, rep.audit.to_dict()
    reached = int(np.sum(np.all(tr.plan.positions[-1] == tr.scenario.goals, axis=-1)))
    c = r["clearance"]["min"]
    lines = [
        f"{tr.scenario.summary()}",
        f"source: {rep.source}",
        f"{'SUCCESS' if rep.ok else 'FAILURE'}: {reached}/{tr.num_robots} robots on their goals after "
        f"{tr.plan.horizon} decision steps, {tr.duration:.1f} s simulated in "
        f"{rep.timings.get('physics_s', rep.wall_s):.1f} s wall",
        f"contacts {r['contacts']['robot_robot']} robot-robot / {r['contacts']['robot_obstacle']} robot-obstacle; "
        f"min clearance {'n/a' if c is None else f'{c * 1000:.1f} mm'}; "
        f"max tracking error {r['tracking']['max_overall'] * 1000:.2f} mm; grid reference {r['discrete']['reference']}",
        f"audit: {rep.audit.verdict()}",
    ]
    files = ["audit.json", "plan.json", "trace.npz"]
    if rep.video is not None:
        v = rep.video
        files.insert(0, "video.mp4")
        lines.append(
            f"video: {v.frames} frames at {v.fps:g} fps ({v.seconds:.1f} s), rendered at {v.render_fps:.1f} fps"
        )
    if rep.recording is not None:
        files.insert(1 if rep.video is not None else 0, "recording.rrd")
    lines.append(f"wrote {rep.out}/: {', '.join(files)}")
    return "\n".join(lines)


# ---------------------------------------------------------------------- reference trajectories
REFERENCE_DIR = Path("trajectories") / "real3"
REFERENCE_FORMAT = "tirl_phys.reference"
POSITION_TOLERANCE = 0.001  # m: a fresh run must match the recorded poses this closely ...
YAW_TOLERANCE = 0.5  # degrees: ... and headings (MuJoCo is deterministic on one machine; margin for others)


@dataclass(frozen=True)
class Reference:
    """A recorded reproduction: the executed plan, the sampled poses and how they were produced.

    On disk (``save(dir)``): ``plan.json`` (the executed discrete plan), ``poses.csv`` (one row per
    trace sample: time in s, decision step, then x, y in m and yaw in rad per robot) and
    ``meta.json`` (mode, policy path and sha256 or solver, seed, executor settings, tolerances,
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
        import io
        import json

        import numpy as np

        from ..atomic import write_text_atomic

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
        import json

        import numpy as np

        from ..plan import Plan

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
        import numpy as np

        from ..physics.control import wrap_angle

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
    rep: Reproduction, *, mode: str, seed: int, policy: str | None = None, solver: str | None = None
) -> dict:
    """meta.json for a reproduction recorded as the reference (policy: path relative to the checkout)."""
    import mujoco
    import numpy as np

    from .. import __version__
    from ..physics.executor import ExecutorConfig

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
        rel = p.resolve().relative_to(REPO_ROOT) if p.resolve().is_relative_to(REPO_ROOT) else p
        meta["policy"] = {"path": str(rel), "sha256": sha256_file(p)}
    return meta


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--video-size must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise InputError(f"--video-size needs positive even width and height (H.264), got {text!r}")
    return w, h


def add_arguments(p) -> None:
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help=f"output folder (default {DEFAULT_OUT})")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--policy", metavar="CKPT", help=f"policy checkpoint (default {DEFAULT_POLICY})")
    src.add_argument(
        "--solver",
        choices=("odrmstar",),
        help="execute the ODrM* expert's plan instead of the policy (checks the physics layer without a policy)",
    )
    p.add_argument("--scenario", metavar="FILE", help=f"scenario file (default {DEFAULT_SCENARIO})")
    p.add_argument("--no-video", action="store_true", help="skip DIR/video.mp4 (no OpenGL needed)")
    p.add_argument("--no-rerun", action="store_true", help="skip DIR/recording.rrd")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's rng (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="decision-step limit (default: the grid world's, 256)")
    p.add_argument("--video-size", default="640x480", metavar="WxH", help="video resolution (default 640x480)")
    p.add_argument(
        "--video-speed",
        type=float,
        default=None,
        metavar="X",
        help=f"sim seconds per video second (default: real time, faster when the run exceeds {MAX_VIDEO_SECONDS:g} s)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    from ..scenario import Scenario

    size = _size(args.video_size)
    if args.video_speed is not None and not args.video_speed > 0:
        raise InputError(f"--video-speed must be positive, got {args.video_speed}")
    if args.max_steps is not None and args.max_steps < 0:
        raise InputError("--max-steps must be >= 0")
    scenario = Scenario.load(Path(args.scenario) if args.scenario else _default(DEFAULT_SCENARIO))
    policy = plan = None
    if args.solver:
        from ..experts import solve_detailed

        res = solve_detailed(scenario, args.solver)
        if res.plan is None:
            raise InputError(f"{args.solver} found no plan for {scenario.name} ({res.status}: {res.reason})")
        plan, source = res.plan, f"solver {args.solver}"
    else:
        path = Path(args.policy) if args.policy else _default(DEFAULT_POLICY)
        if not path.is_file():
            hint = (
                ""
                if args.policy
                else " (the shipped policy; pass --policy CKPT, or --solver odrmstar to run the expert)"
            )
            raise InputError(f"policy file {path} not found{hint}")
        import torch

        from ..policy import load

        # a decision is one forward pass over 3 observations: extra threads only contend (10x slower
        # on a busy 2-core machine than one thread)
        torch.set_num_threads(1)
        policy = load(path)
        source = f"policy {path} (sha256 {sha256_file(path)[:12]})"
    rep = reproduce(
        scenario,
        args.out,
        policy=policy,
        plan=plan,
        seed=args.seed,
        max_steps=args.max_steps,
        video=not args.no_video,
        rerun=not args.no_rerun,
        size=size,
        speed=args.video_speed,
        source=source,
        progress=not args.no_progress,
    )
    print(summary(rep))
    return 0 if rep.ok else 1
