"""``tirl-phys simulate``: run a policy or a planner's plan on simulated AGVs (MuJoCo) and audit the run.

Runs :func:`tirl_phys.physics.run.run_physics`, which writes DIR/{trace.npz, trace.json, model.xml, plan.json,
reference.json, audit.json} (+ video.mp4 with --video, recording.rrd with --rerun: the same names as
``reproduce``; before 0.2 these were run.mp4 / run.rrd), prints the audit verdict (COLLISION / MARGIN / CLEAN,
every threshold beside its measured value) and exits 0 only when every robot reached its goal AND the verdict
is CLEAN (1 otherwise, 2 on bad input).
"""

from __future__ import annotations

import sys

from ..benchmarks.specs import SCENARIO_HELP, resolve_scenario
from ..errors import InputError
from ..experts import solve_detailed
from ..experts.solver import EXECUTOR_ALIASES, PLANNERS, solver_choices
from ..physics.executors import REGISTRY, ExecutorConfig, OrcaConfig
from ..physics.run import RECORDING, VIDEO, run_physics
from ..plan import Plan
from ..scenario import Scenario
from ._options import (
    add_fleet_options,
    add_shield_options,
    add_video_options,
    fleet_options,
    policy_from_args,
    video_options,
)
from ._safety import add_safety_options, obstacle_spec, safety_mode

NAME = "simulate"
HELP = (
    "execute a policy (--policy CKPT, --solver greedy|random), a planner's plan (--solver odrmstar|cbs|pibt|lacam|"
    "portfolio|priority, --plan FILE) or ORCA (--solver orca) on MuJoCo AGVs and audit the run"
)

# every planner of the registry, the baselines, and orca (no grid plan: the robots avoid each other in continuous
# space, so it names an executor)
SOLVERS = solver_choices(baselines=True, executors=True)


