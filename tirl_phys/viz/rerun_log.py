"""Offline rerun recordings (.rrd) of physics runs: the ONLY module of the project that imports rerun.

A recording holds, in the world frame of :mod:`tirl_phys.frames` (x right, y up, z up,
logged as RIGHT_HAND_Z_UP):

==============================  ===========================================================
entity                          content
==============================  ===========================================================
``world/map/grid``              cell boundary lines (static)
``world/map/obstacles``         one box per obstacle cell (static)
``world/goals``                 one flat square per robot goal, in its colour (static)
``world/robots/<name>``         Transform3D over time (pose x, y, yaw); child ``body`` box
``world/reference/<name>``      the whole reference trajectory (static line) and its current
                                point ``world/reference/<name>/now`` over time
``world/plan/<name>``           the executed cell path as a line through cell centres (static)
``world/plan/cells``            every robot's cell at each decision step
``world/contacts``              one point per contact event, labelled with its bodies and depth
``world/margins``               one point per margin violation (threshold broken without contact), labelled
``world/safety``                one point per safety event (protective stop, slowdown, fault, dropped
                                obstacle) at the robot, labelled with its kind and cause; the unplanned
                                obstacles as boxes ``world/safety/obstacles`` from their drop time
``metrics/obstacle_clearance``  footprint to obstacle / wall distance (minimum over each sample interval)
``metrics/track_error/<name>``  tracking error (m) as Scalars
``metrics/clearance``           minimum clearance between robot bodies (m) as Scalars
``metrics/settle_time``         settle time of each decision step (s) as Scalars
==============================  ===========================================================

Timelines: ``sim_time`` (duration, seconds of simulated time) and ``step`` (decision step,
sequence).  Time series go in bulk through ``send_columns``.  Nothing spawns a viewer or opens a
socket: the stream's only sink is the file, written under a temporary name and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..atomic import atomic_path
from ..frames import cell_to_world
from .palette import robot_colors

OBSTACLE_HEIGHT_FRACTION = 0.5  # obstacle box height as a fraction of the cell size (display only)


def _rgba8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(colors) * 255), 0, 255).astype(np.uint8)


def _yaw_quaternions(yaw: np.ndarray) -> np.ndarray:
    """yaw float[...] -> quaternions float[..., 4] in rerun's xyzw order, rotation about +z."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def _grid_lines(shape: tuple[int, int], cell: float) -> list[np.ndarray]:
    H, W = shape
    lines = [np.array([[c * cell, 0, 0.001], [c * cell, H * cell, 0.001]]) for c in range(W + 1)]
    lines += [np.array([[0, r * cell, 0.001], [W * cell, r * cell, 0.001]]) for r in range(H + 1)]
    return lines


def _indexes(times: np.ndarray, steps: np.ndarray) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("sim_time", duration=np.asarray(times, dtype=np.float64)),
        rr.TimeColumn("step", sequence=steps),
    ]


def _blueprint(names: list[str]) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="layout", origin="world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="tracking error (m)", origin="metrics/track_error"),
                rrb.TimeSeriesView(name="clearance (m)", origin="metrics/clearance"),
                rrb.TimeSeriesView(name="settle time (s)", origin="metrics/settle_time"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _log_static_map(rec: rr.RecordingStream, scenario, colors: np.ndarray) -> None:
    shape, cell = scenario.shape, float(scenario.cell_size)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/map/grid", rr.LineStrips3D(_grid_lines(shape, cell), radii=0.004, colors=[150, 150, 150]), static=True
    )
    obst = np.argwhere(scenario.obstacles)  # [M, 2] cells
    if len(obst):
        h = OBSTACLE_HEIGHT_FRACTION * cell
        xy = cell_to_world(obst, shape, cell)
        centers = np.concatenate([xy, np.full((len(xy), 1), h / 2)], axis=1)
        rec.log(
            "world/map/obstacles",
            rr.Boxes3D(
                centers=centers, half_sizes=[cell / 2, cell / 2, h / 2], colors=[90, 90, 100], fill_mode="solid"
            ),
            static=True,
        )
    goals = cell_to_world(scenario.goals, shape, cell)
    rec.log(
        "world/goals",
        rr.Boxes3D(
            centers=np.concatenate([goals, np.full((len(goals), 1), 0.002)], axis=1),
            half_sizes=[0.35 * cell, 0.35 * cell, 0.002],
            colors=_rgba8(colors * [1, 1, 1, 0.5]),
            labels=[f"goal {i}" for i in range(len(goals))],
            fill_mode="solid",
        ),
        static=True,
    )


