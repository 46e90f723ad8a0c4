"""``tirl-phys eval``: benchmark a policy, planner or baseline on a suite (success rate, average steps).

Writes DIR/cases.jsonl (per-case results, appended as they finish; ``--resume`` continues an
interrupted run), DIR/report.json, DIR/report.md (beside the paper's Table III for the DHC
suite) and DIR/success.png, DIR/steps.png.
"""

from __future__ import annotations

import argparse
import os

from ..baselines import BASELINES
from ..errors import InputError
from ..evaluate import EvalOptions, evaluate, load_suite, parse_solver
from ..evaluate.report import fmt
from ..evaluate.suites import parse_ints, suite_spec_text
from ..experts.solver import planner_syntax
from ._options import add_ray_option

NAME = "eval"
HELP = (
    "benchmark a solver (policy:PATH, odrmstar[:eps], cbs, pibt, lacam[:refine], portfolio[:eps], priority, greedy, "
    "random) on a suite: success rate, average steps"
)


def add_arguments(p) -> None:
    p.add_argument(
        "--solver",
        required=True,
        help=" | ".join(["policy:PATH", *planner_syntax(), *BASELINES]),
    )
    p.add_argument(
        "--suite",
        nargs="+",
        default=["dhc"],
        metavar="SUITE",
        help="dhc | movingai DIR | random:SIZE:AGENTS:DENSITY:SEED | maze:SIZE:AGENTS:SEED | "
        "warehouse:SIZE:AGENTS:SEED (held-out map families, 100 cases unless --cases; default dhc)",
    )
    p.add_argument("--sizes", default=None, help="map sides to keep, e.g. 40,80 (default: all of the suite)")
    p.add_argument("--agents", default=None, help="team sizes to keep, e.g. 4,8,16,32,64 (default: all)")
    p.add_argument("--cases", type=int, default=None, help="the first N cases of each setting (default: all)")
    p.add_argument("--max-steps", default="auto", help="step limit: auto (256 up to 40x40, 386 beyond) or K")
    p.add_argument("--workers", type=int, default=1, help="processes (settings / planner cases spread over them)")
    p.add_argument("--seeds", type=int, default=1, help="stochastic solvers: evaluate K seeds, report mean and std")
    p.add_argument("--seed", type=int, default=0, help="first seed (seeds are SEED .. SEED+K-1)")
    p.add_argument(
        "--selection",
        choices=("greedy", "softmax"),
        default=None,
        help="policy:PATH: override the checkpoint's action selection",
    )
    p.add_argument("--temperature", type=float, default=None, help="policy:PATH: override the softmax temperature")
    p.add_argument(
        "--shield",
        choices=("pibt",),
        default=None,
        help="policy:PATH: Causal PIBT collision shield over the policy's action preferences (CS-PIBT; off by "
        "default; needs local priority exchange between neighbouring robots, so not communication-free)",
    )
    p.add_argument(
        "--shield-order",
        choices=("policy", "heuristic", "first+heuristic"),
        default="policy",
        help="with --shield: how robots rank their actions: policy (the selected action, then by Q-value; "
        "CS-PIBT), heuristic (closer-to-goal moves, stay, the rest; Q-values break ties), first+heuristic",
    )
    p.add_argument(
        "--no-greedy-run",
        action="store_true",
        help="for a stochastic policy, skip the extra evaluation with argmax actions",
    )
    p.add_argument("--time-limit", type=float, default=10.0, help="planners: seconds per case (default 10)")
    p.add_argument("--chunk", type=int, default=None, help="policies: cases per batch (default: a whole setting)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    add_ray_option(p, "the cases")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output folder")


def max_steps_option(text: str) -> int | None:
    if text == "auto":
        return None
    try:
        k = int(text)
    except ValueError:
        raise InputError(f"--max-steps must be auto or a positive integer, got {text!r}") from None
    if k <= 0:
        raise InputError(f"--max-steps must be positive, got {k}")
    return k


def run(args: argparse.Namespace) -> int:
    solver = parse_solver(args.solver, args.selection, args.temperature, args.shield, args.shield_order)
    opts = EvalOptions(
        max_steps=max_steps_option(args.max_steps),
        seeds=args.seeds,
        seed=args.seed,
        time_limit=args.time_limit,
        greedy_too=not args.no_greedy_run,
        workers=args.workers,
        chunk=args.chunk,
        ray_address=args.ray,
        progress=not args.quiet,
    )
    suite = load_suite(args.suite, parse_ints(args.sizes, "--sizes"), parse_ints(args.agents, "--agents"), args.cases)
    _one_thread()
    report = evaluate(solver, suite, args.out, opts, suite_text=suite_spec_text(args.suite), resume=args.resume)
    print(f"{report['solver']} on {report['suite']}:")
    # a stochastic policy's argmax run beside the sampled one: argmax is what a deterministic (ONNX) consumer gets
    greedy = {(g["map_size"], g["agents"]): g for g in report.get("greedy_results", [])}
    for r in report["results"]:
        g = greedy.get((r["map_size"], r["agents"]))
        argmax = "" if g is None else f" (sampled), argmax {fmt(g, 'success_rate', 3)}"
        print(
            f"  {r['map_size']} / {r['agents']:>3} agents: success {fmt(r, 'success_rate', 3)}{argmax}, "
            f"steps {fmt(r, 'avg_steps_success', 1)} (solved) {fmt(r, 'avg_steps_all', 1)} (all), "
            f"{r['wall_s']:.1f} s"
        )
    print(f"report: {args.out}/report.md")
    return 0


def _one_thread() -> None:
    # BLAS threads of this process (workers=1 computes here); torch's own count is set where a policy runs
    os.environ.setdefault("OMP_NUM_THREADS", "1")