def add_arguments(p) -> None:
    p.add_argument("scenario", help=SCENARIO_HELP)
    src = p.add_mutually_exclusive_group()  # none with --executor orca (it finds its own paths)
    src.add_argument("--policy", metavar="CKPT", help="policy checkpoint (tirl_phys.policy.load)")
    src.add_argument(
        "--solver",
        choices=SOLVERS,
        help=f"planner whose plan is executed ({', '.join(PLANNERS)}), a hand-written baseline policy (greedy, random) "
        "or orca (the same as --executor orca: ORCA on the AGVs, BFS paths as waypoints, no grid steps)",
    )
    src.add_argument("--plan", metavar="FILE", help="a saved plan (plan.json) to execute")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; files replaced atomically)")
    p.add_argument("--video", action="store_true", help="also render DIR/video.mp4")
    add_video_options(p)
    p.add_argument("--rerun", action="store_true", help="also write the rerun recording DIR/recording.rrd")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's rng (default 0)")
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="policy runs: decision-step limit (default: 256 up to 40x40, else 386); orca: the time limit is "
        "this many nominal cell moves",
    )
    p.add_argument("--cell-size", type=float, default=None, help="override the scenario's cell size (m)")
    p.add_argument("--time-limit", type=float, default=10.0, help="planner time limit in seconds (default 10)")
    p.add_argument("--sim-dt", type=float, default=None, help="physics timestep (s, default 0.005)")
    p.add_argument(
        "--control-dt",
        type=float,
        default=None,
        help="controller period (s, a whole multiple of --sim-dt; default 0.01, or 2 x --sim-dt)",
    )
    p.add_argument(
        "--deadlock-time",
        type=float,
        default=None,
        metavar="S",
        help="adg, orca: end the run as a deadlock after S seconds in which no robot moved along its plan "
        "(waiting robots only; a paused or safety-stopped robot is delayed, not deadlocked; default 30)",
    )
    add_shield_options(p)
    add_fleet_options(p)
    add_safety_options(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    size, speed = video_options(args)
    sc = resolve_scenario(args.scenario)
    if args.cell_size is not None:
        sc = Scenario(sc.obstacles, sc.starts, sc.goals, args.cell_size, sc.name)
    if args.max_steps is not None and args.max_steps < 0:
        raise InputError("--max-steps must be >= 0")
    overrides = {k: v for k, v in (("sim_dt", args.sim_dt), ("control_dt", args.control_dt)) if v is not None}
    if "sim_dt" in overrides and "control_dt" not in overrides:
        overrides["control_dt"] = 2 * overrides["sim_dt"]
    config = ExecutorConfig(**overrides)
    if args.solver in EXECUTOR_ALIASES:  # --solver orca is --executor orca (it finds its own paths)
        args.executor, args.solver = args.solver, None
    executor, fleet, thresholds = fleet_options(args, sc.num_agents)
    follows = REGISTRY[executor].follows_plan
    given = args.policy or args.solver or args.plan
    if follows and not given:  # argparse's own usage error (the group is optional only for --executor orca)
        print(
            f"tirl-phys simulate: error: one of the arguments --policy --solver --plan is required "
            f"(--executor {executor} executes a policy or a plan)",
            file=sys.stderr,
        )
        raise SystemExit(2)
    if not follows and given:
        raise InputError(f"--executor {executor} finds its own paths: drop --policy / --solver / --plan")
    settings = OrcaConfig(max_steps=args.max_steps) if executor == "orca" else None
    if args.deadlock_time is not None and not REGISTRY[executor].deadlock_field:
        with_detector = ", ".join(e.name for e in REGISTRY.values() if e.deadlock_field)
        raise InputError(
            f"--deadlock-time applies to --executor {with_detector} (--executor {executor} ends at its step limit)"
        )
    policy = policy_from_args(args)
    plan = None
    if policy is not None:
        source = args.policy or args.solver
    elif args.plan:
        plan, source = Plan.load(args.plan), args.plan
    elif args.solver:
        res = solve_detailed(sc, args.solver, time_limit=args.time_limit)
        if res.plan is None:
            print(f"tirl-phys simulate: {args.solver} found no plan ({res.status}: {res.reason})", file=sys.stderr)
            return 1
        plan, source = res.plan, args.solver
    else:
        source = executor
    run = run_physics(
        sc,
        args.out,
        policy=policy,
        plan=plan,
        seed=args.seed,
        max_steps=args.max_steps,
        config=config,
        video=args.video,
        rerun=args.rerun,
        size=size,
        speed=speed,
        source=str(source),
        info={"scenario_file": str(args.scenario)},
        progress=not args.no_progress,
        executor=executor,
        fleet=fleet,
        thresholds=thresholds,
        settings=settings,
        deadlock_time=args.deadlock_time,
        safety=safety_mode(args, executor),
        obstacles=obstacle_spec(args),
    )
    print(run.audit.verdict())
    sim, wall = run.trace.duration, run.timings["physics_s"]
    print(
        f"executor {executor}, fleet {args.fleet}{' (the default)' if args.fleet == 'ideal' else ''}: "
        f"{sim:.1f} s simulated in {wall:.1f} s wall, real-time factor {sim / max(wall, 1e-9):.1f}x"
    )
    o = run.trace.info.get("orca")
    if o is not None:
        print(
            f"ORCA: {o['end']} after {o['time_s']:.1f} s simulated ({o['step_equivalents']:.1f} nominal cell moves "
            f"of {o['cell_time_s']:.2f} s; limit {o['time_limit_s']:.0f} s), {o['on_goal']}/{run.trace.num_robots} "
            "robots on their goals" + (f"; {o['outcome']}" if o["outcome"] else "")
        )
    extras = (f" + {VIDEO}" if args.video else "") + (f" + {RECORDING}" if args.rerun else "")
    print(f"wrote {run.out}/ (audit.json, plan.json, trace){extras}")
    return 0 if run.ok else 1
