"""Physics evaluation of a continuous solver (ORCA) on a benchmark suite: one MuJoCo run per case, each audited.

Every case is run by :class:`tirl_phys.physics.executors.orca.OrcaExecutor` on the AGVs and audited
by :func:`tirl_phys.physics.audit.audit` (MuJoCo contacts).  The report has the grid evaluation's
fields (:mod:`.report`), so ``tirl-phys eval-compare`` puts ORCA beside the grid solvers:

- ``success``: every robot within the goal tolerance at once before the time limit, the grid step
  limit times one nominal cell move (256 x 1.70 s on 40x40 with 0.5 m cells);
- ``steps``: simulated time to success in nominal cell moves ("step equivalents"), the step limit for
  a failure (DHC's convention); ``soc``: the sum over robots of their last arrival times, in the same
  unit; ``bounces``: 0 (no grid rules are applied);
- ends: ``solved``, ``deadlock`` (no progress for the deadlock time) or ``limit`` (time limit).

Per setting the report adds the physics: ``deadlocks``, ``contacts_robot_robot``,
``contacts_robot_obstacle`` (events over all cases), ``collision_free_rate`` (cases without any
contact), ``min_clearance`` (m, over all cases), ``sim_s`` (simulated seconds, all cases),
``velocity_error_max`` (m/s: the largest gap between ORCA's velocity and the one the wheels realised),
``verdicts`` (how many runs the audit called COLLISION / MARGIN / CLEAN).  Each
case's summary (audit verdict and figures, ORCA outcome) is kept as ``DIR/runs/<map>_<agents>_<case>.json``.

Cases run in worker processes (``workers``); results are journaled (``cases.jsonl``), so
``resume`` continues an interrupted evaluation.  Written atomically: report.json, report.md,
success.png, steps.png.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ..atomic import write_text_atomic
from ..cluster import local_map
from ..errors import InputError
from ..experts.solver import EXECUTOR_ALIASES
from ..scenario import Scenario
from .journal import Journal
from .plots import write_plots
from .records import DEADLOCK, LIMIT, SOLVED, CaseRecord
from .report import MARKDOWN, REPORT, build_report, fmt, markdown
from .suites import Suite

CONTINUOUS_SOLVERS = EXECUTOR_ALIASES  # from the solver registry
CELL_SIZE = 0.5  # m: the AGV's cells (assets/agv/README.md); benchmark files carry 1 m


@dataclass(frozen=True)
class PhysicalOptions:
    """max_steps: grid step limit the time limit is derived from (None: 256 / 386); deadlock_time (s);
    cell_size: metres per cell for the benchmark maps; workers: processes; progress: a tqdm bar."""

    max_steps: int | None = None
    deadlock_time: float = 30.0
    cell_size: float = CELL_SIZE
    workers: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise InputError(f"--workers must be >= 1, got {self.workers}")
        if self.max_steps is not None and self.max_steps <= 0:
            raise InputError(f"--max-steps must be positive, got {self.max_steps}")
        if not (math.isfinite(self.deadlock_time) and self.deadlock_time > 0):
            raise InputError(f"--deadlock-time must be a positive number of seconds, got {self.deadlock_time}")
        if not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise InputError(f"--cell-size must be a positive number of metres, got {self.cell_size}")


def run_key(map_size, agents: int, case: int) -> str:
    return f"{map_size}_{agents}_{case:03d}"


def run_case(task: dict) -> tuple[dict, dict]:
    """One case in physics (worker side): (CaseRecord JSON, physics summary).  ``task`` is plain data (spawn-safe)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # lazy: mujoco (the physics) only in the process that runs a case, after OMP_NUM_THREADS is set
    from ..physics.audit import audit
    from ..physics.executors.orca import SUCCESS, TIME_LIMIT, OrcaConfig, OrcaExecutor  # lazy: as above

    w0, c0 = time.perf_counter(), time.process_time()
    sc = Scenario.from_dict(task["scenario"], task["name"])
    ex = OrcaExecutor(sc, OrcaConfig(max_steps=task["max_steps"], deadlock_time=task["deadlock_time"]))
    trace = ex.run_orca()
    result = audit(trace, None)
    o = trace.info["orca"]
    rep = result.to_dict()
    limit = int(trace.info["max_steps"])
    success = bool(trace.success)
    cell = o["cell_time_s"]
    end = SOLVED if success else (LIMIT if o["end"] == TIME_LIMIT else DEADLOCK)
    arrivals = [a for a in o["last_arrival_s"] if a is not None]
    rec = CaseRecord(
        run="main",
        seed=None,
        map_size=task["map_size"],
        agents=task["agents"],
        case=task["case"],
        name=sc.name,
        success=success,
        steps=round(o["time_s"] / cell, 2) if success else limit,
        limit=limit,
        soc=round(sum(arrivals) / cell, 2) if success else None,
        bounces=0,
        end=end,
        wall_s=round(time.perf_counter() - w0, 3),
        detail=None if o["end"] == SUCCESS else o["outcome"],
    )
    summary = {
        "key": run_key(task["map_size"], task["agents"], task["case"]),
        "name": sc.name,
        "end": o["end"],
        "outcome": o["outcome"],
        "sim_s": o["time_s"],
        "step_equivalents": o["step_equivalents"],
        "on_goal": o["on_goal"],
        "clean": result.clean,
        "audit_verdict": rep.get("verdict"),  # COLLISION / MARGIN / CLEAN
        "verdict": result.verdict(),
        "contacts": {k: rep["contacts"][k] for k in ("robot_robot", "robot_obstacle", "max_depth")},
        "contact_events": rep["contacts"]["events"][:20],
        "min_clearance": rep["clearance"]["min"],
        "max_track_error": rep["tracking"]["max_overall"],
        "velocity_error_max": o["velocity_error_max_mps"],
        "velocity_error_rms": o["velocity_error_rms_mps"],
        "cpu_s": round(time.process_time() - c0, 3),
        "wall_s": rec.wall_s,
    }
    return rec.to_json(), summary


