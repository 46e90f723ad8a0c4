"""Physical lifelong runs: the AGVs drive a lifelong grid plan through the ADG executor, audited over the whole run.

The lifelong solver plans on the grid (goals replaced on arrival) and commits its steps; the robots drive the
committed plan's Action Dependency Graph, so no robot waits for a global barrier: each starts its next move as soon
as the robots it depends on have cleared the cell.  The plan is extended while they drive
(:mod:`.extension`): when the lowest robot is ``commit`` grid steps from the plan's end, the planner plans
``extend`` more steps from the committed future configuration (the plan's last) and the graph gets the new moves
appended.  With ``sim_seconds`` the planner stops once that much time has been simulated and the robots finish
what is committed.

Tasks per hour: a task counts when its robot physically reaches its last errand cell (the time its move into
that cell ends, read from the trace), divided by the simulated time.  The grid's prediction for the same run:
tasks per grid step x steps per hour at the nominal step time (one cell move of the fleet's nominal limits,
time-optimal and rest to rest).  Where the difference goes: ``phase_robot_s`` (robot-seconds turning, waiting at
a dependency gate, moving, settling, delayed by the fleet, starved of committed moves).
"""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError
from ..frames import cell_to_world
from ..physics.executors import ExecutorConfig
from ..physics.motion import min_duration
from ..physics.run import RECORDING, VIDEO, finish_run, marker_list, video_speed
from ..plan import Plan
from ..rules import action_between
from ..scenario import Scenario
from .extension import ExtendingAdgExecutor
from .run import GridSession, LifelongRun

ARRIVE_TOLERANCE = 0.2  # cells: a robot this close to a cell centre has reached it (straight runs do not stop)


def nominal_step_s(cell_size: float, config: ExecutorConfig | None = None) -> float:
    """One rest-to-rest cell move at the nominal limits (s): the grid step's length in the grid's prediction."""
    cfg = config or ExecutorConfig()
    return min_duration(cell_size, cfg.linear_limits())


def steps_for_hours(hours: float, cell_size: float, config: ExecutorConfig | None = None) -> int:
    """Grid steps that fill ``hours`` at the nominal step time (the robots take longer: turns, settling, waits)."""
    return max(1, int(math.ceil(hours * 3600.0 / nominal_step_s(cell_size, config))))


def lifelong_plan(run: LifelongRun) -> tuple[Scenario, Plan]:
    """The recorded grid run as a Scenario (starts, final cells) and its Plan."""
    pos = run.history  # int[T+1, N, 2]
    acts = np.maximum(action_between(pos[:-1], pos[1:]), 0)
    p = run.problem
    sc = Scenario(p.obstacles, pos[0], pos[-1], p.cell_size, p.name, source=p.source)
    return sc, Plan(pos, acts, solver=run.solver)


def move_times(trace, plan: Plan, cell_size: float) -> list[np.ndarray]:
    """Per robot, float[M]: the sim time at which each of its cell moves reached the cell (nan: not reached)."""
    pos = plan.positions
    N = pos.shape[1]
    tol = ARRIVE_TOLERANCE * cell_size
    out = []
    t = np.asarray(trace.time)
    xy = np.asarray(trace.pose)[..., :2]  # [S, N, 2]
    grid_shape = trace.scenario.shape
    for i in range(N):
        moved = np.any(pos[1:, i] != pos[:-1, i], axis=-1)
        cells = pos[1:, i][moved]  # [M, 2] cells entered, in order
        times = np.full(len(cells), np.nan)
        if len(cells):
            centres = cell_to_world(cells, grid_shape, cell_size)  # [M, 2]
            k, s = 0, 0
            while k < len(cells) and s < len(t):
                if np.hypot(*(xy[s, i] - centres[k])) <= tol:
                    times[k] = t[s]
                    k += 1
                    continue  # the next cell may be reached in the same sample only if it is the same centre
                s += 1
        out.append(times)
    return out