def record(
    trace,
    path,
    application_id: str = "tirl_phys",
    *,
    footprint: tuple[float, float, float] | None = None,
    recording_id: str | None = None,
    margins: list[dict] | None = None,
) -> Path:
    """Write ``trace`` (a PhysicsTrace) as an offline rerun recording at ``path`` (atomically); returns the path.

    footprint: robot body (length, width, height) in metres for the drawn box; default: a box
    proportional to the cell.  recording_id: fixed id (e.g. for reproducible files); default random.
    margins: the audit's margin events (``world/margins``: a point where and when a threshold was broken,
    labelled with the threshold and the value); the per-physics-step obstacle clearance is logged too.
    """
    path = Path(path)
    sc = trace.scenario
    cell = float(sc.cell_size)
    times = np.asarray(trace.time, dtype=np.float64)  # [K]
    steps = np.asarray(trace.step, dtype=np.int64)  # [K]
    pose = np.asarray(trace.pose, dtype=np.float64)  # [K, N, 3]
    ref = np.asarray(trace.ref_pose, dtype=np.float64)  # [K, N, 3]
    err = np.asarray(trace.track_error, dtype=np.float64)  # [K, N]
    clearance = np.asarray(trace.clearance, dtype=np.float64)  # [K]
    clearance = np.where(np.isfinite(clearance), clearance, np.nan)  # inf (one robot) would flatten the plot
    K, N, _ = pose.shape
    for name, arr, shape in (
        ("step", steps, (K,)),
        ("time", times, (K,)),
        ("ref_pose", ref, (K, N, 3)),
        ("track_error", err, (K, N)),
        ("clearance", clearance, (K,)),
    ):
        if arr.shape != shape:
            raise ValueError(f"trace {name} has shape {arr.shape}, expected {shape} ({K} samples, {N} robots)")
    # entity paths split at "/": a prefixed name such as "agv0/" must stay one path component
    names = [str(n).strip("/").replace("/", "_") for n in (getattr(trace, "robot_names", None) or ())]
    names = names if len(names) == N else [f"robot{i}" for i in range(N)]
    colors = robot_colors(N)
    length, width, height = footprint or (0.5 * cell, 0.4 * cell, 0.2 * cell)

    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    was_strict = rr.strict_mode()
    rr.set_strict_mode(True)  # a malformed batch must raise, not become a warning and a silently thin file
    # atomic_path: the file sink writes a temporary .rrd beside path, renamed onto it only when complete
    with atomic_path(path, suffix=".rrd") as tmp:
        try:
            rec.save(tmp)
            rec.send_blueprint(_blueprint(names))
            _log_static_map(rec, sc, colors)
            idx = _indexes(times, steps)

            for i, name in enumerate(names):
                color = _rgba8(colors[i])
                base = f"world/robots/{name}"
                rec.log(
                    f"{base}/body",
                    rr.Boxes3D(
                        centers=[0, 0, height / 2],
                        half_sizes=[length / 2, width / 2, height / 2],
                        colors=color,
                        labels=name,
                    ),
                    static=True,
                )
                # heading marker: an arrow along the body's +x
                rec.log(
                    f"{base}/heading", rr.Arrows3D(origins=[0, 0, height], vectors=[0.6 * length, 0, 0]), static=True
                )
                translation = np.concatenate([pose[:, i, :2], np.zeros((K, 1))], axis=1)  # [K, 3]
                rec.send_columns(
                    base,
                    indexes=idx,
                    columns=rr.Transform3D.columns(translation=translation, quaternion=_yaw_quaternions(pose[:, i, 2])),
                )
                ref_xyz = np.concatenate([ref[:, i, :2], np.full((K, 1), 0.003)], axis=1)  # [K, 3]
                rec.log(f"world/reference/{name}", rr.LineStrips3D([ref_xyz], radii=0.006, colors=color), static=True)
                rec.send_columns(
                    f"world/reference/{name}/now",
                    indexes=idx,
                    columns=rr.Points3D.columns(positions=ref_xyz, radii=np.full(K, 0.02)),
                )
                rec.send_columns(
                    f"metrics/track_error/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=err[:, i])
                )
                rec.log(f"metrics/track_error/{name}", rr.SeriesLines(colors=color, names=name), static=True)
            rec.send_columns("metrics/clearance", indexes=idx, columns=rr.Scalars.columns(scalars=clearance))

            _log_plan(rec, trace, names, colors, times)
            _log_contacts(rec, trace.contacts)
            _log_margins(rec, margins)
            _log_safety(rec, trace, cell)
            oc = np.asarray(getattr(trace, "obstacle_clearance", np.full(K, np.inf)), dtype=np.float64)
            if oc.shape == (K,):
                oc = np.where(np.isfinite(oc), oc, np.nan)
                rec.send_columns("metrics/obstacle_clearance", indexes=idx, columns=rr.Scalars.columns(scalars=oc))
        finally:
            rr.set_strict_mode(was_strict)
            rec.flush()
            rec.disconnect()  # closes the file sink before the rename (or the removal on error)
    return path


