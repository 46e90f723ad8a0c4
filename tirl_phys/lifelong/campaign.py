"""Monte-Carlo over fleet seeds for a lifelong problem (``tirl-phys validate PROBLEM``): how many tasks per hour
does this fleet deliver on this layout, safely, and how much does that vary from one fleet draw to the next?

Every run is one physical lifelong run (:func:`.physical.run_physical`: the grid planner extends its plan while
the AGVs drive, ADG, the audit over the whole run) with the fleet sampled from fleet seed SEED + k; the grid
plan does not depend on the fleet (its seed is the solver's), so the spread is the fleet's.  Per run: tasks per
hour realised and grid-predicted, verdict, contacts, minimum clearance, simulated time, real-time factor; the
summary gives their mean, standard deviation, min / max and 5/50/95 percentiles.
"""

from __future__ import annotations

import io
import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from ..atomic import write_bytes_atomic, write_text_atomic
from ..errors import InputError
from ..physics.fleet import resolve
from ..physics.margins import Thresholds
from .generators import GENERATORS, load_problem
from .report import write_report
from .run import GridSession
from .solvers import PolicySolver, make_solver

PLOT = "tasks_per_hour.png"


def is_lifelong_problem(text: str | None) -> bool:
    """A generator spec (pogema-lifelong:..., warehouse-lifelong:...) or a LoRR problem JSON (mapFile, agentFile)."""
    if not text:
        return False
    if text.split(":", 1)[0] in GENERATORS:
        return True
    p = Path(text)
    if p.suffix.lower() != ".json" or not p.is_file():
        return False
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "mapFile" in data and "agentFile" in data


@dataclass(frozen=True)
class LifelongCampaign:
    """What every run shares: the problem, the planner (``solver`` spec or ``policy`` checkpoint), its length
    (``steps`` grid steps or ``sim_seconds``), the extension, the fleet preset/file and the audit thresholds."""

    problem: str
    solver: str | None
    policy: str | None
    shield: str | None
    steps: int | None
    sim_seconds: float | None
    commit: int
    extend: int
    fleet: str
    runs: int
    seed: int
    solver_seed: int = 0
    thresholds: str | None = None
    sleep: bool = False  # parked robots sleep in MuJoCo (run_physical's sleep)


def _solver(c: LifelongCampaign):
    if c.policy:
        from ..policy_loader import load_policy  # lazy: torch, only for a policy campaign
        from ..shield import shielded  # lazy: loads the policy stack

        return PolicySolver(shielded(load_policy(c.policy), c.shield), seed=c.solver_seed)
    return make_solver(c.solver, seed=c.solver_seed)


def one_run(c: LifelongCampaign, fleet_seed: int, out: Path) -> dict:
    """One physical lifelong run with the fleet of ``fleet_seed``; its folder ``out`` (report.json, audit, ...)."""
    from .physical import run_physical  # lazy: MuJoCo

    problem = load_problem(c.problem)
    fleet = resolve(c.fleet).sample(problem.team_size, fleet_seed)
    run, phys = run_physical(
        GridSession(problem, _solver(c), record=True),
        out,
        steps=c.steps,
        sim_seconds=c.sim_seconds,
        commit=c.commit,
        extend=c.extend,
        fleet=fleet,
        fleet_name=c.fleet,
        thresholds=Thresholds.load(c.thresholds),
        progress=False,
        sleep=c.sleep,
    )
    write_report(out, run, phys)
    audit = json.loads((out / "audit.json").read_text()) if (out / "audit.json").is_file() else {}
    return {
        "fleet_seed": int(fleet_seed),
        "verdict": phys["verdict"],
        "valid": run.bounces == 0,
        "contacts": phys["contacts"],
        "min_clearance_m": (audit.get("clearance") or {}).get("min"),
        "tasks_per_hour": phys["tasks_per_hour"],
        "grid_tasks_per_hour": phys["grid_tasks_per_hour"],
        "realised_over_predicted": phys["realised_over_predicted"],
        "tasks_finished_physical": phys["tasks_finished_physical"],
        "grid_steps": run.steps,
        "sim_seconds": phys["sim_seconds"],
        "realtime_factor": phys["realtime_factor"],
        "starved_robot_s": phys["starved_robot_s"],
        "folder": str(out),
    }


def _job(args: tuple) -> dict:
    c, seed, folder = args
    return one_run(c, seed, Path(folder))


