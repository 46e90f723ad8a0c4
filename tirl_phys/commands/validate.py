"""``tirl-phys validate``: Monte-Carlo validation of a policy or a plan on an uncertain fleet (sim-to-real check).

    tirl-phys validate SCENARIO | SPEC#K | --suite dhc [--sizes 40 --agents 16 --cases 20]
        (--policy CKPT | --solver odrmstar | --plan FILE) [--fleet PRESET|FILE] [--executor adg[,lockstep,orca]]
        --runs N [--workers K] [--ray [ADDRESS]] [--resume] [--deadlock-time S] --out DIR

Every case runs N times, fleet seeds SEED .. SEED+N-1, once per executor (the same seeds: executors are
compared run by run), plus one ideal-fleet run per case and executor for the makespan inflation.  The
fleet defaults to ``realistic`` (N runs of ideal robots would be N identical runs; ``simulate`` and
``reproduce``, single runs, default to ``ideal``).  The first executor named is the primary one: the exit
status and ``worst/`` are its; the others are compared in the tables and plots.
Writes DIR/report.json (config, summary per executor, every run: verdict, min clearance, max tracking
error, makespan in seconds, ideal makespan, unsettled steps, contacts, ...), DIR/report.md (lengths in mm),
the plots clearance_cdf.png, makespan_inflation.png, verdicts_by_fault.png, and DIR/worst/ (the primary
executor's worst run re-run with trace, audit.json, video.mp4 marking contacts and margin violations,
recording.rrd).  Exit 0 when every run of the primary executor reached its goals with a CLEAN verdict, 1
otherwise, 2 on bad input (nothing written).
"""

from __future__ import annotations

from pathlib import Path

from ..benchmarks.specs import SCENARIO_HELP, resolve_scenario
from ..errors import InputError
from ..evaluate.suites import load_suite, parse_ints
from ..experts.solver import EXECUTOR_ALIASES, solver_choices
from ..physics import gl
from ..physics.campaign import assemble, report_campaign, run_campaign, summary_lines
from ..physics.executors import DEFAULT_EXECUTOR, help_text, parse_executors
from ..physics.fleet import resolve
from ..physics.margins import Thresholds
from ..plan import Plan
from ..scenario import Scenario
from ._options import add_ray_option
from ._safety import add_safety_options, obstacle_spec

NAME = "validate"
HELP = "Monte-Carlo validation on an uncertain fleet: N runs over fleet seeds per executor; report, plots, worst run"

#: --solver choices (from the solver registry): the planners whose plans are executed, and orca, which runs on
#: the robots themselves (no plan, no --executor: ORCA is its own executor)
SOLVERS = solver_choices(executors=True)


class SolverChoices(tuple):
    """The planners (listed and shown as the choices) that also admit the lifelong solvers ``lacam:W:H``, ``lns[:W:I]``
    and ``lacam-lns[:W:I]`` for a lifelong PROBLEM (checked by the lifelong solver parser; a one-shot scenario
    refuses them in :func:`build`)."""

    def __contains__(self, value) -> bool:
        if tuple.__contains__(self, value) or not isinstance(value, str):
            return tuple.__contains__(self, value)
        from ..lifelong.solvers import SOLVERS as LIFELONG_SOLVERS  # lazy: the lifelong stack only when asked

        return value.split(":")[0] in LIFELONG_SOLVERS