def _log_plan(rec: rr.RecordingStream, trace, names: list[str], colors: np.ndarray, times: np.ndarray) -> None:
    """The discrete plan: each robot's cell path (static) and all cells per decision step."""
    sc = trace.scenario
    cells = np.asarray(trace.plan.positions, dtype=np.int64)  # [T+1, N, 2]
    T1, N, _ = cells.shape
    xy = cell_to_world(cells, sc.shape, sc.cell_size)  # [T+1, N, 2]
    xyz = np.concatenate([xy, np.full((T1, N, 1), 0.01)], axis=-1)  # [T+1, N, 3]
    for i, name in enumerate(names):
        rec.log(
            f"world/plan/{name}",
            rr.LineStrips3D([xyz[:, i]], radii=0.012, colors=_rgba8(colors[i] * [1, 1, 1, 0.6])),
            static=True,
        )
    # decision step t starts at step_start[t]; the final cells hold from the end of the run
    start = np.asarray(getattr(trace, "step_start", []), dtype=np.float64)
    t_cells = np.concatenate([start[: T1 - 1], [times[-1] if len(times) else 0.0]])
    if len(t_cells) != T1:  # a trace without step starts: place the cells on the step timeline only
        t_cells = None
    idx = [rr.TimeColumn("step", sequence=np.arange(T1))]
    if t_cells is not None:
        idx.append(rr.TimeColumn("sim_time", duration=t_cells))
    cols = rr.Boxes3D.columns(
        centers=xyz.reshape(-1, 3),
        half_sizes=np.tile([0.45 * sc.cell_size, 0.45 * sc.cell_size, 0.002], (T1 * N, 1)),
        colors=np.tile(_rgba8(colors * [1, 1, 1, 0.35]), (T1, 1)),
    ).partition(lengths=np.full(T1, N))
    rec.send_columns("world/plan/cells", indexes=idx, columns=cols)
    settle = np.asarray(getattr(trace, "settle_time", []), dtype=np.float64)
    if len(settle):
        sidx = [rr.TimeColumn("step", sequence=np.arange(len(settle)))]
        if t_cells is not None:
            sidx.append(rr.TimeColumn("sim_time", duration=start[: len(settle)]))
        rec.send_columns("metrics/settle_time", indexes=sidx, columns=rr.Scalars.columns(scalars=settle))