def _tasks(suite: Suite, opts: PhysicalOptions) -> list[dict]:
    out = []
    for s in suite.settings:
        for sc, case in zip(s.scenarios, s.cases):
            sized = Scenario(sc.obstacles, sc.starts, sc.goals, opts.cell_size, sc.name)
            out.append(
                {
                    "scenario": sized.to_dict(),
                    "name": sc.name,
                    "map_size": s.map_size,
                    "agents": s.agents,
                    "case": int(case),
                    "max_steps": s.step_limit(opts.max_steps),
                    "deadlock_time": opts.deadlock_time,
                }
            )
    return out


def evaluate_physical(
    solver: str, suite: Suite, out: str | os.PathLike, opts: PhysicalOptions, suite_text: str, resume: bool = False
) -> dict:
    """Run every case of ``suite`` with ``solver`` (``orca``) on the AGVs; write and return the report."""
    if solver not in CONTINUOUS_SOLVERS:
        raise InputError(f"unknown physics solver {solver!r} (expected one of: {', '.join(CONTINUOUS_SOLVERS)})")
    out = Path(out)
    runs_dir = out / "runs"
    config = {
        "solver": solver,
        "suite": suite_text,
        "settings": [[s.map_size, s.agents, list(s.cases)] for s in suite.settings],
        "max_steps": opts.max_steps if opts.max_steps is not None else "auto",
        "deadlock_time": opts.deadlock_time,
        "cell_size": opts.cell_size,
        "physics": True,
    }
    tasks = _tasks(suite, opts)
    with Journal(out, config, resume=resume) as journal:
        done = {(r.map_size, r.agents, r.case) for r in journal.records.values()}
        todo = [t for t in tasks if (t["map_size"], t["agents"], t["case"]) not in done]
        bar = None
        if opts.progress:
            bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="case", desc=f"{solver} physics")

        def finish(rec_json: dict, summary: dict) -> None:
            rec = CaseRecord.from_json(rec_json)
            write_text_atomic(runs_dir / f"{summary['key']}.json", json.dumps(summary, indent=1) + "\n")
            journal.add(rec)
            journal.add_timing("main", None, rec.map_size, rec.agents, 1, summary["wall_s"], summary["cpu_s"])
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{rec.map_size}/{rec.agents}#{rec.case} {rec.end}", refresh=False)

        local_map(run_case, todo, opts.workers, lambda _task, result: finish(*result))
        if bar is not None:
            bar.close()
        report = build_report(config, journal.records.values(), journal.timings)
    add_physics(report, runs_dir)
    write_text_atomic(out / REPORT, json.dumps(report, indent=1) + "\n")
    write_text_atomic(out / MARKDOWN, physical_markdown(report))
    write_plots([(solver, report)], out)
    return report