MAX_RUNS = 100_000  # --runs per case and executor (1e5 runs of ~1 s each is already a day on 2 cores)


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", help=f"{SCENARIO_HELP}; or --suite")
    p.add_argument("--suite", nargs="+", default=None, metavar="SUITE", help="dhc | movingai DIR | random:S:A:D:SEED")
    p.add_argument("--sizes", default=None, help="suite: map sides to keep, e.g. 40")
    p.add_argument("--agents", default=None, help="suite: team sizes to keep, e.g. 16")
    p.add_argument("--cases", type=int, default=None, help="suite: the first N cases of each setting")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", metavar="CKPT", help="policy checkpoint, executed closed loop")
    src.add_argument(
        "--solver",
        choices=SolverChoices(SOLVERS),
        help="planner whose plan is executed, or orca (ORCA on the AGVs; its own executor); for a lifelong PROBLEM "
        "pibt, lacam[:W:H] (rolling-horizon LaCAM), lns[:W:I] (windowed LNS) or lacam-lns[:W:I]",
    )
    src.add_argument("--plan", metavar="FILE", help="a saved plan.json to execute (single scenario only)")
    p.add_argument(
        "--fleet",
        default="realistic",
        metavar="PRESET|FILE",
        help="fleet model: ideal, realistic, harsh or a JSON file (default realistic: a Monte-Carlo campaign over "
        "ideal robots would repeat one run; simulate and reproduce default to ideal)",
    )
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
    p.add_argument(
        "--deadlock-time",
        type=float,
        default=None,
        metavar="S",
        help="adg, orca: end a run as a deadlock after S seconds in which no robot moved along its plan (a paused "
        "or safety-stopped robot is delayed, not deadlocked; default 30)",
    )
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    add_ray_option(p, "the runs")
    p.add_argument("--resume", action="store_true", help="continue an interrupted campaign in --out")
    p.add_argument("--no-video", action="store_true", help="keep the worst run without its video (no OpenGL)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_safety_options(p)
    life = p.add_argument_group("lifelong PROBLEM (a LoRR JSON, pogema-lifelong:... or warehouse-lifelong:...)")
    life.add_argument("--steps", type=int, default=None, help="grid steps per run (default 256)")
    life.add_argument("--sim-hours", type=float, default=None, help="instead of --steps: simulated hours per run")
    life.add_argument("--commit-horizon", type=int, default=None, help="extend the plan this many steps before its end")
    life.add_argument("--extend", type=int, default=None, help="grid steps per extension (default 10)")
    life.add_argument("--shield", choices=("pibt",), default=None, help="run the policy under the PIBT shield")
    life.add_argument("--sleep", action="store_const", const=True, default=None,
                      help="robots holding still in position park and sleep in MuJoCo (faster runs)")  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


LIFELONG_ONLY = ("steps", "sim_hours", "commit_horizon", "extend", "shield", "sleep")


def build_lifelong(args):
    """A lifelong PROBLEM: -> the campaign (Monte-Carlo over fleet seeds of physical lifelong runs)."""
    from ..lifelong.campaign import LifelongCampaign  # lazy: the lifelong stack only for a lifelong PROBLEM
    from ..lifelong.physical import DEFAULT_COMMIT, DEFAULT_EXTEND  # lazy: as above

    if args.plan or args.suite:
        raise InputError("a lifelong PROBLEM is planned as the robots drive: no --plan, no --suite")
    if parse_executors(args.executor) != ["adg"]:
        raise InputError(f"--executor {args.executor}: lifelong runs use adg")
    if args.resume or args.ray is not None:
        raise InputError("--resume and --ray are not available for a lifelong PROBLEM (use --workers)")
    if args.steps is not None and args.sim_hours is not None:
        raise InputError("give --steps or --sim-hours, not both")
    if args.sim_hours is not None and args.sim_hours <= 0:
        raise InputError("--sim-hours must be positive")
    if args.shield and not args.policy:
        raise InputError("--shield needs --policy CKPT")
    if args.policy and not Path(args.policy).is_file():
        raise InputError(f"policy file {args.policy} not found")
    steps = (256 if args.steps is None else args.steps) if args.sim_hours is None else None
    if steps is not None and steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    return LifelongCampaign(
        problem=args.scenario,
        solver=args.solver,
        policy=str(Path(args.policy)) if args.policy else None,
        shield=args.shield,
        steps=steps,
        sim_seconds=None if args.sim_hours is None else 3600.0 * args.sim_hours,
        commit=DEFAULT_COMMIT if args.commit_horizon is None else args.commit_horizon,
        extend=DEFAULT_EXTEND if args.extend is None else args.extend,
        fleet=args.fleet,
        runs=args.runs,
        seed=args.seed,
        solver_seed=args.policy_seed,
        thresholds=args.thresholds,
        sleep=bool(args.sleep),
    )


def build(args):
    """Parse and check everything (no file written): -> (jobs, config)."""
    executors = parse_executors(args.executor)
    solver = args.solver
    if solver is not None and solver not in SOLVERS:
        raise InputError(f"--solver {solver}: unknown planner (known: {', '.join(SOLVERS)})")
    for name in LIFELONG_ONLY:
        if getattr(args, name, None) is not None:
            raise InputError(f"--{name.replace('_', '-')} is for a lifelong PROBLEM")
    if solver in EXECUTOR_ALIASES:  # --solver orca is --executor orca: it finds its own paths, no plan
        executors, solver = [solver], None
    if args.workers <= 0:
        raise InputError(f"--workers must be positive, got {args.workers}")
    if args.runs > MAX_RUNS:  # refused at once: a billion jobs would fill the memory for minutes before any run
        raise InputError(
            f"--runs {args.runs} is more than a campaign holds (at most {MAX_RUNS} per case: each run is a physics "
            "simulation and a record in report.json); split it into campaigns with --seed"
        )
    if args.max_steps is not None and args.max_steps < 0:
        raise InputError("--max-steps must be >= 0")
    if (args.scenario is None) == (args.suite is None):
        raise InputError("give a SCENARIO file or --suite, not both and not neither")
    if args.suite is not None:
        if args.plan:
            raise InputError("--plan executes one saved plan: give its SCENARIO, not --suite")
        suite = load_suite(
            args.suite, parse_ints(args.sizes, "--sizes"), parse_ints(args.agents, "--agents"), args.cases
        )
        scenarios = [
            Scenario(s.obstacles, s.starts, s.goals, 0.5, f"{s.name}" if s.name else f"{setting.key}_{c}")
            for setting in suite.settings
            for s, c in zip(setting.scenarios, setting.cases)
        ]
    else:
        scenarios = [resolve_scenario(args.scenario)]
    if args.policy and not Path(args.policy).is_file():
        raise InputError(f"policy file {args.policy} not found")
    return assemble(
        scenarios,
        executors=executors,
        fleet=resolve(args.fleet),
        runs=args.runs,
        thresholds=Thresholds.load(args.thresholds),
        seed=args.seed,
        policy=str(Path(args.policy)) if args.policy else None,
        plan=Plan.load(args.plan) if args.plan else None,
        plan_source=str(args.plan or ""),
        solver=solver,
        time_limit=args.time_limit,
        policy_seed=args.policy_seed,
        max_steps=args.max_steps,
        deadlock_time=args.deadlock_time,
        safety=args.safety,
        obstacles=obstacle_spec(args),
    )


def run_lifelong(args) -> int:
    from ..lifelong.campaign import run_lifelong_campaign, summary_lines  # lazy: as in build_lifelong

    campaign = build_lifelong(args)
    out = Path(args.out)
    report = run_lifelong_campaign(campaign, out, workers=args.workers, progress=not args.no_progress)
    for line in summary_lines(report):
        print(line)
    print(f"wrote {out}/ (report.json, report.md, tasks_per_hour.png, runs/)")
    return 0 if report["ok"] else 1


def run(args) -> int:
    from ..lifelong.campaign import is_lifelong_problem  # lazy: the lifelong stack only when needed

    if is_lifelong_problem(args.scenario):
        return run_lifelong(args)
    jobs, config = build(args)
    out = Path(args.out)
    progress = not args.no_progress
    if not args.no_video:
        gl.require()  # before an hour of runs, not after
    records = run_campaign(
        jobs, out, config, workers=args.workers, ray_address=args.ray, resume=args.resume, progress=progress
    )
    report = report_campaign(jobs, records, config, out, video=not args.no_video)
    for line in summary_lines(report):
        print(line)
    print(f"wrote {out}/ (report.json, report.md, {', '.join(report['plots'])}, worst/)")
    return 0 if report["ok"] else 1
