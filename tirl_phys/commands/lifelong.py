"""``tirl-phys lifelong``: lifelong operation on the grid (and optionally on the AGVs): throughput, idle time,
congestion, and tasks per hour realised by the robots beside the grid's prediction.

Writes DIR/report.json (team_size, tasks_finished, errands_finished, steps, throughput, and with --physics
tasks_per_hour, grid_tasks_per_hour, verdict), DIR/report.md, DIR/throughput.png, DIR/heatmap.png; with
--physics also the physics run folder's files (audit.json, trace, plan.json; video.mp4 with --video,
recording.rrd with --rerun).  Exit 0 when every step was valid under the step rules (and, with --physics, the
audit is CLEAN), 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..errors import InputError
from ..lifelong import load_problem, make_solver, run_lifelong
from ..lifelong.report import write_report
from ..lifelong.run import GridSession
from ..lifelong.solvers import PolicySolver
from ..physics.fleet import resolve
from ..physics.margins import Thresholds
from ..policy_loader import load_policy
from ..shield import shielded

NAME = "lifelong"
HELP = (
    "lifelong operation: a LoRR problem or generator (pogema-lifelong:SIDE:AGENTS:SEED, "
    "warehouse-lifelong:SIZE:AGENTS:SEED) with PIBT, rolling-horizon LaCAM or a policy; throughput, optionally "
    "executed on AGVs (--physics)"
)
DEFAULT_STEPS = 256


def add_arguments(p) -> None:
    p.add_argument(
        "problem",
        metavar="PROBLEM",
        help="a LoRR problem JSON, pogema-lifelong:SIDE:AGENTS:SEED[:DENSITY] (SIDE N or LO-HI) or "
        "warehouse-lifelong:SIZE:AGENTS:SEED",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--solver",
        metavar="pibt|lacam[:W:H]|lns[:W:I]|lacam-lns[:W:I]",
        help="windowed PIBT, rolling-horizon LaCAM (window W steps, 0 = none; commit H steps), windowed LNS (window "
        "W, I LNS iterations per step; the best throughput), or windowed LNS also started from LaCAM's plan",
    )
    src.add_argument("--policy", metavar="CKPT", help="a learned policy checkpoint (new goal on arrival)")
    p.add_argument("--shield", choices=("pibt",), default=None, help="run the policy under the PIBT shield")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--steps", type=int, default=None, help=f"grid steps (default {DEFAULT_STEPS})")
    length.add_argument(
        "--sim-hours",
        type=float,
        default=None,
        help="without --physics: plan this many hours at the nominal step time; with --physics: extend the plan "
        "until this many hours have been simulated (the robots then finish what is committed)",
    )
    p.add_argument(
        "--commit-horizon",
        type=int,
        default=None,
        help="with --physics: extend the plan when the lowest robot is this many grid steps from its end (default 20)",
    )
    p.add_argument("--extend", type=int, default=None, help="with --physics: grid steps per extension (default 10)")
    p.add_argument("--physics", action="store_true", help="execute the plan on MuJoCo AGVs and audit the run")
    p.add_argument(
        "--sim-dt",
        type=float,
        default=None,
        metavar="S",
        help="with --physics: physics timestep in s (default 0.005; 0.01 runs about twice as fast, at a larger "
        "tracking error: the audit reports it)",
    )
    p.add_argument(
        "--sleep",
        action="store_true",
        help="with --physics: robots holding still in position park (zero drive commands) and sleep in MuJoCo, "
        "which skips them until they move again",
    )
    p.add_argument("--fleet", default="ideal", metavar="PRESET|FILE", help="fleet model (default ideal)")
    p.add_argument("--fleet-seed", type=int, default=0, help="seed of the fleet's per-robot draws (default 0)")
    p.add_argument("--executor", default="adg", help="physics executor (adg)")
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")
    p.add_argument("--video", action="store_true", help="with --physics: render DIR/video.mp4 with task markers")
    p.add_argument("--rerun", action="store_true", help="with --physics: write DIR/recording.rrd")
    p.add_argument("--seed", type=int, default=0, help="seed of the solver's tie-breaks and the policy (default 0)")
    p.add_argument("--cell-size", type=float, default=None, help="cell size in metres (default 0.5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def run(args) -> int:
    if (args.video or args.rerun) and not args.physics:
        raise InputError("--video and --rerun need --physics")
    if args.shield and not args.policy:
        raise InputError("--shield needs --policy CKPT")
    if args.physics and args.executor != "adg":
        raise InputError(f"--executor {args.executor}: lifelong physics runs use adg")
    problem = load_problem(args.problem)
    if args.cell_size is not None:
        if not 0 < args.cell_size <= 10:
            raise InputError(f"--cell-size must lie in (0, 10] m, got {args.cell_size}")
        problem = dataclasses.replace(problem, cell_size=float(args.cell_size))
    if args.sim_hours is not None:
        if args.sim_hours <= 0:
            raise InputError("--sim-hours must be positive")
        from ..lifelong.physical import steps_for_hours  # lazy: the physics (MuJoCo) only for --sim-hours / --physics

        steps = steps_for_hours(args.sim_hours, problem.cell_size)
    else:
        steps = DEFAULT_STEPS if args.steps is None else args.steps
    if steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    if args.policy:
        solver = PolicySolver(shielded(load_policy(args.policy), args.shield), seed=args.seed)
    else:
        solver = make_solver(args.solver, seed=args.seed)
    for f, v, w in problem.unmodelled:
        print(f"note: {problem.name}: {f} = {v} is not modelled: {w}")
    out = Path(args.out)
    physical = None
    if args.physics:
        from ..lifelong.physical import DEFAULT_COMMIT, DEFAULT_EXTEND, run_physical  # lazy: MuJoCo only for --physics

        fleet = resolve(args.fleet).sample(problem.team_size, args.fleet_seed)
        hours = args.sim_hours
        result, physical = run_physical(
            GridSession(problem, solver, record=True),
            out,
            steps=None if hours is not None else steps,
            sim_seconds=None if hours is None else 3600.0 * hours,
            commit=DEFAULT_COMMIT if args.commit_horizon is None else args.commit_horizon,
            extend=DEFAULT_EXTEND if args.extend is None else args.extend,
            fleet=fleet,
            fleet_name=args.fleet,
            executor=args.executor,
            video=args.video,
            rerun=args.rerun,
            thresholds=Thresholds.load(args.thresholds),
            sim_dt=args.sim_dt,
            sleep=args.sleep,
        )
    else:
        if args.commit_horizon is not None or args.extend is not None or args.sim_dt is not None:
            raise InputError("--commit-horizon, --extend and --sim-dt need --physics")
        if args.sleep:
            raise InputError("--sleep needs --physics")
        result = run_lifelong(problem, solver, steps, progress=True, desc=f"{problem.name}")
    rep = write_report(out, result, physical)
    line = (
        f"{rep['problem']}: {rep['solver']}, {rep['team_size']} robots, {rep['steps']} steps: "
        f"{rep['errands_finished']} errands, {rep['tasks_finished']} tasks, throughput {rep['throughput']:.3f}"
        f"/step, {rep['cpu_ms_per_step']:.2f} ms CPU per step, bounces {rep['bounces']}"
    )
    print(line)
    if physical:
        print(
            f"physics: {physical['verdict']}, {physical['tasks_per_hour']:.1f} tasks/h realised vs "
            f"{physical['grid_tasks_per_hour']:.1f} grid-predicted, {physical['sim_seconds']:.0f} s simulated "
            f"at {physical['realtime_factor']:.2f}x real time"
        )
    print(f"wrote {out}/report.json, report.md, throughput.png, heatmap.png")
    ok = rep["valid"] and (physical is None or physical["verdict"] == "CLEAN")
    return 0 if ok else 1