def spread(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if not len(v):
        return {}
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    return {
        "mean": round(float(v.mean()), 3),
        "std": round(float(v.std(ddof=1)) if len(v) > 1 else 0.0, 3),
        "min": round(float(v.min()), 3),
        "max": round(float(v.max()), 3),
        "p5": round(float(p5), 3),
        "p50": round(float(p50), 3),
        "p95": round(float(p95), 3),
    }


def summarise(records: list[dict]) -> dict:
    verdicts: dict[str, int] = {}
    for r in records:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    return {
        "runs": len(records),
        "verdicts": verdicts,
        "clean": sum(r["verdict"] == "CLEAN" for r in records),
        "contacts": int(sum(r["contacts"] for r in records)),
        "all_steps_valid": all(r["valid"] for r in records),
        "tasks_per_hour": spread(r["tasks_per_hour"] for r in records),
        "grid_tasks_per_hour": spread(r["grid_tasks_per_hour"] for r in records),
        "realised_over_predicted": spread(r["realised_over_predicted"] for r in records),
        "min_clearance_m": spread(r["min_clearance_m"] for r in records),
        "sim_seconds": spread(r["sim_seconds"] for r in records),
        "realtime_factor": spread(r["realtime_factor"] for r in records),
    }


def plot(records: list[dict], path: Path, title: str) -> None:
    fig = Figure(figsize=(7, 3.4))
    ax = fig.add_subplot(111)
    seeds = [r["fleet_seed"] for r in records]
    colours = ["tab:green" if r["verdict"] == "CLEAN" else "tab:red" for r in records]
    ax.bar(range(len(records)), [r["tasks_per_hour"] for r in records], color=colours, label="realised")
    ax.plot(range(len(records)), [r["grid_tasks_per_hour"] for r in records], "k_", ms=18, mew=2,
            label="grid-predicted")  # fmt: skip
    ax.set_xticks(range(len(records)), [str(s) for s in seeds], fontsize=7)
    ax.set_xlabel("fleet seed (green CLEAN, red not)")
    ax.set_ylabel("tasks per hour")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_atomic(path, buf.getvalue())


def markdown(c: LifelongCampaign, summary: dict, records: list[dict]) -> str:
    planner = c.solver or f"policy {c.policy}" + (f" + {c.shield} shield" if c.shield else "")
    length = f"{c.steps} grid steps" if c.steps else f"{c.sim_seconds:g} s simulated"
    tph, grid = summary["tasks_per_hour"], summary["grid_tasks_per_hour"]
    lines = [
        f"# Lifelong validation: {c.problem}",
        "",
        f"{planner}, {length}, fleet `{c.fleet}`, fleet seeds {c.seed}..{c.seed + c.runs - 1}, adg, plan extended "
        f"when the lowest robot is {c.commit} steps from its end ({c.extend} steps per extension).",
        "",
        f"- verdicts: {summary['verdicts']}; contacts: {summary['contacts']}; every grid step valid: "
        f"{summary['all_steps_valid']}",
        f"- tasks per hour realised: mean {tph.get('mean')} (std {tph.get('std')}, min {tph.get('min')}, "
        f"max {tph.get('max')}, p5 {tph.get('p5')}, p95 {tph.get('p95')})",
        f"- grid-predicted: mean {grid.get('mean')}; realised / predicted: "
        f"{summary['realised_over_predicted'].get('mean')}",
        "",
        f"![tasks per hour]({PLOT})",
        "",
        "| fleet seed | verdict | contacts | min clearance (mm) | tasks/h | grid tasks/h | ratio | simulated (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        mc = r["min_clearance_m"]
        mm = "" if mc is None else f"{1000 * mc:.1f}"
        lines.append(
            f"| {r['fleet_seed']} | {r['verdict']} | {r['contacts']} | {mm} | {r['tasks_per_hour']:.0f} | "
            f"{r['grid_tasks_per_hour']:.0f} | {r['realised_over_predicted']:.3f} | {r['sim_seconds']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def run_lifelong_campaign(c: LifelongCampaign, out: Path, workers: int = 1, progress: bool = True) -> dict:
    """Run the campaign -> its report (also written: DIR/report.json, report.md, tasks_per_hour.png, runs/)."""
    if c.runs < 1:
        raise InputError(f"--runs must be >= 1, got {c.runs}")
    if workers < 1:
        raise InputError(f"--workers must be positive, got {workers}")
    load_problem(c.problem)  # bad input is one line before any run
    _solver(c)
    resolve(c.fleet)
    Thresholds.load(c.thresholds)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, c.seed + k, str(out / "runs" / f"fleet_seed_{c.seed + k}")) for k in range(c.runs)]
    bar = tqdm(total=len(jobs), desc=f"validate {c.problem}", unit="run", disable=not progress)
    records = []
    if workers == 1:
        for job in jobs:
            records.append(_job(job))
            bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for rec in pool.map(_job, jobs):
                records.append(rec)
                bar.update(1)
    bar.close()
    summary = summarise(records)
    report = {
        "kind": "lifelong",
        "config": asdict(c),
        "summary": summary,
        "runs": records,
        "ok": summary["clean"] == len(records) and summary["all_steps_valid"],
    }
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")
    plot(records, out / PLOT, f"{c.problem}: {c.solver or c.policy}, fleet {c.fleet}")
    write_text_atomic(out / "report.md", markdown(c, summary, records))
    return report


def summary_lines(report: dict) -> list[str]:
    s = report["summary"]
    tph = s["tasks_per_hour"]
    return [
        f"{s['runs']} runs: {s['verdicts']}, {s['contacts']} contacts, every grid step valid: {s['all_steps_valid']}",
        f"tasks/h realised: mean {tph['mean']:.1f} (std {tph['std']:.1f}, min {tph['min']:.1f}, max {tph['max']:.1f})"
        f" vs {s['grid_tasks_per_hour']['mean']:.1f} grid-predicted",
    ]


__all__ = ["LifelongCampaign", "is_lifelong_problem", "one_run", "run_lifelong_campaign", "summarise"]
