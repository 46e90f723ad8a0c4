"""Monte-Carlo validation campaign: many physics runs of the same cases over fleet seeds, per executor.

A :class:`Job` is one run, self-contained and picklable (scenario, plan or policy path, fleet spec, seed,
executor, thresholds), so local worker processes and Ray tasks compute exactly the same record from it:
:func:`run_job` is deterministic apart from its timing fields (``cpu_s``, ``wall_s``).

Per (case, executor) one extra run on the ``ideal`` fleet gives ``ideal_makespan_s``; a run's makespan
inflation is ``makespan_s / ideal_makespan_s``.  The fleet of run ``seed`` is ``spec.sample(N, seed)``;
a policy decides with its own seed (``policy_seed``) in every run, so the grid rollout the audit compares
with is the same for all runs of a case and only the fleet varies.

Files in the output folder (all written atomically; ``runs.jsonl`` appended line by line):
``campaign.json`` (what was asked; ``--resume`` refuses a different request), ``runs.jsonl`` (one record
per finished run), ``report.json``, ``report.md``, ``clearance_cdf.png``, ``makespan_inflation.png``,
``verdicts_by_fault.png`` and ``worst/`` (the worst run re-run with its trace, audit, video and .rrd).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..atomic import atomic_path, write_text_atomic
from ..cluster import local_map, ray_map
from ..errors import InputError
from ..plan import Plan
from ..policy_loader import cached_policy as _open_cached
from ..scenario import Scenario
from .audit import audit
from .executors import REGISTRY, make_executor
from .executors.base import check_plan
from .fleet import PRESETS, FleetSpec, run_faults
from .margins import VERDICTS, Thresholds, limits_text
from .run import RECORDING, VIDEO, finish_run
from .safety import attach as attach_safety
from .safety import default_mode as default_safety
from .safety import safety_columns

RUNS = "runs.jsonl"
CONFIG = "campaign.json"
TIMING_FIELDS = ("cpu_s", "wall_s")


@dataclass(frozen=True, eq=False)
class Case:
    """One scenario to validate, with the plan to execute (plan mode) or None (policy mode)."""

    name: str
    scenario: Scenario
    plan: Plan | None = None


@dataclass(frozen=True, eq=False)
class Job:
    case: Case
    executor: str
    seed: int
    fleet: FleetSpec
    thresholds: Thresholds = field(default_factory=Thresholds)
    policy: str | None = None  # checkpoint path (policy mode)
    policy_seed: int = 0
    max_steps: int | None = None
    ideal: bool = False  # the ideal-fleet baseline of (case, executor)
    deadlock_time: float | None = None  # s without progress that end a run (None: the executor's default)
    safety: str = "off"  # the safety layer (tirl_phys.physics.safety): on / off
    obstacles: object = None  # an ObstacleSpec of unplanned obstacles (sampled with the run's seed), or None

    @property
    def key(self) -> tuple:
        return (self.case.name, self.executor, "ideal" if self.ideal else self.fleet.name, int(self.seed), self.ideal)


def cached_policy(path: str):
    """The policy at ``path``, opened once per process (workers run many jobs), on one torch thread."""
    return _open_cached(path, threads=1)  # one decision is a tiny batch: threads only contend


def make_job_executor(kind: str, scenario: Scenario, fleet, deadlock_time: float | None = None):
    """A job's executor (any name of the registry, :func:`.executors.make_executor`)."""
    return make_executor(kind, scenario, fleet=fleet, deadlock_time=deadlock_time)


def execute(job: Job, progress: bool = False):
    """Run one job -> (executor, trace, reference plan or None)."""
    sc = job.case.scenario
    spec = PRESETS["ideal"] if job.ideal else job.fleet
    fleet = spec.sample(sc.num_agents, job.seed)
    ex = make_job_executor(job.executor, sc, fleet, job.deadlock_time)
    drops = job.obstacles.sample(sc, job.seed) if job.obstacles is not None else ()
    attach_safety(ex, job.safety, drops=drops, seed=job.seed)
    follows = REGISTRY[job.executor].follows_plan  # ORCA finds its own paths: no plan, no policy, no reference
    policy = cached_policy(job.policy) if follows and job.policy is not None else None
    plan = job.case.plan if follows and policy is None else None
    trace = ex.run(policy=policy, plan=plan, seed=job.policy_seed, max_steps=job.max_steps, progress=progress)
    return ex, trace, ex.reference(trace, policy=policy, plan=plan, seed=job.policy_seed)


