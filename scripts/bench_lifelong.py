"""Lifelong throughput and CPU per step (issue 22's grid targets), as a table (and --json).

Rows:
- ``lorr``: a LoRR example problem (default the 400-robot random-example_400) with windowed PIBT for --lorr-steps
  grid steps (target: 1,000 steps in <= 60 s CPU);
- ``pogema``: POGEMA-recipe instances pogema-lifelong:17-21:64:SEED (SEED in --seeds; random maps 17-21 cells a
  side, density drawn in [0, 0.3]), 256 steps, for each of --solvers (pibt, lacam[:W:H], lns[:W:I],
  lacam-lns[:W:I], policy:CKPT[+pibt]): mean goals per step (targets: a rolling-horizon planner >= 3.82, RHCR's;
  the shipped policy >= 2.42), bounces (0 = every step valid under the step rules), CPU ms per step.

  python scripts/bench_lifelong.py --seeds 8-15 --solvers pibt,lacam:0:1,lns,policy:policies/tirl.pt+pibt --json o.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from tirl_phys.lifelong import PolicySolver, load_problem, make_solver, run_lifelong
from tirl_phys.policy_loader import load_policy
from tirl_phys.shield import shielded

REPO = Path(__file__).resolve().parents[1]
LORR_400 = REPO / "assets" / "lorr" / "2026" / "random.domain" / "random-example_400.json"


def solver_of(spec: str, seed: int):
    if spec.startswith("policy:"):
        path, _, shield = spec[len("policy:") :].partition("+")
        return PolicySolver(shielded(load_policy(path), shield or None), seed=seed)
    return make_solver(spec, seed=seed)


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lorr", default=str(LORR_400), help="LoRR problem for the lorr row (default random-example_400)")
    ap.add_argument("--lorr-steps", type=int, default=1000)
    ap.add_argument("--seeds", default="0-19", help="POGEMA-recipe seeds: LO-HI or a,b,c (default 0-19)")
    ap.add_argument("--agents", type=int, default=64)
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument(
        "--solvers",
        default="pibt,lacam:0:1,lns",
        help="comma-separated: pibt, lacam[:W:H], lns[:W:I], lacam-lns[:W:I], policy:CKPT[+pibt]",
    )
    ap.add_argument("--json", default=None, help="also write the rows as JSON here ('-' for stdout)")
    args = ap.parse_args(argv)

    rows = []
    if args.lorr_steps > 0:
        c0 = time.process_time()
        r = run_lifelong(load_problem(args.lorr), make_solver("pibt"), args.lorr_steps)
        rows.append(
            {
                "row": "lorr",
                "problem": r.problem.name,
                "solver": "pibt",
                "robots": r.problem.team_size,
                "steps": r.steps,
                "throughput": r.throughput,
                "bounces": r.bounces,
                "cpu_ms_per_step": 1000 * float(r.cpu_per_step.mean()),
                "cpu_s_total": time.process_time() - c0,
            }
        )
    seeds = seeds_of(args.seeds)
    for spec in [s for s in args.solvers.split(",") if s]:
        tp, bounces, cpu = [], 0, []
        for seed in seeds:
            r = run_lifelong(
                load_problem(f"pogema-lifelong:17-21:{args.agents}:{seed}"), solver_of(spec, seed), args.steps
            )
            tp.append(r.throughput)
            bounces += r.bounces
            cpu.append(float(r.cpu_per_step.mean()))
        rows.append(
            {
                "row": "pogema",
                "problem": f"pogema-lifelong:17-21:{args.agents}:{args.seeds}",
                "solver": spec,
                "robots": args.agents,
                "steps": args.steps,
                "cases": len(seeds),
                "throughput": float(np.mean(tp)),
                "throughput_min": float(np.min(tp)),
                "throughput_max": float(np.max(tp)),
                "bounces": bounces,
                "cpu_ms_per_step": 1000 * float(np.mean(cpu)),
            }
        )
    print(f"{'row':7} {'solver':28} {'robots':>6} {'steps':>5} {'goals/step':>10} {'bounces':>7} {'CPU ms/step':>11}")
    for r in rows:
        print(
            f"{r['row']:7} {r['solver']:28} {r['robots']:6d} {r['steps']:5d} {r['throughput']:10.3f} "
            f"{r['bounces']:7d} {r['cpu_ms_per_step']:11.2f}"
        )
    if args.json:
        text = json.dumps(rows, indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
