"""``tirl-phys plan SCENARIO``: plan a scenario with ODrM* or optimal CBS and report the result."""

from __future__ import annotations

from ..scenario import Scenario

NAME = "plan"
HELP = "plan a scenario with an expert planner (ODrM* or optimal CBS); exit 1 when it finds no plan"


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario file (.json, .scen, benchmark .npz#K)")
    p.add_argument("--solver", choices=("odrmstar", "cbs"), default="odrmstar")
    p.add_argument("--epsilon", type=float, default=10.0, help="ODrM* heuristic inflation, >= 1 (default 10)")
    p.add_argument("--time-limit", type=float, default=10.0, help="wall-clock seconds before giving up (default 10)")
    p.add_argument("--agents", type=int, default=None, help="for .scen: use the first N agents")
    p.add_argument("--out", default=None, help="write the plan as JSON here (atomically)")


def run(args) -> int:
    from ..experts import solve_detailed, validate

    sc = Scenario.load(args.scenario, agents=args.agents)
    res = solve_detailed(sc, solver=args.solver, epsilon=args.epsilon, time_limit=args.time_limit)
    what = f"{args.solver}" + (f" eps={args.epsilon:g}" if args.solver == "odrmstar" else "")
    if res.plan is None:
        print(f"{sc.name}: no plan ({res.status}): {res.reason} [{what}, {res.elapsed:.3f} s]")
        return 1
    bad = validate(sc, res.plan)
    if bad:  # a planner bug, not the user's: say so loudly
        raise RuntimeError(f"{args.solver} produced an invalid plan: {bad[0]}")
    plan = res.plan
    print(
        f"{sc.name}: solved, sum of costs {plan.sum_of_costs()}, makespan {plan.makespan()}, "
        f"time {res.elapsed:.3f} s [{what}, {res.expanded} expanded]"
    )
    if args.out:
        plan.save(args.out)
        print(f"plan written to {args.out}")
    return 0