# ---------------------------------------------------------------------------------------------- assembly
def plan_for(scenario: Scenario, solver: str, time_limit: float) -> Plan:
    """The plan ``solver`` finds for one scenario (InputError when it finds none)."""
    from ..experts import solve_detailed  # lazy: the planners (and their numba kernels) only for --solver runs

    res = solve_detailed(scenario, solver, time_limit=time_limit)
    if res.plan is None:
        raise InputError(f"{solver} found no plan for {scenario.name} ({res.status}: {res.reason})")
    return res.plan


def assemble(
    scenarios: list[Scenario],
    *,
    executors: list[str],
    fleet: FleetSpec,
    runs: int,
    thresholds: Thresholds | None = None,
    seed: int = 0,
    policy: str | None = None,
    plan: Plan | None = None,
    plan_source: str = "",
    solver: str | None = None,
    time_limit: float = 10.0,
    policy_seed: int = 0,
    max_steps: int | None = None,
    deadlock_time: float | None = None,
    safety: str | None = None,
    obstacles=None,
) -> tuple[list[Job], dict]:
    """Check everything and build the campaign (nothing written): -> (jobs, config for campaign.json).

    One source: ``policy`` (a checkpoint path), ``plan`` (one scenario; ``plan_source`` names its file),
    ``solver`` (a plan per scenario) or none when every executor finds its own paths (ORCA).  Per case and
    executor: one ideal-fleet run (``seed`` 0) and ``runs`` runs on fleet seeds ``seed`` .. ``seed + runs - 1``.
    ``safety``: on / off, None: each executor's default (:func:`.safety.default_mode`); ``obstacles``: an
    ObstacleSpec (the ideal-fleet baseline runs without them: it measures the plan, not the disturbance).
    """
    thresholds = thresholds or Thresholds()
    if runs <= 0:
        raise InputError(f"--runs must be positive, got {runs}")
    if plan is not None and len(scenarios) != 1:
        raise InputError("--plan executes one saved plan: give its SCENARIO, not --suite")
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        scenarios = [
            Scenario(s.obstacles, s.starts, s.goals, s.cell_size, f"{s.name}#{k}") for k, s in enumerate(scenarios)
        ]
    for s in scenarios:
        fleet.sample(s.num_agents, seed)  # a fleet file for another team size fails here, before any run
    if policy is not None:
        cached_policy(policy)  # a missing or bad checkpoint fails here
        source = f"policy {policy}"
        cases = [Case(s.name, s) for s in scenarios]
    elif plan is not None:
        source = f"plan {plan_source}"
        cases = [Case(scenarios[0].name, scenarios[0], plan)]
    elif solver is None:
        if any(REGISTRY[e].follows_plan for e in executors):
            raise InputError(f"--executor {','.join(executors)}: give --policy, --solver or --plan")
        source = ", ".join(executors)
        cases = [Case(s.name, s) for s in scenarios]
    else:
        source = f"solver {solver}"
        cases = [Case(s.name, s, plan_for(s, solver, time_limit)) for s in scenarios]
    jobs = []
    for case in cases:
        for ex in executors:
            common = dict(case=case, executor=ex, fleet=fleet, thresholds=thresholds, policy=policy,
                          policy_seed=policy_seed, max_steps=max_steps, deadlock_time=deadlock_time,
                          safety=safety or default_safety(ex))  # fmt: skip
            jobs.append(Job(seed=0, ideal=True, **common))
            jobs += [Job(seed=seed + k, obstacles=obstacles, **common) for k in range(runs)]
    for case in cases:  # a plan made for another scenario, or one an executor refuses, fails now, before any file
        for e in executors:
            if case.plan is not None and REGISTRY[e].follows_plan:
                check_plan(case.scenario, case.plan, REGISTRY[e].cls.refuses)
    for case in cases:  # a scenario the AGVs cannot run (e.g. cells too small) fails now, before any file
        make_job_executor(executors[0], case.scenario, fleet.sample(case.scenario.num_agents, seed), deadlock_time)
    config = {
        "source": source,
        "cases": [c.name for c in cases],
        "fleet": fleet.name,
        "fleet_spec": fleet.to_dict(),
        "executors": list(executors),
        "runs": runs,
        "seed": seed,
        "policy_seed": policy_seed,
        "max_steps": max_steps,
        "thresholds": thresholds.to_dict(),
    }
    if deadlock_time is not None:  # only when asked: earlier campaigns' campaign.json stays comparable (--resume)
        config["deadlock_time"] = deadlock_time
    modes = {ex: safety or default_safety(ex) for ex in executors}
    if any(m != "off" for m in modes.values()):  # the same rule: campaigns without the safety layer read as before
        config["safety"] = modes
    if obstacles is not None:
        config["obstacles"] = {"drops": list(obstacles.drops), "random": obstacles.random, "time": list(obstacles.time),
                               "kinds": list(obstacles.kinds)}  # fmt: skip
    return jobs, config