def add_physics(report: dict, runs_dir: Path) -> None:
    """Add each setting's physics figures (from DIR/runs/*.json) to the report's rows."""
    for row in report["results"]:
        summaries = []
        for c in report["cases"]:
            if c["map_size"] == row["map_size"] and c["agents"] == row["agents"]:
                p = runs_dir / f"{run_key(c['map_size'], c['agents'], c['case'])}.json"
                if p.is_file():
                    summaries.append(json.loads(p.read_text()))
        clear = [s["min_clearance"] for s in summaries if s["min_clearance"] is not None]
        row["deadlocks"] = sum(s["end"] == "deadlock" for s in summaries)
        row["contacts_robot_robot"] = sum(s["contacts"]["robot_robot"] for s in summaries)
        row["contacts_robot_obstacle"] = sum(s["contacts"]["robot_obstacle"] for s in summaries)
        free = [s["contacts"]["robot_robot"] + s["contacts"]["robot_obstacle"] == 0 for s in summaries]
        row["collision_free_rate"] = round(sum(free) / len(free), 4) if free else None
        row["min_clearance"] = min(clear) if clear else None
        row["sim_s"] = round(sum(s["sim_s"] for s in summaries), 2)
        row["velocity_error_max"] = max((s["velocity_error_max"] for s in summaries), default=None)
        row["audited"] = len(summaries)
        verdicts: dict[str, int] = {}
        for s in summaries:
            if s.get("audit_verdict"):
                verdicts[s["audit_verdict"]] = verdicts.get(s["audit_verdict"], 0) + 1
        row["verdicts"] = verdicts


def physical_markdown(report: dict) -> str:
    """report.md: the grid evaluation's table, then the physics of every setting."""
    cfg = report.get("config", {})
    lines = [
        markdown(report).rstrip("\n"),
        "",
        "## Physics (MuJoCo AGVs, every run audited)",
        "",
        f"Cells {cfg.get('cell_size', CELL_SIZE):g} m; steps are simulated seconds divided by one nominal cell move "
        "(the grid's step), the time limit is the step limit in those units; a run without progress for "
        f"{cfg.get('deadlock_time', 30):g} s ends as a deadlock.",
        "",
        "| map | agents | cases | success | deadlocks | time limit | collision-free runs | robot-robot contacts "
        "| robot-obstacle contacts | min clearance (mm) | audit verdicts | simulated s | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["results"]:
        ms = r["map_size"]
        mc = r.get("min_clearance")
        lines.append(
            "| "
            + " | ".join(
                [
                    f"{ms}x{ms}" if isinstance(ms, int) else str(ms),
                    str(r["agents"]),
                    str(r["cases"]),
                    fmt(r, "success_rate", 3),
                    str(r.get("deadlocks", "-")),
                    str(r.get("ends", {}).get(LIMIT, 0)),
                    fmt(r, "collision_free_rate", 3),
                    str(r.get("contacts_robot_robot", "-")),
                    str(r.get("contacts_robot_obstacle", "-")),
                    "-" if mc is None else f"{mc * 1000:.1f}",
                    ", ".join(f"{k} {v}" for k, v in sorted(r.get("verdicts", {}).items())) or "-",
                    f"{r.get('sim_s', 0):.0f}",
                    f"{r.get('cpu_s', 0):.0f}",
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"
