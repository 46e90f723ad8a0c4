"""``evaluate``: one solver on one suite, from the request to DIR/report.json, report.md and plots.

Steps: decide the runs (``main``, plus ``greedy`` for a stochastic policy) and their seeds; open
the journal (DIR/cases.jsonl; with ``resume`` the cases already there are skipped); build the
tasks of what is missing; run them (in-process, a process pool or Ray) under a tqdm progress
bar; aggregate the journal into the report.  The report depends only on the journal, so an
interrupted and resumed evaluation gives the same report as an uninterrupted one (wall times
aside), and so does any number of workers.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from .. import __version__
from ..errors import InputError
from .journal import Journal
from .plots import write_plots
from .report import build_report, write_report
from .runner import Handler, Task, TaskTime, run_inline, run_pool, run_ray
from .solvers import SolverSpec, build_policy, is_deterministic, runs_for
from .suites import Suite

CONFIG_VERSION = 1


@dataclass(frozen=True)
class EvalOptions:
    """How to evaluate; only the fields that change results enter the journal's config."""

    max_steps: int | None = None  # None: TIRL's limits, 256 up to 40x40 and 386 beyond
    seeds: int = 1  # stochastic runs: seeds seed, seed+1, ..., seed+seeds-1
    seed: int = 0
    time_limit: float = 10.0  # planners: seconds per case
    greedy_too: bool = True  # a stochastic policy is also evaluated with argmax actions
    workers: int = 1  # processes; 1 = this process
    chunk: int | None = None  # policies: cases per batch (None: a whole setting per batch)
    ray_address: str | None = None  # None: no Ray; "": ray.init()'s discovery; else the cluster address
    progress: bool = True

    def __post_init__(self) -> None:
        if self.max_steps is not None and self.max_steps <= 0:
            raise InputError(f"--max-steps must be positive, got {self.max_steps}")
        if self.seeds <= 0:
            raise InputError(f"--seeds must be positive, got {self.seeds}")
        if self.workers <= 0:
            raise InputError(f"--workers must be positive, got {self.workers}")
        if self.chunk is not None and self.chunk <= 0:
            raise InputError(f"--chunk must be positive, got {self.chunk}")
        if not self.time_limit > 0:
            raise InputError(f"--time-limit must be positive, got {self.time_limit}")


def _say(msg: str) -> None:
    tqdm.write(f"tirl-phys eval: {msg}", file=sys.stderr)


def plan_runs(solver: SolverSpec, opts: EvalOptions) -> list[tuple[str, bool, list[int | None]]]:
    """[(run, deterministic, seeds)] for a solver; a run without randomness has the one seed None."""
    if solver.kind == "planner":
        return [("main", True, [None])]
    out = []
    for run in runs_for(solver, opts.greedy_too):
        det = is_deterministic(build_policy(solver, run))
        out.append((run, det, [None] if det else list(range(opts.seed, opts.seed + opts.seeds))))
    return out


def run_config(solver: SolverSpec, suite: Suite, suite_text: str, opts: EvalOptions, runs) -> dict:
    """What the results depend on (checked on --resume)."""
    cfg = {
        "version": CONFIG_VERSION,
        "tirl_phys": __version__,
        "solver": solver.label,
        "solver_spec": dataclasses.asdict(solver),
        "suite": suite_text,
        "settings": [[s.map_size, s.agents, list(s.cases)] for s in suite.settings],
        "max_steps": opts.max_steps if opts.max_steps is not None else "auto",
        "runs": [r for r, _, _ in runs],
        "seeds": [s for s in runs[0][2] if s is not None],
    }
    if solver.kind == "planner":
        cfg["time_limit"] = opts.time_limit
    else:
        pol = build_policy(solver, "main")
        cfg["selection"] = str(getattr(pol, "selection", "")) or None
        if solver.kind == "policy":  # a checkpoint replaced between an interruption and --resume is refused
            cfg["checkpoint_sha256"] = hashlib.sha256(Path(solver.name).read_bytes()).hexdigest()
    return cfg


def make_tasks(solver: SolverSpec, suite: Suite, opts: EvalOptions, runs, done: set) -> list[Task]:
    tasks = []
    for run, det, seeds in runs:
        for seed in seeds:
            for s in suite.settings:
                missing = [k for k in s.cases if (run, seed, s.map_size, s.agents, k) not in done]
                if not missing:
                    continue
                sub = s.subset(missing)
                limit = s.step_limit(opts.max_steps)
                size = 1 if solver.kind == "planner" else (opts.chunk or len(sub.cases))
                for i in range(0, len(sub.cases), size):
                    part = sub.subset(sub.cases[i : i + size])
                    tasks.append(Task(solver, run, seed, part, limit, det, opts.time_limit))
    return tasks


def evaluate(
    solver: SolverSpec,
    suite: Suite,
    out: str | os.PathLike,
    opts: EvalOptions = EvalOptions(),
    suite_text: str | None = None,
    resume: bool = False,
) -> dict:
    """Evaluate ``solver`` on ``suite``, writing DIR/cases.jsonl, report.json, report.md and the plots."""
    out = Path(out)
    suite_text = suite_text or suite.name
    runs = plan_runs(solver, opts)
    if opts.seeds > 1 and all(det for _, det, _ in runs):
        _say(f"{solver.label} is deterministic: --seeds {opts.seeds} has no effect")
    cfg = run_config(solver, suite, suite_text, opts, runs)
    journal = Journal(out, cfg, resume)
    try:
        tasks = make_tasks(solver, suite, opts, runs, set(journal.records))
        per_case = sum(len(seeds) for _, _, seeds in runs)  # episodes of one case: its runs x their seeds
        if resume and journal.records:
            _say(f"resuming: {len(journal.records)} of {per_case * suite.num_cases} episodes already done")
        # the bar counts cases (a case is done when all its episodes are), not episodes: 20 cases show 20
        bar = tqdm(
            total=suite.num_cases,
            initial=len(journal.records) / per_case,
            unit="case",
            disable=not opts.progress,
            dynamic_ncols=True,
            smoothing=0.05,
            desc=solver.label[:40] + (f" ({per_case} episodes a case)" if per_case > 1 else ""),
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total} [{elapsed}<{remaining}, {rate_fmt}]",
        )

        def on_done(task: Task, spent: TaskTime) -> None:
            s = task.setting
            journal.add_timing(task.run, task.seed, s.map_size, s.agents, len(s.cases), spent.wall_s, spent.cpu_s)

        def on_progress(x: float) -> None:
            # x: episodes (or fractions of one); fractions add up with rounding: never past the end
            bar.update(min(x / per_case, bar.total - bar.n))

        h = Handler(journal.add, on_progress, on_done)
        try:
            if opts.ray_address is not None:
                run_ray(sorted(tasks, key=lambda t: -t.cost), h, opts.ray_address)
            elif opts.workers > 1 and (len(tasks) > 1 or solver.kind == "planner"):
                hard = 2.0 * opts.time_limit + 10.0
                run_pool(sorted(tasks, key=lambda t: -t.cost), h, opts.workers, hard_limit=hard)
            else:
                run_inline(tasks, h)
        finally:
            bar.close()
    finally:
        journal.close()
    report = build_report(cfg, journal.records.values(), journal.timings)
    write_report(report, out)
    write_plots([(solver.label, report)], out)
    return report