def run_job(job: Job) -> dict:
    """The record of one run (see the module docstring); deterministic apart from cpu_s / wall_s."""
    t0, c0 = time.perf_counter(), time.process_time()
    _, trace, reference = execute(job)
    r = audit(trace, reference, job.thresholds).to_dict()
    broken = [t["name"] for t in r["thresholds"] if not t["ok"]]
    adg = trace.info.get("adg", {})
    return {
        "case": job.case.name,
        "executor": job.executor,
        "fleet": "ideal" if job.ideal else job.fleet.name,
        "seed": int(job.seed),
        "ideal": bool(job.ideal),
        "verdict": r["verdict"],
        "success": bool(trace.success),
        "min_clearance": r["clearance"]["min"],
        "min_obstacle_clearance": r["measured"]["min_obstacle_clearance"],
        "max_tracking_error": r["tracking"]["max_overall"],
        "makespan_s": round(float(trace.duration), 4),
        "ideal_makespan_s": None,  # filled in by the campaign from the (case, executor) ideal run
        "unsettled_steps": len(r["settling"]["unsettled_steps"]),
        "contacts": r["contacts"]["robot_robot"] + r["contacts"]["robot_obstacle"],
        "broken_thresholds": broken,
        "faults": run_faults(trace.info),  # the fleet the run was sampled with (once) and its executor's events
        "steps": r["steps"],
        "estimate_agrees": r["localisation"]["agrees"],  # success and cells are the true ones; False: it erred
        "failure": trace.failure,
        "merge_time_saved_s": adg.get("merge_time_saved_s"),
        **safety_columns(trace.info.get("safety")),
        "cpu_s": round(time.process_time() - c0, 3),
        "wall_s": round(time.perf_counter() - t0, 3),
    }


def without_timing(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


def severity(rec: dict) -> tuple:
    """Sort key, worst first: COLLISION, MARGIN, not at goal, then the smallest clearance."""
    c = rec["min_clearance"]
    return (
        -VERDICTS.index(rec["verdict"]),
        rec["success"],
        c if c is not None else float("inf"),
        -(rec["max_tracking_error"] or 0.0),
    )


# ---------------------------------------------------------------------------------------------- running
def run_campaign(
    jobs: list[Job],
    out: str | os.PathLike,
    config: dict,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = False,
    progress: bool = True,
) -> list[dict]:
    """Run every job not already in ``out/runs.jsonl`` (with ``resume``); returns all records (job order)."""
    d = Path(out)
    runs = d / RUNS
    done: dict[tuple, dict] = {}
    if (d / CONFIG).exists() or runs.exists():
        if not resume:
            raise InputError(f"{d} holds an earlier campaign: pass --resume to continue it, or another --out")
        try:
            before = json.loads((d / CONFIG).read_text())
        except (OSError, json.JSONDecodeError):
            before = None
        if before != json.loads(json.dumps(config)):  # compared as stored (tuples become lists)
            raise InputError(f"{d / CONFIG}: the earlier campaign asked for something else; use another --out")
        raw = runs.read_bytes() if runs.exists() else b""
        for line in raw[: raw.rfind(b"\n") + 1].decode().splitlines():  # a torn last line is dropped
            rec = json.loads(line)
            done[(rec["case"], rec["executor"], rec["fleet"], rec["seed"], rec["ideal"])] = rec
    else:
        d.mkdir(parents=True, exist_ok=True)
        write_text_atomic(d / CONFIG, json.dumps(config, indent=1) + "\n")
    todo = [j for j in jobs if j.key not in done]
    bar = None
    if progress:
        bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="run", desc="validate", smoothing=0.1)
    with open(runs, "a") as f:

        def on_done(job: Job, rec: dict) -> None:
            done[job.key] = rec
            f.write(json.dumps(rec) + "\n")
            f.flush()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{rec['executor']} {rec['verdict']}", refresh=False)

        try:
            if ray_address is not None:
                ray_map(run_job, todo, ray_address, on_done)
            else:
                local_map(run_job, todo, workers, on_done)
        finally:
            if bar is not None:
                bar.close()
    records = [dict(done[j.key]) for j in jobs]
    ideal = {(r["case"], r["executor"]): r["makespan_s"] for r in records if r["ideal"]}
    for r in records:
        r["ideal_makespan_s"] = ideal.get((r["case"], r["executor"]))
    return records


