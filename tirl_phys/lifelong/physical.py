"""Physical lifelong runs: the AGVs drive a lifelong grid plan through the ADG executor, audited over the whole run.

The lifelong solver plans on the grid (goals replaced on arrival) and commits its steps; the executor runs the
committed plan's Action Dependency Graph, so no robot waits for a global barrier: each robot starts its next
move as soon as the robots it depends on have cleared the cell.  Our grid solvers do not react to the robots'
physical timing (they plan in grid steps), so committing the whole plan up front builds the same graph as
extending it every H steps while the robots drive (the graph of a plan prefix is the prefix of the graph: a
move's dependencies lie in earlier steps); the plan is computed before the robots start.

Tasks per hour: a task counts when its robot physically reaches its last errand cell (the time its move into
that cell ends, read from the trace), divided by the simulated time.  The grid's prediction for the same run:
tasks per grid step x steps per hour at the nominal step time (one cell move of the fleet's nominal limits,
time-optimal and rest to rest).
"""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..frames import cell_to_world
from ..physics.executors import ExecutorConfig, make_executor
from ..physics.motion import min_duration
from ..physics.run import RECORDING, VIDEO, finish_run, marker_list, video_speed
from ..plan import Plan
from ..rules import action_between
from ..scenario import Scenario
from .run import LifelongRun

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


def run_physical(
    run: LifelongRun,
    out: Path,
    *,
    fleet=None,
    fleet_name: str = "ideal",
    executor: str = "adg",
    video: bool = False,
    rerun: bool = False,
    thresholds=None,
    progress: bool = True,
) -> dict:
    """Execute the recorded lifelong grid run on AGVs and audit it; the physics fields of report.json."""
    sc, plan = lifelong_plan(run)
    t0, c0 = time.perf_counter(), time.process_time()
    ex = make_executor(executor, sc, None, fleet=fleet)
    trace = ex.run(plan=plan, progress=progress)
    reference = ex.reference(trace, plan=plan)
    cpu = time.process_time() - c0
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
            ex.model,
            ex.video_view(trace),
            out / VIDEO,
            speed=video_speed(trace.duration),
            progress=progress,
            markers=markers,
        )
    if rerun:
        record_with_tasks(ex, trace, out, reached, audit.get("margin_events", []))
    contacts = audit["contacts"]
    return {
        "physics": True,
        "fleet": fleet_name,
        "executor": executor,
        "verdict": res.audit.grade,
        "audit": res.audit.verdict().splitlines()[0],
        "contacts": int(contacts["robot_robot"]) + int(contacts["robot_obstacle"]),
        "plan_completed": bool(trace.success),
        "sim_seconds": round(float(trace.duration), 3),
        "physics_cpu_s": round(cpu, 3),
        "physics_wall_s": round(timings["physics_s"], 3),
        "realtime_factor": round(float(trace.duration) / max(cpu, 1e-9), 3),
        "tasks_finished_physical": len(reached),
        "tasks_per_hour": round(tph, 2),
        "grid_tasks_per_hour": round(grid_tph, 2),
        "nominal_step_s": round(step_s, 4),
        "realised_over_predicted": round(tph / grid_tph, 4) if grid_tph > 0 else 0.0,
        "grid_steps_per_hour_realised": round(run.steps / hours, 2) if hours > 0 else 0.0,
        "task_events": [[round(w, 3), i, tid, list(c)] for w, i, tid, c in reached],
    }
