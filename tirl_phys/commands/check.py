"""``tirl-phys check FILE``: validate a scenario file and print a one-line summary."""

from __future__ import annotations

from ..benchmarks.specs import SCENARIO_HELP, resolve_scenario

NAME = "check"
HELP = (
    "validate a scenario file (.json, .scen, benchmark .npz#K) or a generated case (random:..., maze:..., "
    "warehouse:...#K) and print a one-line summary"
)


def add_arguments(p) -> None:
    p.add_argument("file", help=SCENARIO_HELP)
    p.add_argument("--agents", type=int, default=None, help="use the first N agents of the file (N >= 1; any format)")


def run(args) -> int:
    sc = resolve_scenario(args.file, agents=args.agents)
    print(f"ok {sc.summary()}")
    return 0