# ---------------------------------------------------------------------------------------------- report
def _pct(values, q):
    return float(np.percentile(values, q)) if len(values) else None


def inflation(rec: dict) -> float | None:
    """A run's makespan / its ideal-fleet makespan; None for a run that did not finish (stopped, or goals not
    reached: its makespan is where it stopped, not what the task took) or without an ideal run."""
    if not rec["success"] or not rec["ideal_makespan_s"]:
        return None
    return rec["makespan_s"] / rec["ideal_makespan_s"]


def summarise(records: list[dict]) -> dict:
    """Per executor (the primary one first, in the order asked): counts, verdicts, contacts, clearance and
    makespan figures (the inflation over finished runs only; stopped and unfinished runs counted apart);
    per fault kind: verdicts."""
    out: dict = {}
    mc = [r for r in records if not r["ideal"]]
    for ex in dict.fromkeys(r["executor"] for r in mc):
        rs = [r for r in mc if r["executor"] == ex]
        clr = [r["min_clearance"] for r in rs if r["min_clearance"] is not None]
        infl = [v for v in map(inflation, rs) if v is not None]
        faults: dict = {}
        for r in rs:
            for k in r["faults"] or ["none"]:
                row = faults.setdefault(k, dict.fromkeys(VERDICTS, 0))
                row[r["verdict"]] += 1
        out[ex] = {
            "runs": len(rs),
            "goals_reached": sum(r["success"] for r in rs),
            "verdicts": {v: sum(r["verdict"] == v for r in rs) for v in VERDICTS},
            "runs_with_contacts": sum(r["contacts"] > 0 for r in rs),
            "contacts": sum(r["contacts"] for r in rs),
            "min_clearance": {"min": min(clr, default=None), "p5": _pct(clr, 5), "median": _pct(clr, 50)},
            "max_tracking_error": max((r["max_tracking_error"] for r in rs), default=None),
            "makespan_s": {"mean": float(np.mean([r["makespan_s"] for r in rs])) if rs else None},
            "makespan_inflation": {
                "mean": float(np.mean(infl)) if infl else None,
                "p95": _pct(infl, 95),
                "runs": len(infl),
            },  # fmt: skip
            "estimate_disagreed": sum(r.get("estimate_agrees") is False for r in rs),  # believed cells were wrong
            "stopped": sum(bool(r["failure"]) for r in rs),  # the executor stopped the run (deadlock, off a cell)
            "unfinished": sum(not r["success"] and not r["failure"] for r in rs),  # time or step limit
            "ideal_makespan_s": sorted({r["ideal_makespan_s"] for r in rs if r["ideal_makespan_s"]}),
            "unsettled_steps": sum(r["unsettled_steps"] for r in rs),
            "merge_time_saved_s": sum(r["merge_time_saved_s"] or 0.0 for r in rs),
            "by_fault": faults,
            "cpu_s": round(sum(r["cpu_s"] for r in rs), 2),
        }
        if any(r.get("safety") == "on" for r in rs):
            out[ex]["safety"] = safety_totals(rs)
    return out


