"""``tirl-phys validate``: Monte-Carlo validation of a policy or a plan on an uncertain fleet (sim-to-real check).

    tirl-phys validate SCENARIO | --suite dhc [--sizes 40 --agents 16 --cases 20]
        (--policy CKPT | --solver odrmstar | --plan FILE) --fleet PRESET|FILE --executor adg[,lockstep]
        --runs N [--workers K] [--ray [ADDRESS]] [--resume] --out DIR

Every case runs N times, fleet seeds SEED .. SEED+N-1, once per executor (the same seeds: executors are
compared run by run), plus one ideal-fleet run per case and executor for the makespan inflation.
Writes DIR/report.json (config, summary per executor, every run: verdict, min clearance, max tracking
error, makespan in seconds, ideal makespan, unsettled steps, contacts, ...), DIR/report.md, the plots
clearance_cdf.png, makespan_inflation.png, verdicts_by_fault.png, and DIR/worst/ (the worst run re-run
with trace, audit.json, video.mp4 marking contacts and margin violations, recording.rrd).
Exit 0 when every run reached its goals with a CLEAN verdict, 1 otherwise, 2 on bad input (nothing written).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..experts.solver import solver_choices

NAME = "validate"
HELP = "Monte-Carlo validation on an uncertain fleet: N runs over fleet seeds per executor; report, plots, worst run"

#: --solver choices (from the solver registry): the planners whose plans are executed, and orca, which runs on
#: the robots themselves (no plan, no --executor: ORCA is its own executor)
SOLVERS = solver_choices(executors=True)

MAX_RUNS = 100_000  # --runs per case and executor (1e5 runs of ~1 s each is already a day on 2 cores)


def add_arguments(p) -> None:
    from ._options import add_ray_option

    p.add_argument("scenario", nargs="?", help="scenario file (.json, .scen, benchmark .npz#K); or --suite")
    p.add_argument("--suite", nargs="+", default=None, metavar="SUITE", help="dhc | movingai DIR | random:S:A:D:SEED")
    p.add_argument("--sizes", default=None, help="suite: map sides to keep, e.g. 40")
    p.add_argument("--agents", default=None, help="suite: team sizes to keep, e.g. 16")
    p.add_argument("--cases", type=int, default=None, help="suite: the first N cases of each setting")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", metavar="CKPT", help="policy checkpoint, executed closed loop")
    src.add_argument(
        "--solver", choices=SOLVERS, help="planner whose plan is executed, or orca (ORCA on the AGVs; its own executor)"
    )
    src.add_argument("--plan", metavar="FILE", help="a saved plan.json to execute (single scenario only)")
    p.add_argument("--fleet", default="realistic", help="fleet preset (ideal, realistic, harsh) or JSON file")
    from ..physics.executors import DEFAULT_EXECUTOR, help_text

    p.add_argument(
        "--executor",
        default=DEFAULT_EXECUTOR,
        help="an executor, or a comma list to compare them on the same seeds (the first is the primary one; "
        f"default {DEFAULT_EXECUTOR}): {help_text()}",
    )
    p.add_argument("--runs", type=int, required=True, help="Monte-Carlo runs (fleet seeds) per case")
    p.add_argument("--seed", type=int, default=0, help="first fleet seed (default 0)")
    p.add_argument("--policy-seed", type=int, default=0, help="seed of the policy's own sampling (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="policy runs: decision-step limit")
    p.add_argument("--time-limit", type=float, default=10.0, help="planner seconds per case (default 10)")
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    add_ray_option(p, "the runs")
    p.add_argument("--resume", action="store_true", help="continue an interrupted campaign in --out")
    p.add_argument("--no-video", action="store_true", help="keep the worst run without its video (no OpenGL)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def _plan(scenario, solver: str, time_limit: float):
    """The plan ``--solver`` names for one scenario (InputError when it finds none)."""
    from ..errors import InputError
    from ..experts import solve_detailed

    res = solve_detailed(scenario, solver, time_limit=time_limit)
    if res.plan is None:
        raise InputError(f"{solver} found no plan for {scenario.name} ({res.status}: {res.reason})")
    return res.plan


def build(args):
    """Parse and check everything (no file written): -> (jobs, config)."""
    from ..errors import InputError
    from ..experts.solver import EXECUTOR_ALIASES
    from ..physics.campaign import Case, Job
    from ..physics.executors import REGISTRY, parse_executors
    from ..physics.fleet import resolve
    from ..physics.margins import Thresholds
    from ..plan import Plan
    from ..scenario import Scenario

    executors = parse_executors(args.executor)
    if args.solver in EXECUTOR_ALIASES:  # --solver orca is --executor orca: it finds its own paths, no plan
        executors = [args.solver]
    if args.runs <= 0:
        raise InputError(f"--runs must be positive, got {args.runs}")
    if args.workers <= 0:
        raise InputError(f"--workers must be positive, got {args.workers}")
    if args.runs > MAX_RUNS:  # refused at once: a billion jobs would fill the memory for minutes before any run
        raise InputError(
            f"--runs {args.runs} is more than a campaign holds (at most {MAX_RUNS} per case: each run is a physics "
            "simulation and a record in report.json); split it into campaigns with --seed"
        )
    if args.max_steps is not None and args.max_steps < 0:
        raise InputError("--max-steps must be >= 0")
    fleet = resolve(args.fleet)
    thresholds = Thresholds.load(args.thresholds)
    if (args.scenario is None) == (args.suite is None):
        raise InputError("give a SCENARIO file or --suite, not both and not neither")
    if args.suite is not None:
        from ..evaluate.suites import load_suite, parse_ints

        suite = load_suite(
            args.suite, parse_ints(args.sizes, "--sizes"), parse_ints(args.agents, "--agents"), args.cases
        )
        scenarios = [
            Scenario(s.obstacles, s.starts, s.goals, 0.5, f"{s.name}" if s.name else f"{setting.key}_{c}")
            for setting in suite.settings
            for s, c in zip(setting.scenarios, setting.cases)
        ]
        if args.plan:
            raise InputError("--plan executes one saved plan: give its SCENARIO, not --suite")
    else:
        scenarios = [Scenario.load(args.scenario)]
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        scenarios = [
            Scenario(s.obstacles, s.starts, s.goals, s.cell_size, f"{s.name}#{k}") for k, s in enumerate(scenarios)
        ]
    for s in scenarios:
        fleet.sample(s.num_agents, args.seed)  # a fleet file for another team size fails here, before any run
    policy = None
    if args.policy:
        p = Path(args.policy)
        if not p.is_file():
            raise InputError(f"policy file {p} not found")
        from ..physics.campaign import cached_policy

        cached_policy(str(p))  # a bad checkpoint fails here
        policy = str(p)
        source = f"policy {p}"
        cases = [Case(s.name, s) for s in scenarios]
    elif args.plan:
        plan = Plan.load(args.plan)
        source = f"plan {args.plan}"
        cases = [Case(scenarios[0].name, scenarios[0], plan)]
    elif args.solver in EXECUTOR_ALIASES or not any(REGISTRY[e].follows_plan for e in executors):
        source = ", ".join(executors)
        cases = [Case(s.name, s) for s in scenarios]
    else:
        source = f"solver {args.solver}"
        cases = [Case(s.name, s, _plan(s, args.solver, args.time_limit)) for s in scenarios]
    jobs = []
    for case in cases:
        for ex in executors:
            common = dict(case=case, executor=ex, fleet=fleet, thresholds=thresholds, policy=policy,
                          policy_seed=args.policy_seed, max_steps=args.max_steps)  # fmt: skip
            jobs.append(Job(seed=0, ideal=True, **common))
            jobs += [Job(seed=args.seed + k, **common) for k in range(args.runs)]
    from ..physics.campaign import make_job_executor

    for case in cases:  # a scenario the AGVs cannot run (e.g. cells too small) fails now, before any file
        make_job_executor(executors[0], case.scenario, fleet.sample(case.scenario.num_agents, args.seed))
    config = {
        "source": source,
        "cases": [c.name for c in cases],
        "fleet": fleet.name,
        "fleet_spec": fleet.to_dict(),
        "executors": executors,
        "runs": args.runs,
        "seed": args.seed,
        "policy_seed": args.policy_seed,
        "max_steps": args.max_steps,
        "thresholds": thresholds.to_dict(),
    }
    return jobs, config


def run(args) -> int:
    from ..atomic import write_text_atomic
    from ..physics.campaign import keep_worst, plot, report_markdown, run_campaign, severity, summarise

    jobs, config = build(args)
    out = Path(args.out)
    progress = not args.no_progress
    if not args.no_video:
        from ..physics import gl

        gl.require()  # before an hour of runs, not after
    records = run_campaign(
        jobs, out, config, workers=args.workers, ray_address=args.ray, resume=args.resume, progress=progress
    )
    mc = [(j, r) for j, r in zip(jobs, records) if not r["ideal"]]
    worst_job, worst = min(mc, key=lambda jr: severity(jr[1]))
    files = keep_worst(worst_job, out / "worst", progress=False, video=not args.no_video)
    summary = summarise(records)
    thresholds = jobs[0].thresholds
    plots = plot(records, out, thresholds)
    report = {
        "version": 1,
        "config": config,
        "summary": summary,
        "worst": {**worst, "files": files},
        "plots": [p.name for p in plots],
        "runs": [r for r in records if not r["ideal"]],
        "ideal_runs": [r for r in records if r["ideal"]],
    }
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")
    write_text_atomic(out / "report.md", report_markdown(config, summary, worst))
    for ex, s in summary.items():
        v = s["verdicts"]
        infl = s["makespan_inflation"]["mean"]
        clr = s["min_clearance"]["min"]
        clr_text = "n/a" if clr is None else f"{clr * 1000:.1f} mm"
        infl_text = "n/a" if infl is None else f"{infl:.3f}"
        print(
            f"{ex}: {s['runs']} runs, goals reached {s['goals_reached']}/{s['runs']}, CLEAN {v['CLEAN']} / "
            f"MARGIN {v['MARGIN']} / COLLISION {v['COLLISION']}, contacts {s['contacts']}, "
            f"min clearance {clr_text}, makespan inflation {infl_text}"
        )
    print(f"wrote {out}/ (report.json, report.md, {', '.join(p.name for p in plots)}, worst/)")
    ok = all(r["success"] and r["verdict"] == "CLEAN" for _, r in mc)
    return 0 if ok else 1