def task_times(run: LifelongRun, plan: Plan, moves: list[np.ndarray]) -> list[tuple[float, int, int, tuple]]:
    """(sim time, robot, task id, cell) of every finished task (its last errand), nan when not reached."""
    pos = plan.positions
    moved = np.any(pos[1:] != pos[:-1], axis=-1)  # [T, N]
    count = np.vstack([np.zeros((1, pos.shape[1]), dtype=np.int64), np.cumsum(moved, axis=0)])  # moves done by t
    out = []
    for t, i, tid, _k, cell, kind in run.events:
        if kind != "task":
            continue
        m = int(count[t, i])
        when = 0.0 if m == 0 else float(moves[i][m - 1])
        out.append((when, i, tid, cell))
    return out


def record_with_tasks(ex, trace, out: Path, reached: list, margins: list[dict]) -> None:
    """recording.rrd (the run, as ``simulate --rerun`` writes it) and tasks.rrd (a point and label per finished
    task on the same ``sim_time`` timeline) under one recording id: ``rerun recording.rrd tasks.rrd`` shows both."""
    import rerun as rr  # lazy: rerun only with --rerun

    from ..viz.rerun_log import record  # lazy: imports rerun

    rid = str(uuid.uuid4())
    agv = ex.agv
    record(
        trace,
        out / RECORDING,
        recording_id=rid,
        footprint=(2 * agv.half_length, 2 * agv.half_width, agv.height),
        margins=margins,
    )
    sc = trace.scenario
    rec = rr.RecordingStream("tirl_phys", recording_id=rid, send_properties=False)
    with atomic_path(out / "tasks.rrd", suffix=".rrd") as tmp:
        rec.save(tmp)
        for when, i, tid, cell in reached:
            x, y = cell_to_world(np.array([cell]), sc.shape, sc.cell_size)[0]
            rec.set_time("sim_time", duration=float(when))
            rec.log(
                "world/tasks/done",
                rr.Points3D(
                    [[float(x), float(y), 0.05]],
                    radii=0.08 * sc.cell_size,
                    colors=[40, 200, 80],
                    labels=f"task {tid} by robot {i}",
                ),
            )
        rec.flush()
        rec.disconnect()


DEFAULT_COMMIT = 20  # grid steps: the lowest robot this far from the plan's end makes the planner extend it
DEFAULT_EXTEND = 10  # grid steps added per extension