def safety_totals(rs: list[dict]) -> dict:
    """Safety-function figures over runs (records with the safety columns): counts, times, causes, clearance."""
    keys = ("protective_stops", "slowdowns", "following_errors", "wheel_slips", "navigation_faults", "stuck")
    causes: dict[str, int] = {}
    for r in rs:
        for k, n in (r.get("stop_causes") or {}).items():
            causes[k] = causes.get(k, 0) + n
    unplanned = [r["unplanned_min_clearance"] for r in rs if r.get("unplanned_min_clearance") is not None]
    return {
        **{k: sum(r.get(k, 0) for r in rs) for k in keys},
        "runs_with_stops": sum(r.get("protective_stops", 0) > 0 for r in rs),
        "stop_time_s": round(sum(r.get("stop_time_s", 0.0) for r in rs), 3),
        "slowdown_time_s": round(sum(r.get("slowdown_time_s", 0.0) for r in rs), 3),
        "stop_causes": dict(sorted(causes.items())),
        "unplanned_min_clearance": min(unplanned, default=None),
        "safety_wall_s": round(sum(r.get("safety_wall_s") or 0.0 for r in rs), 3),
    }


def _mm(v) -> str:
    return "n/a" if v is None else f"{v * 1000:.1f}"


def report_markdown(config: dict, summary: dict, worst: dict | None) -> str:
    lines = [
        "# Monte-Carlo validation",
        "",
        f"- source: {config['source']}; fleet: {config['fleet']}; runs per case: {config['runs']}; "
        f"cases: {len(config['cases'])}; seeds {config['seed']}..{config['seed'] + config['runs'] - 1}",
        f"- thresholds: {limits_text(Thresholds(**config['thresholds']))}",
        f"- primary executor (the exit status and worst/): {config['executors'][0]}"
        + (f"; compared with: {', '.join(config['executors'][1:])}" if len(config["executors"]) > 1 else ""),
        "- units: lengths in mm, times in s; makespan inflation = makespan / ideal-fleet makespan, over the runs "
        "that reached their goals (stopped: the executor ended the run; unfinished: a time or step limit); goals "
        "and cells from the true poses (estimate wrong: runs where a robot's localisation believed another cell)",
        "",
        "| executor | runs | goals reached | CLEAN | MARGIN | COLLISION | runs with contacts | min clearance mm "
        "(min / p5 / median) | max track mm | makespan inflation (mean / p95, finished runs) | stopped | unfinished "
        "| estimate wrong | unsettled | merge saved s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ex, s in summary.items():
        v, c, m = s["verdicts"], s["min_clearance"], s["makespan_inflation"]
        infl = "n/a" if m["mean"] is None else f"{m['mean']:.3f} / {m['p95']:.3f} ({m['runs']} runs)"
        lines.append(
            f"| {ex} | {s['runs']} | {s['goals_reached']} | {v['CLEAN']} | {v['MARGIN']} | {v['COLLISION']} | "
            f"{s['runs_with_contacts']} | {_mm(c['min'])} / {_mm(c['p5'])} / {_mm(c['median'])} | "
            f"{_mm(s['max_tracking_error'])} | {infl} | {s['stopped']} | {s['unfinished']} | "
            f"{s['estimate_disagreed']} | {s['unsettled_steps']} | {s['merge_time_saved_s']:.1f} |"
        )
    lines += ["", "Verdicts per fault kind (a run counts under every kind present in its fleet):", ""]
    lines += ["| executor | fault | CLEAN | MARGIN | COLLISION |", "|---|---|---|---|---|"]
    for ex, s in summary.items():
        for k, row in sorted(s["by_fault"].items()):
            lines.append(f"| {ex} | {k} | {row['CLEAN']} | {row['MARGIN']} | {row['COLLISION']} |")
    safe = {ex: s["safety"] for ex, s in summary.items() if "safety" in s}
    if safe:
        lines += ["", "Safety functions (docs/safety.md; counts over the runs, times in s of simulated time):", ""]
        lines += [
            "| executor | protective stops (runs) | stop time | slowdowns | slowdown time | following error | "
            "wheel slip | navigation faults | stuck | stop causes | min clearance to unplanned obstacles mm |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for ex, t in safe.items():
            causes = ", ".join(f"{k} {n}" for k, n in t["stop_causes"].items()) or "none"
            lines.append(
                f"| {ex} | {t['protective_stops']} ({t['runs_with_stops']}) | {t['stop_time_s']:.1f} | "
                f"{t['slowdowns']} | {t['slowdown_time_s']:.1f} | {t['following_errors']} | {t['wheel_slips']} | "
                f"{t['navigation_faults']} | {t['stuck']} | {causes} | {_mm(t['unplanned_min_clearance'])} |"
            )
    if worst:
        lines += [
            "",
            f"Worst run: {worst['case']} / {worst['executor']} / seed {worst['seed']}: {worst['verdict']}, "
            f"min clearance {_mm(worst['min_clearance'])} mm, contacts {worst['contacts']}, "
            f"broken: {', '.join(worst['broken_thresholds']) or 'none'} (files in worst/)",
        ]
    extra = ", stop_causes.png" if safe else ""
    lines += ["", f"Plots: clearance_cdf.png, makespan_inflation.png, verdicts_by_fault.png{extra}", ""]
    return "\n".join(lines)


def plot(records: list[dict], out: Path, thresholds: Thresholds) -> list[Path]:
    # lazy: matplotlib (a second or more to import) only when a campaign's report is written
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # lazy: matplotlib, as above

    mc = [r for r in records if not r["ideal"]]
    executors = list(dict.fromkeys(r["executor"] for r in mc))  # the primary one first
    paths = []

    def save(fig, name):
        FigureCanvasAgg(fig)
        p = out / name
        with atomic_path(p, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        paths.append(p)

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for ex in executors:
        v = np.sort([r["min_clearance"] * 1000 for r in mc if r["executor"] == ex and r["min_clearance"] is not None])
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=ex)
    ax.axvline(thresholds.min_clearance * 1000, color="red", ls="--", lw=1, label="threshold")
    ax.axvline(0, color="black", lw=0.8)
    ax.set_xlabel("minimum robot-robot clearance per run (mm, every physics step)")
    ax.set_ylabel("fraction of runs")
    ax.set_title("CDF of minimum clearance")
    ax.legend(loc="best")
    save(fig, "clearance_cdf.png")

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for ex in executors:
        v = [x for x in (inflation(r) for r in mc if r["executor"] == ex) if x is not None]
        if v:
            ax.hist(v, bins=20, alpha=0.6, label=ex)
    ax.set_xlabel("makespan / makespan on the ideal fleet (same executor; runs that reached their goals)")
    ax.set_ylabel("runs")
    ax.set_title("Makespan inflation")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    save(fig, "makespan_inflation.png")

    fig = Figure(figsize=(7.2, 4.2), layout="constrained")
    ax = fig.add_subplot()
    kinds = sorted({k for r in mc for k in (r["faults"] or ["none"])})
    width = 0.8 / max(1, len(executors) * len(VERDICTS))
    colours = {"CLEAN": "tab:green", "MARGIN": "tab:orange", "COLLISION": "tab:red"}
    x = np.arange(len(kinds))
    for a, ex in enumerate(executors):
        for b, v in enumerate(VERDICTS):
            n = [
                sum(r["verdict"] == v for r in mc if r["executor"] == ex and k in (r["faults"] or ["none"]))
                for k in kinds
            ]
            off = (a * len(VERDICTS) + b) * width - 0.4 + width / 2
            ax.bar(x + off, n, width, color=colours[v], alpha=1.0 if a == 0 else 0.55, label=f"{ex} {v}")
    ax.set_xticks(x, kinds, rotation=20)
    ax.set_ylabel("runs")
    ax.set_title("Verdicts per fault kind")
    ax.legend(fontsize=7, ncol=2)
    save(fig, "verdicts_by_fault.png")
    if any(r.get("safety") == "on" for r in mc):
        fig = Figure(figsize=(7.2, 4.2), layout="constrained")
        ax = fig.add_subplot()
        causes = sorted({k for r in mc for k in (r.get("stop_causes") or {})}) or ["none"]
        width = 0.8 / max(1, len(executors))
        for a, ex in enumerate(executors):
            n = [sum((r.get("stop_causes") or {}).get(k, 0) for r in mc if r["executor"] == ex) for k in causes]
            ax.bar(np.arange(len(causes)) + a * width - 0.4 + width / 2, n, width, label=ex)
        ax.set_xticks(np.arange(len(causes)), causes, rotation=20)
        ax.set_ylabel("stops and faults (all runs)")
        ax.set_title("What stopped the robots (protective stops by object seen; faults by kind)")
        ax.legend()
        save(fig, "stop_causes.png")
    return paths


def report_campaign(jobs: list[Job], records: list[dict], config: dict, out: Path, video: bool = True) -> dict:
    """Summarise, plot, keep the primary executor's worst run and write report.json / report.md -> the report.

    The primary executor is the first one asked (``config["executors"][0]``): ``report["ok"]`` (every one of
    its runs reached its goals with a CLEAN verdict: the command's exit status) and ``worst/`` are its; the
    other executors are compared in the tables, not judged."""
    primary = config["executors"][0]
    mc = [(j, r) for j, r in zip(jobs, records) if not r["ideal"]]
    worst_job, worst = worst_run(jobs, records, primary)
    files = keep_worst(worst_job, out / "worst", progress=False, video=video)
    summary = summarise(records)
    plots = plot(records, out, jobs[0].thresholds)
    report = {
        "version": 1,
        "config": config,
        "primary_executor": primary,
        "ok": campaign_ok(records, primary),
        "summary": summary,
        "worst": {**worst, "files": files},
        "plots": [p.name for p in plots],
        "runs": [r for _, r in mc],
        "ideal_runs": [r for r in records if r["ideal"]],
    }
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")
    write_text_atomic(out / "report.md", report_markdown(config, summary, worst))
    return report


def campaign_ok(records: list[dict], primary: str) -> bool:
    """Every Monte-Carlo run of the ``primary`` executor reached its goals with a CLEAN verdict."""
    return all(r["success"] and r["verdict"] == "CLEAN" for r in records if not r["ideal"] and r["executor"] == primary)


def worst_run(jobs: list[Job], records: list[dict], primary: str) -> tuple[Job, dict]:
    """The primary executor's worst Monte-Carlo run (:func:`severity`) and its job."""
    own = [(j, r) for j, r in zip(jobs, records) if not r["ideal"] and r["executor"] == primary]
    return min(own, key=lambda jr: severity(jr[1]))


def summary_lines(report: dict) -> list[str]:
    """One line per executor (the primary one first, the others marked as compared) for the terminal."""
    lines = []
    for ex, s in report["summary"].items():
        v = s["verdicts"]
        infl = s["makespan_inflation"]["mean"]
        clr = s["min_clearance"]["min"]
        clr_text = "n/a" if clr is None else f"{clr * 1000:.1f} mm"
        infl_text = "n/a" if infl is None else f"{infl:.3f} over {s['makespan_inflation']['runs']} finished runs"
        role = "" if ex == report["primary_executor"] else " (compared; not in the exit status)"
        lines.append(
            f"{ex}: {s['runs']} runs, goals reached {s['goals_reached']}/{s['runs']}, CLEAN {v['CLEAN']} / "
            f"MARGIN {v['MARGIN']} / COLLISION {v['COLLISION']}, stopped {s['stopped']}, contacts {s['contacts']}, "
            f"min clearance {clr_text}, makespan inflation {infl_text}{role}"
            + (f"; the estimate was wrong in {s['estimate_disagreed']} runs" if s.get("estimate_disagreed") else "")
        )
    return lines


def keep_worst(job: Job, out: Path, progress: bool = False, video: bool = True) -> dict:
    """Re-run ``job`` (deterministic) and write its run folder: trace, audit, video (contacts and margin
    violations marked where and when they happen) and .rrd (the same events logged)."""
    ex, trace, reference = execute(job)
    run = finish_run(
        ex,
        trace,
        reference,
        out,
        video=video,
        rerun=True,
        source=f"{job.case.name} / {job.executor} / fleet {job.fleet.name} seed {job.seed}",
        progress=progress,
        thresholds=job.thresholds,
    )
    files = {"dir": str(run.out), "rrd": str(run.out / RECORDING)}
    if video:
        files["video"] = str(run.out / VIDEO)
    return files
