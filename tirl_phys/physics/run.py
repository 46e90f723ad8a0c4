"""The one physics run pipeline: execute, audit, write, render, record.

``run_physics(scenario, out, policy=... | plan=...)`` is what ``tirl-phys reproduce`` and
``tirl-phys simulate`` (and the scripts) call; the commands only parse arguments.  A run folder holds:

- ``video.mp4``      offscreen render (with ``video``): the layout, goal markers, trails, step and time;
- ``recording.rrd``  offline rerun recording (with ``rerun``): cells, obstacles, poses, references,
                     cell path, contacts, tracking error and clearance on timelines ``step`` / ``sim_time``;
- ``audit.json``     the collision / tracking / grid audit (schema: :mod:`tirl_phys.physics.audit`);
- ``plan.json``      the executed discrete plan;
- ``reference.json`` the plan the run is compared with: the pure grid rollout of the same policy and seed
                     (policy mode) or the plan that was executed (plan mode);
- ``trace.npz``, ``trace.json``, ``model.xml``  the sampled physics trace, its metadata and the MJCF
                     scene it ran in (``tirl-phys audit DIR`` re-checks a folder from these).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..frames import cell_to_world
from ..plan import Plan
from ..scenario import Scenario
from . import gl
from .audit import Audit, audit, write_run
from .executors import DEFAULT_EXECUTOR, ExecutorConfig, grid_reference, make_executor  # noqa: F401  (grid_reference: old path)
from .margins import Thresholds
from .safety import attach as attach_safety
from .trace import PhysicsTrace

VIDEO = "video.mp4"
RECORDING = "recording.rrd"
AUDIT = "audit.json"
PLAN = "plan.json"
MAX_VIDEO_SECONDS = 60.0  # longer runs are sped up so the video stays short to render and to watch


@dataclass(frozen=True)
class PhysicsRun:
    """What :func:`run_physics` produced: the run, its audit, the files written and the wall time (s)."""

    out: Path
    trace: PhysicsTrace
    audit: Audit
    source: str
    video: object | None  # render.VideoInfo
    recording: Path | None
    wall_s: float
    timings: dict = dataclasses.field(default_factory=dict)  # wall seconds per phase

    @property
    def ok(self) -> bool:
        """Every robot on its goal and a clean audit (``reproduce`` exits 0 on it)."""
        return bool(self.trace.success and self.audit.clean)


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def video_speed(sim_seconds: float, limit: float = MAX_VIDEO_SECONDS) -> float:
    """Real time for runs up to ``limit`` seconds; faster (a round factor) so longer runs fit in ``limit``."""
    if sim_seconds <= limit:
        return 1.0
    return float(-(-sim_seconds // limit))  # ceil: 2x, 3x, ... so sim time on screen stays readable


def run_physics(
    scenario: Scenario,
    out: str | Path,
    *,
    policy=None,
    plan: Plan | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    config: ExecutorConfig | None = None,
    video: bool = True,
    rerun: bool = True,
    size: tuple[int, int] = (640, 480),
    speed: float | None = None,
    source: str = "",
    info: dict | None = None,
    application_id: str = "tirl_phys",
    progress: bool = True,
    executor: str = DEFAULT_EXECUTOR,
    fleet=None,
    thresholds: Thresholds | None = None,
    settings=None,
    deadlock_time: float | None = None,
    safety: str = "off",
    obstacles=None,
) -> PhysicsRun:
    """Run ``scenario`` in physics with ``policy`` (PolicyLike; closed loop) or ``plan`` and write the run folder.

    The audit compares the executed cells with :func:`grid_reference` (policy mode) or with the plan
    itself (plan mode).  ``speed``: sim seconds per video second (default :func:`video_speed`: real
    time up to a minute of simulated time, faster beyond).  ``info``: extra fields for trace.json.
    ``executor``: a name of :data:`~.executors.EXECUTORS` ("adg", the default, "lockstep" or "orca", which
    takes neither a policy nor a plan); ``settings``: that executor's own settings (AdgSettings, OrcaConfig);
    ``deadlock_time``: s without motion along the plan that end a run (adg, orca; None: their default);
    ``fleet``: a sampled :class:`~tirl_phys.physics.fleet.Fleet` (None: ideal robots); ``thresholds``: the
    audit's margins.  ``safety``: the safety layer, "on" or "off" (:mod:`.safety`); ``obstacles``: an
    :class:`~.obstacles.ObstacleSpec` of unplanned obstacles (sampled with the fleet's seed).
    """
    if video:
        gl.require()  # fail before minutes of simulation, not after
    t0, c0 = time.perf_counter(), time.process_time()
    ex = make_executor(executor, scenario, config, fleet=fleet, settings=settings, deadlock_time=deadlock_time)
    drops = obstacles.sample(scenario, fleet.seed if fleet is not None else 0) if obstacles is not None else ()
    attach_safety(ex, safety, drops=drops, seed=fleet.seed if fleet is not None else 0)
    trace = ex.run(policy=policy, plan=plan, seed=seed, max_steps=max_steps, progress=progress)
    reference = ex.reference(trace, policy=policy, plan=plan, seed=seed)
    timings = {"physics_s": time.perf_counter() - t0, "physics_cpu_s": time.process_time() - c0}
    return finish_run(
        ex,
        trace,
        reference,
        out,
        video=video,
        rerun=rerun,
        size=size,
        speed=speed,
        source=source,
        info=info,
        application_id=application_id,
        progress=progress,
        timings=timings,
        started=t0,
        thresholds=thresholds,
    )


def finish_run(
    executor,
    trace: PhysicsTrace,
    reference: Plan | None,
    out: str | Path,
    *,
    video: bool = True,
    rerun: bool = True,
    size: tuple[int, int] = (640, 480),
    speed: float | None = None,
    source: str = "",
    info: dict | None = None,
    application_id: str = "tirl_phys",
    video_trace=None,
    progress: bool = True,
    timings: dict | None = None,
    started: float | None = None,
    thresholds: Thresholds | None = None,
) -> PhysicsRun:
    """Audit, write, render and record an executed run (any executor with ``model`` and ``agv``).

    ``reference``: the plan the executed cells must equal (None: no grid reference, e.g. ORCA);
    ``video_trace``: what the video shows, when it is not the trace itself.
    """
    t0 = time.perf_counter() if started is None else started
    timings = dict(timings or {})
    trace = dataclasses.replace(trace, info={**trace.info, "source": source, **(info or {})})
    t = time.perf_counter()
    result = audit(trace, reference, thresholds)
    out = write_run(out, trace, result)
    margins = result.to_dict().get("margin_events", [])
    timings["audit_s"] = time.perf_counter() - t
    rendered = None
    if video:
        from .render import render_video  # lazy: the offscreen renderer (OpenGL) only when a video is asked for

        width, height = size
        t, c = time.perf_counter(), time.process_time()
        rendered = render_video(
            executor.scene.render_model(),  # the full scene: the physics model has no visual geoms
            executor.video_view(trace) if video_trace is None else video_trace,
            out / VIDEO,
            width=width,
            height=height,
            speed=speed or video_speed(trace.duration),
            progress=progress,
            markers=marker_list(trace, margins),
        )
        timings["video_s"] = time.perf_counter() - t
        timings["video_cpu_s"] = time.process_time() - c
    recording = None
    if rerun:
        from ..viz.rerun_log import record  # lazy: rerun-sdk only when a recording is asked for

        agv = executor.agv
        footprint = (2 * agv.half_length, 2 * agv.half_width, agv.height)
        t = time.perf_counter()
        recording = record(trace, out / RECORDING, application_id=application_id, footprint=footprint, margins=margins)
        timings["rerun_s"] = time.perf_counter() - t
    return PhysicsRun(out, trace, result, source, rendered, recording, time.perf_counter() - t0, timings)


def marker_list(trace, margin_events: list[dict]) -> list[dict]:
    """Contacts and margin violations as video markers: {time, duration, position, kind, label}."""
    out = [
        {
            "time": c.time,
            "duration": c.duration,
            "position": list(c.position),
            "kind": "contact",
            "label": f"CONTACT {c.body_a.split('/')[0]}-{c.body_b.split('/')[0]}",
        }
        for c in trace.contacts
    ]
    for e in margin_events:
        value = f"{e['value'] * 1000:.1f} mm" if e["kind"] in ("clearance", "obstacle_clearance", "tracking") else ""
        out.append(
            {
                "time": e["time"],
                "duration": e["duration"],
                "position": e["position"],
                "kind": "margin",
                "label": f"MARGIN {e['kind']} {value} {'-'.join(e['robots'][:2])}".strip(),
            }
        )
    return out + safety_markers(trace)


def safety_markers(trace) -> list[dict]:
    """The safety layer's stops and faults as video markers (kind "safety"): at the robot, for the stop's duration."""
    info = trace.info.get("safety") or {}
    kinds = ("protective_stop", "following_error", "wheel_slip", "navigation_fault", "stuck", "obstacle_dropped")
    ends: dict[tuple[int, str], list[float]] = {}
    for e in info.get("events", ()):
        if e["kind"].endswith("_end") or e["kind"] == "relocalised":
            key = (e["robot"], "navigation_fault" if e["kind"] == "relocalised" else e["kind"][:-4])
            ends.setdefault(key, []).append(e["time"])
    out = []
    for e in info.get("events", ()):
        if e["kind"] not in kinds:
            continue
        k = int(np.clip(np.searchsorted(trace.time, e["time"]), 0, len(trace.time) - 1))
        if e["robot"] >= 0:
            x, y = trace.pose[k, e["robot"], :2]
        else:
            x, y = cell_to_world(np.array(e["cell"]), trace.scenario.shape, trace.scenario.cell_size)
        later = [t for t in ends.get((e["robot"], e["kind"]), ()) if t >= e["time"]]
        duration = (min(later) if later else float(trace.time[-1])) - e["time"]
        who = f"robot {e['robot']}" if e["robot"] >= 0 else "obstacle"
        out.append({"time": e["time"], "duration": max(duration, 0.0), "position": [float(x), float(y), 0.0],
                    "kind": "safety", "label": f"{e['kind'].upper()} {who}: {e['cause']}"})  # fmt: skip
    return out


def summary(run: PhysicsRun) -> str:
    """A short multi-line report of a run."""
    tr, r = run.trace, run.audit.to_dict()
    reached = int(np.sum(np.all(tr.plan.positions[-1] == tr.scenario.goals, axis=-1)))
    c = r["clearance"]["min"]
    lines = [
        f"{tr.scenario.summary()}",
        f"source: {run.source}",
        f"{'SUCCESS' if run.ok else 'FAILURE'}: {reached}/{tr.num_robots} robots on their goals after "
        f"{tr.plan.horizon} decision steps, {tr.duration:.1f} s simulated in "
        f"{run.timings.get('physics_s', run.wall_s):.1f} s wall",
        f"contacts {r['contacts']['robot_robot']} robot-robot / {r['contacts']['robot_obstacle']} robot-obstacle; "
        f"min clearance {'n/a' if c is None else f'{c * 1000:.1f} mm'}; "
        f"max tracking error {r['tracking']['max_overall'] * 1000:.2f} mm; grid reference {r['discrete']['reference']}",
        f"audit: {run.audit.verdict()}",
    ]
    files = [AUDIT, PLAN, "trace.npz"]
    if run.video is not None:
        v = run.video
        files.insert(0, VIDEO)
        lines.append(
            f"video: {v.frames} frames at {v.fps:g} fps ({v.seconds:.1f} s), rendered at {v.render_fps:.1f} fps"
        )
    if run.recording is not None:
        files.insert(1 if run.video is not None else 0, RECORDING)
    lines.append(f"wrote {run.out}/: {', '.join(files)}")
    return "\n".join(lines)