def run_physical(
    session: GridSession,
    out: Path,
    *,
    steps: int | None = None,
    sim_seconds: float | None = None,
    commit: int = DEFAULT_COMMIT,
    extend: int = DEFAULT_EXTEND,
    fleet=None,
    fleet_name: str = "ideal",
    executor: str = "adg",
    video: bool = False,
    rerun: bool = False,
    thresholds=None,
    progress: bool = True,
    sim_dt: float | None = None,
    sleep: bool = False,
) -> tuple[LifelongRun, dict]:
    """Drive the lifelong plan on AGVs while the planner extends it, audit the run -> (the grid run, the physics
    fields of report.json).  The planner stops after ``steps`` grid steps, or once ``sim_seconds`` of simulated
    time have passed (the robots then finish what is committed).  ``sim_dt`` (s): the physics timestep instead of
    the default 5 ms (0.01: about twice the speed; the audit's tracking error and clearances say what it costs)."""
    if executor != "adg":
        raise InputError(f"--executor {executor}: lifelong physics runs use adg")
    if commit < 1 or extend < 1:
        raise InputError(f"--commit-horizon and --extend must be >= 1, got {commit} and {extend}")
    if steps is None and sim_seconds is None:
        raise InputError("a physical lifelong run needs --steps or --sim-hours")
    p = session.problem
    first = session.advance(min(commit + extend, steps or (1 << 30)))
    start = np.concatenate([p.starts[None].astype(np.int64), first])  # [T0+1, N, 2]
    sc0 = Scenario(p.obstacles, p.starts, p.starts, p.cell_size, p.name, source=p.source)
    config = ExecutorConfig(sleep=sleep)
    if sim_dt is not None:
        try:  # (ExecutorConfig checks the timestep against the control period)
            config = ExecutorConfig(sim_dt=sim_dt, sleep=sleep)
        except InputError as exc:
            raise InputError(f"--sim-dt {sim_dt:g}: {exc}") from None
    ex = ExtendingAdgExecutor(sc0, config, None, fleet)
    planning = {"cpu_s": 0.0}

    def extender(k: int) -> np.ndarray | None:
        left = k if steps is None else min(k, steps - session.steps)
        if left <= 0 or (sim_seconds is not None and float(ex.data.time) >= sim_seconds):
            return None
        c0 = time.process_time()
        new = session.advance(left)
        planning["cpu_s"] += time.process_time() - c0
        return new

    t0, c0 = time.perf_counter(), time.process_time()
    trace = ex.run_extending(start, extender, commit, extend, progress=progress)
    plan = ex.full_plan
    reference = plan
    cpu = time.process_time() - c0
    run = session.result()
    sc = ex.scenario
    timings = {"physics_s": time.perf_counter() - t0, "physics_cpu_s": cpu}
    res = finish_run(
        ex,
        trace,
        reference,
        out,
        video=False,
        rerun=rerun,
        source=run.problem.source or run.problem.name,
        info={"lifelong": {"solver": run.solver, "grid_steps": run.steps}},
        progress=progress,
        timings=timings,
        thresholds=thresholds,
    )
    moves = move_times(trace, plan, sc.cell_size)
    done = task_times(run, plan, moves)
    reached = [d for d in done if not math.isnan(d[0]) and d[0] <= trace.duration]
    hours = trace.duration / 3600.0
    step_s = nominal_step_s(sc.cell_size)
    grid_tph = run.task_throughput * 3600.0 / step_s
    tph = len(reached) / hours if hours > 0 else 0.0
    audit = res.audit.to_dict()
    if video:
        from ..physics.render import render_video  # lazy: rendering needs the GL libraries, only with --video

        markers = marker_list(trace, audit.get("margin_events", []))
        for when, i, tid, cell in reached:
            x, y = cell_to_world(np.array([cell]), sc.shape, sc.cell_size)[0]
            markers.append(
                {
                    "time": when,
                    "duration": 0.5,
                    "position": [float(x), float(y), 0.05],
                    "kind": "task",
                    "label": f"task {tid} done by robot {i}",
                }
            )
        render_video(
            ex.scene.render_model(),  # the full scene: the physics model has no visual geoms
            ex.video_view(trace),
            out / VIDEO,
            speed=video_speed(trace.duration),
            progress=progress,
            markers=markers,
        )
    if rerun:
        record_with_tasks(ex, trace, out, reached, audit.get("margin_events", []))
    contacts = audit["contacts"]
    ext = trace.info["extension"]
    return run, {
        "physics": True,
        "fleet": fleet_name,
        "executor": executor,
        "verdict": res.audit.grade,
        "audit": res.audit.verdict().splitlines()[0],
        "contacts": int(contacts["robot_robot"]) + int(contacts["robot_obstacle"]),
        "plan_completed": bool(trace.success),
        "sim_seconds": round(float(trace.duration), 3),
        "physics_cpu_s": round(cpu, 3),
        "planning_cpu_s": round(planning["cpu_s"], 3),
        "commit_horizon": int(commit),
        "sim_dt": float(ex.config.sim_dt),
        "sleep": bool(ex.config.sleep),
        "extend_steps": int(extend),
        "extensions": ext["extensions"],
        "starved_robot_s": ext["starved_robot_s"],
        "phase_robot_s": trace.info["phase_robot_s"],
        "physics_wall_s": round(timings["physics_s"], 3),
        "realtime_factor": round(float(trace.duration) / max(cpu, 1e-9), 3),
        "realtime_factor_physics_only": round(float(trace.duration) / max(cpu - planning["cpu_s"], 1e-9), 3),
        "tasks_finished_physical": len(reached),
        "tasks_per_hour": round(tph, 2),
        "grid_tasks_per_hour": round(grid_tph, 2),
        "nominal_step_s": round(step_s, 4),
        "realised_over_predicted": round(tph / grid_tph, 4) if grid_tph > 0 else 0.0,
        "grid_steps_per_hour_realised": round(run.steps / hours, 2) if hours > 0 else 0.0,
        "task_events": [[round(w, 3), i, tid, list(c)] for w, i, tid, c in reached],
    }
