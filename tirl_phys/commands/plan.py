"""``tirl-phys plan SCENARIO``: plan a scenario with ODrM*, optimal CBS, PIBT, LaCAM or the portfolio."""

from __future__ import annotations

from ..benchmarks.specs import SCENARIO_HELP, resolve_scenario
from ..experts import solve_detailed
from ..experts.solver import solver_choices
from ..identity import stamp
from ..judge import validate

NAME = "plan"
HELP = (
    "plan a scenario with a planner (ODrM*, optimal CBS, PIBT, LaCAM, portfolio = ODrM* then LaCAM); "
    "exit 1 when it finds no plan"
)


def add_arguments(p) -> None:
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--solver", choices=solver_choices(), default="odrmstar")
    p.add_argument("--epsilon", type=float, default=10.0, help="ODrM* heuristic inflation, >= 1 (default 10)")
    p.add_argument("--time-limit", type=float, default=10.0, help="wall-clock seconds before giving up (default 10)")
    p.add_argument(
        "--refine",
        type=float,
        default=0.0,
        help="lacam / portfolio: seconds of LaCAM* refinement after the first solution (default 0)",
    )
    p.add_argument("--max-steps", type=int, default=None, help="pibt: step limit (default: the map's, 256 / 386)")
    p.add_argument("--agents", type=int, default=None, help="use the first N agents of the file (N >= 1; any format)")
    p.add_argument("--out", default=None, help="write the plan as JSON here (atomically)")


def run(args) -> int:
    sc = resolve_scenario(args.scenario, agents=args.agents)
    res = solve_detailed(
        sc,
        solver=args.solver,
        epsilon=args.epsilon,
        time_limit=args.time_limit,
        max_steps=args.max_steps,
        refine=args.refine,
    )
    what = f"{args.solver}" + (f" eps={args.epsilon:g}" if args.solver in ("odrmstar", "portfolio") else "")
    if res.plan is None:
        print(f"{sc.name}: no plan ({res.status}): {res.reason} [{what}, {res.elapsed:.3f} s]")
        return 1
    bad = validate(sc, res.plan)
    if bad:  # a planner bug, not the user's: say so loudly
        raise RuntimeError(f"{args.solver} produced an invalid plan: {bad[0]}")
    plan = res.plan
    by = f", by {plan.solver}" if plan.solver != args.solver else ""
    print(
        f"{sc.name}: solved, sum of costs {plan.sum_of_costs()}, makespan {plan.makespan()}, "
        f"time {res.elapsed:.3f} s [{what}{by}, {res.expanded} expanded]"
    )
    if args.out:
        stamp(plan, sc).save(args.out)  # records the scenario's identity: simulate --plan refuses a foreign plan
        print(f"plan written to {args.out}")
    return 0
