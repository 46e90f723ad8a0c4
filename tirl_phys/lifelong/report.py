"""Lifelong run outputs: report.json fields, report.md, throughput-over-time and congestion heat-map plots."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..atomic import write_bytes_atomic, write_text_atomic
from .run import LifelongRun

THROUGHPUT_PNG = "throughput.png"
HEATMAP_PNG = "heatmap.png"


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_atomic(path, buf.getvalue())


def rolling(x: np.ndarray, k: int) -> np.ndarray:
    """Trailing mean over k steps (shorter at the start)."""
    c = np.cumsum(np.concatenate([[0.0], np.asarray(x, dtype=np.float64)]))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - k, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_throughput(run: LifelongRun, path: Path, physical: dict | None = None) -> None:
    """Errands and tasks finished per step (trailing mean) and the cumulative mean, over the steps."""
    fig = Figure(figsize=(7, 3.6))
    ax = fig.add_subplot(111)
    t = np.arange(1, run.steps + 1)
    k = max(8, run.steps // 32)
    ax.plot(
        t, rolling(run.errands_per_step, k), color="tab:blue", lw=1, alpha=0.6, label=f"errands/step ({k}-step mean)"
    )
    ax.plot(t, np.cumsum(run.errands_per_step) / t, color="tab:blue", lw=2, label="errands/step (run mean)")
    if run.tasks_finished != run.errands_finished:
        ax.plot(t, np.cumsum(run.tasks_per_step) / t, color="tab:green", lw=2, label="tasks/step (run mean)")
    ax.set_xlabel("grid step")
    ax.set_ylabel("finished per step")
    ax.set_title(f"{run.problem.name}: {run.solver}, {run.problem.team_size} robots")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    if physical:
        ax.text(
            0.01,
            0.97,
            f"physics: {physical['tasks_per_hour']:.0f} tasks/h realised vs "
            f"{physical['grid_tasks_per_hour']:.0f} grid-predicted",
            transform=ax.transAxes,
            va="top",
            fontsize=8,
        )
    fig.tight_layout()
    _save(fig, path)


def plot_heatmap(run: LifelongRun, path: Path) -> None:
    """Congestion: robot-steps spent waiting (with a task, not held) per cell; obstacles grey."""
    fig = Figure(figsize=(6, 5))
    ax = fig.add_subplot(111)
    heat = np.ma.masked_where(run.problem.obstacles, run.heat_waits.astype(np.float64))
    ax.imshow(np.where(run.problem.obstacles, 1.0, np.nan), cmap="Greys", vmin=0, vmax=2, interpolation="nearest")
    im = ax.imshow(heat, cmap="inferno", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="waiting robot-steps")
    ax.set_title(f"congestion: {run.problem.name}, {run.solver}")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    _save(fig, path)


def report_dict(run: LifelongRun, physical: dict | None = None) -> dict:
    p = run.problem
    out = {
        **run.summary(),
        "source": p.source or p.name,
        "problem_info": p.info,
        "unmodelled": [{"field": f, "value": v, "instead": w} for f, v, w in p.unmodelled],
        "delay": None if p.delay is None else {k: getattr(p.delay, k) for k in p.delay.__dataclass_fields__},
        "valid": run.bounces == 0,
        "idle_steps": run.idle.tolist(),
        "wait_steps": run.waits.tolist(),
    }
    if physical:
        out.update(physical)
    return out


def report_md(rep: dict) -> str:
    valid = "yes, 0 bounces" if rep["valid"] else f"no: {rep['bounces']} bounces"
    lines = [
        f"# Lifelong run: {rep['problem']}",
        "",
        f"- solver: `{rep['solver']}`, team size {rep['team_size']}, {rep['steps']} grid steps",
        f"- errands finished {rep['errands_finished']}, tasks finished {rep['tasks_finished']}",
        f"- throughput {rep['throughput']:.3f} errands/step ({rep['task_throughput']:.3f} tasks/step)",
        f"- CPU {rep['cpu_ms_per_step']:.2f} ms per step ({rep['cpu_s']:.2f} s in all)",
        f"- every step under the step rules without a bounce: {valid}",
        f"- idle (no task) steps per robot: mean {rep['idle_steps_mean']}, max {rep['idle_steps_max']}; "
        f"waits per robot: mean {rep['wait_steps_mean']}",
        f"- delays: {rep['delay_events']} events, {rep['held_steps']} held robot-steps",
    ]
    if rep.get("unmodelled"):
        lines += ["", "Fields of the problem the grid does not model:", ""]
        lines += [f"- `{u['field']}` = {u['value']}: {u['instead']}" for u in rep["unmodelled"]]
    if "tasks_per_hour" in rep:
        lines += [
            "",
            "## Physics",
            "",
            f"- fleet `{rep['fleet']}`, executor `{rep['executor']}`, verdict **{rep['verdict']}**, "
            f"contacts {rep['contacts']}",
            f"- simulated {rep['sim_seconds']:.1f} s in {rep['physics_cpu_s']:.1f} s CPU "
            f"({rep['realtime_factor']:.2f}x real time)",
            f"- tasks per hour realised {rep['tasks_per_hour']:.1f} vs the grid's prediction "
            f"{rep['grid_tasks_per_hour']:.1f} (nominal step {rep['nominal_step_s']:.2f} s); "
            f"realised / predicted {rep['realised_over_predicted']:.2f}",
        ]
    lines += ["", f"![throughput]({THROUGHPUT_PNG})", "", f"![heat map]({HEATMAP_PNG})", ""]
    return "\n".join(lines)


def write_report(out: Path, run: LifelongRun, physical: dict | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rep = report_dict(run, physical)
    write_text_atomic(out / "report.json", json.dumps(rep, indent=1, default=str) + "\n")
    write_text_atomic(out / "report.md", report_md(rep))
    plot_throughput(run, out / THROUGHPUT_PNG, physical)
    plot_heatmap(run, out / HEATMAP_PNG)
    return rep
