"""``tirl-phys eval-physics``: evaluate a continuous solver (ORCA) on the AGVs over a benchmark suite slice.

One MuJoCo run per case, every run audited (contacts); DIR/report.json has the grid evaluation's
fields (success, steps, per setting) plus the physics, so ``tirl-phys eval-compare`` can put ORCA
beside TIRL.  Writes DIR/cases.jsonl (journal, ``--resume``), DIR/runs/*.json (one summary per case),
DIR/report.json, DIR/report.md, DIR/success.png, DIR/steps.png.
"""

from __future__ import annotations

from ..errors import InputError
from ..evaluate import load_suite
from ..evaluate.physical import CONTINUOUS_SOLVERS, PhysicalOptions, evaluate_physical
from ..evaluate.report import fmt
from ..evaluate.suites import parse_ints, suite_spec_text
from ..experts.solver import EXECUTOR_ALIASES
from .eval import max_steps_option

NAME = "eval-physics"
HELP = "evaluate ORCA (--solver orca) on MuJoCo AGVs over a suite slice: success, steps, deadlocks, contacts"


def add_arguments(p) -> None:
    p.add_argument(
        "--solver", required=True, help=f"{' | '.join(EXECUTOR_ALIASES)} (the continuous solvers that run on the AGVs)"
    )
    p.add_argument(
        "--suite",
        nargs="+",
        default=["dhc"],
        metavar="SUITE",
        help="dhc | movingai DIR | random:SIZE:AGENTS:DENSITY:SEED (default dhc)",
    )
    p.add_argument("--sizes", default=None, help="map sides to keep, e.g. 40 (default: all of the suite)")
    p.add_argument("--agents", default=None, help="team sizes to keep, e.g. 4,8,16,32,64 (default: all)")
    p.add_argument("--cases", type=int, default=None, help="the first N cases of each setting (default: all)")
    p.add_argument(
        "--max-steps", default="auto", help="grid step limit the time limit is derived from: auto (256 / 386) or K"
    )
    p.add_argument(
        "--deadlock-time", type=float, default=30.0, help="seconds without progress that end a run (default 30)"
    )
    p.add_argument("--cell-size", type=float, default=0.5, help="metres per cell (default 0.5, the AGV's)")
    p.add_argument("--workers", type=int, default=1, help="processes (cases spread over them)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output folder")


def run(args) -> int:
    if args.solver not in CONTINUOUS_SOLVERS:
        raise InputError(
            f"unknown physics solver {args.solver!r}: eval-physics runs {', '.join(CONTINUOUS_SOLVERS)} "
            "(grid solvers and policies: tirl-phys eval)"
        )
    opts = PhysicalOptions(
        max_steps=max_steps_option(args.max_steps),
        deadlock_time=args.deadlock_time,
        cell_size=args.cell_size,
        workers=args.workers,
        progress=not args.quiet,
    )
    suite = load_suite(args.suite, parse_ints(args.sizes, "--sizes"), parse_ints(args.agents, "--agents"), args.cases)
    report = evaluate_physical(
        args.solver, suite, args.out, opts, suite_text=suite_spec_text(args.suite), resume=args.resume
    )
    print(f"{report['solver']} on {report['suite']} (physics):")
    for r in report["results"]:
        print(
            f"  {r['map_size']} / {r['agents']:>3} agents: success {fmt(r, 'success_rate', 3)}, "
            f"steps {fmt(r, 'avg_steps_success', 1)} (solved), deadlocks {r['deadlocks']}, "
            f"contacts {r['contacts_robot_robot']} robot-robot / {r['contacts_robot_obstacle']} robot-obstacle, "
            f"{r['cpu_s']:.0f} CPU s"
        )
    print(f"report: {args.out}/report.md")
    return 0