def _log_margins(rec: rr.RecordingStream, events) -> None:
    """Margin violations (a threshold broken without contact) as amber points at their time and place."""
    events = list(events or ())
    if not events:
        return
    t = np.array([e["time"] for e in events], dtype=np.float64)
    s = np.array([e["step"] for e in events], dtype=np.int64)
    pos = np.array([np.asarray(e["position"], dtype=np.float64)[:3] for e in events])
    labels = [
        f"MARGIN {e['kind']}: {e['value']:.4g} (limit {e['limit']:.4g}) {' / '.join(e['robots'])}" for e in events
    ]
    colors = np.tile(np.array([[255, 170, 0, 255]], np.uint8), (len(events), 1))
    cols = rr.Points3D.columns(positions=pos, colors=colors, labels=labels, radii=np.full(len(pos), 0.04))
    rec.send_columns("world/margins", indexes=_indexes(t, s), columns=cols)


SAFETY_COLORS = {"protective_stop": [220, 0, 220], "slowdown": [255, 220, 0], "navigation_fault": [0, 160, 255],
                 "following_error": [255, 90, 0], "wheel_slip": [255, 90, 0], "stuck": [120, 0, 0],
                 "obstacle_dropped": [140, 90, 40]}  # fmt: skip


def _log_safety(rec: rr.RecordingStream, trace, cell: float) -> None:
    """The safety layer's events (trace.info["safety"]) as labelled points at the robot (or obstacle) and time."""
    info = (getattr(trace, "info", None) or {}).get("safety") or {}
    events = [e for e in info.get("events", ()) if not e["kind"].endswith("_end")]
    if not events:
        return
    times = np.asarray(trace.time, dtype=np.float64)
    pose = np.asarray(trace.pose, dtype=np.float64)
    sc = trace.scenario
    t = np.array([e["time"] for e in events], dtype=np.float64)
    k = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
    pos = np.zeros((len(events), 3))
    for n, e in enumerate(events):
        if e["robot"] >= 0:
            pos[n, :2] = pose[k[n], e["robot"], :2]
        else:
            pos[n, :2] = cell_to_world(np.array(e["cell"]), sc.shape, cell)
        pos[n, 2] = 0.3 * cell
    s = np.asarray(trace.step, dtype=np.int64)[k]
    colors = np.array([SAFETY_COLORS.get(e["kind"], [200, 200, 200]) + [255] for e in events], np.uint8)
    labels = [f"{e['kind']}: {e['cause']}" + (f" (robot {e['robot']})" if e["robot"] >= 0 else "") for e in events]
    cols = rr.Points3D.columns(positions=pos, colors=colors, labels=labels, radii=np.full(len(pos), 0.035))
    rec.send_columns("world/safety", indexes=_indexes(t, s), columns=cols)
    for n, e in enumerate(events):
        if e["kind"] != "obstacle_dropped":
            continue
        rec.set_time("sim_time", duration=float(e["time"]))
        half = [0.4 * cell, 0.4 * cell, 0.075] if e["cause"] == "pallet" else [0.1 * cell, 0.1 * cell, 0.3]
        rec.log(f"world/safety/obstacles/{n}", rr.Boxes3D(centers=[[pos[n, 0], pos[n, 1], half[2]]],
                                                           half_sizes=[half], colors=[[140, 90, 40]]))  # fmt: skip


def _log_contacts(rec: rr.RecordingStream, contacts) -> None:
    """Contact events as points at their time (red: robot-robot, orange: robot-obstacle)."""
    contacts = list(contacts or ())
    if not contacts:
        return
    t = np.array([c.time for c in contacts], dtype=np.float64)
    s = np.array([c.step for c in contacts], dtype=np.int64)
    pos = np.array([np.asarray(c.position, dtype=np.float64)[:3] for c in contacts])
    kinds = [str(c.kind) for c in contacts]
    colors = np.array([[230, 30, 30, 255] if "obstacle" not in k else [250, 150, 20, 255] for k in kinds], np.uint8)
    labels = [f"{k}: {c.body_a} / {c.body_b}, depth {1000 * float(c.depth):.1f} mm" for k, c in zip(kinds, contacts)]
    cols = rr.Points3D.columns(positions=pos, colors=colors, labels=labels, radii=np.full(len(pos), 0.03))
    rec.send_columns("world/contacts", indexes=_indexes(t, s), columns=cols)
