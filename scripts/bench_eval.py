"""Evaluation speed: wall time per DHC setting for a policy checkpoint and the greedy baseline.

    python scripts/bench_eval.py [--json] [--checkpoint PATH] [--cases 200] [--workers 2]
                                 [--sizes 40,80] [--agents 4,8,16,32,64] [--solvers policy,greedy]

Runs ``tirl_phys.evaluate.evaluate`` exactly as ``tirl-phys eval`` does (all cases of a setting
batched, one network call per step, ``--workers`` processes with one thread each), into a
temporary folder.  Without ``--checkpoint`` the policy is a randomly initialised TIRL network
(default config) with softmax selection (T = 1): the worst case for speed, as almost every
episode runs to the step limit and nothing stops early.  Per setting and run: worker seconds
(elapsed) and CPU seconds, agent-steps simulated (to the limit for failures; up to the stop for a
repeated state) and per CPU second, success rate; then the elapsed time of each solver's whole
evaluation (main + greedy run).  On a shared machine the CPU figures are the ones to compare.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tirl_phys.evaluate import EvalOptions, evaluate, load_suite, parse_solver  # noqa: E402
from tirl_phys.evaluate.suites import parse_ints  # noqa: E402


def random_checkpoint(folder: Path) -> Path:
    import torch

    from tirl_phys.policy import ActionSelection, save_checkpoint
    from tirl_phys.policy.networks import build_network

    torch.set_num_threads(1)
    path = folder / "tirl_random_init.pt"
    save_checkpoint(path, build_network("tirl", seed=0), selection=ActionSelection("softmax", 1.0))
    return path


def simulated_agent_steps(report: dict, run: str) -> dict:
    """{(map_size, agents): agent-steps simulated} (an early-stopped repeat counts only the steps run)."""
    out: dict = {}
    for c in report["cases"]:
        if c["run"] != run:
            continue
        steps = c["repeat_at"] if c["end"] == "repeat" else c["steps"]
        key = (c["map_size"], c["agents"])
        out[key] = out.get(key, 0) + steps * c["agents"]
    return out


def bench(solver_text: str, suite, workers: int, folder: Path, seeds: int) -> tuple[list[dict], float]:
    solver = parse_solver(solver_text)
    t0 = time.perf_counter()
    rep = evaluate(solver, suite, folder, EvalOptions(workers=workers, seeds=seeds, progress=sys.stderr.isatty()))
    elapsed = time.perf_counter() - t0
    rows = []
    for run, key in (("main", "results"), ("greedy", "greedy_results")):
        sim = simulated_agent_steps(rep, run)
        for r in rep.get(key, []):
            n = sim[(r["map_size"], r["agents"])]
            rows.append({
                "solver": solver.label if solver.kind != "policy" else "policy (random-init TIRL)",
                "run": run,
                "map_size": r["map_size"],
                "agents": r["agents"],
                "cases": r["cases"],
                "wall_s": r["wall_s"],
                "cpu_s": r.get("cpu_s"),
                "agent_steps": n,
                "agent_steps_per_s": n / r["wall_s"] if r["wall_s"] else None,
                "agent_steps_per_cpu_s": n / r["cpu_s"] if r.get("cpu_s") else None,
                "success_rate": r["success_rate"],
            })  # fmt: skip
    return rows, elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--checkpoint", default=None, help="policy checkpoint (default: a random-init TIRL network)")
    ap.add_argument("--solvers", default="policy,greedy", help="which of policy, greedy to time")
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--sizes", default=None)
    ap.add_argument("--agents", default=None)
    args = ap.parse_args()
    suite = load_suite("dhc", parse_ints(args.sizes, "--sizes"), parse_ints(args.agents, "--agents"), args.cases)
    rows, totals = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for which in args.solvers.split(","):
            if which == "policy":
                ckpt = args.checkpoint or random_checkpoint(tmp)
                text = f"policy:{ckpt}"
            else:
                text = which
            r, elapsed = bench(text, suite, args.workers, tmp / which, args.seeds)
            rows += r
            totals[r[0]["solver"]] = elapsed
    if args.json:
        print(
            json.dumps({"rows": rows, "elapsed_s": totals, "workers": args.workers, "cases": suite.num_cases}, indent=1)
        )
        return
    print(f"DHC suite, {suite.num_cases} cases per run, {args.workers} worker process(es), one thread each")
    head = ("solver", "run", "map", "agents", "cases", "worker s", "CPU s", "agent-steps", "per CPU s", "success")
    fmt = "{:<27} {:<7} {:>5} {:>6} {:>5} {:>9} {:>8} {:>12} {:>10} {:>8}"
    print(fmt.format(*head))
    for r in rows:
        rate = f"{r['agent_steps_per_cpu_s']:,.0f}" if r["agent_steps_per_cpu_s"] else "-"
        cells = (r["solver"], r["run"], r["map_size"], r["agents"], r["cases"], f"{r['wall_s']:.1f}",
                 f"{r['cpu_s']:.1f}", f"{r['agent_steps']:,}", rate, f"{r['success_rate']:.3f}")  # fmt: skip
        print(fmt.format(*cells))
    for name, s in totals.items():
        print(f"elapsed, whole evaluation (main + greedy run): {name}: {s:.1f} s")


if __name__ == "__main__":
    main()
