"""Physics backend speed: real-time factor of closed-loop execution, control and audit included, one core.

    python scripts/bench_physics.py [--json] [--steps 8] [--repeats 1] [--cell-size 0.5]

Each row runs the greedy baseline policy (closed loop: poses from MuJoCo -> cells -> observations
-> policy -> step rules -> ruckig references -> tracking control -> MuJoCo) for ``--steps``
decision steps on a DHC 40x40 benchmark case (the 3-robot row uses the first three robots of a
4-robot case), then audits the run against the pure grid rollout of the same policy and seed.

RTF = simulated seconds / seconds of (execution + grid rollout + audit), measured both as this
process's CPU time ("RTF", the one-core figure, robust on a shared machine) and as wall-clock time
("wall RTF"); "physics" is the share of the wall time spent inside ``mj_step``.  Targets (issue 4):
>= 30x with 3 robots and >= 3x with 64 robots on one core.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tirl_phys.baselines import GreedyPolicy  # noqa: E402
from tirl_phys.benchmarks import load_dhc  # noqa: E402
from tirl_phys.physics.audit import audit  # noqa: E402
from tirl_phys.physics.executor import Executor, ExecutorConfig  # noqa: E402
from tirl_phys.rollout import rollout  # noqa: E402
from tirl_phys.scenario import Scenario  # noqa: E402

TARGETS = {3: 30.0, 64: 3.0}


def scenario_for(robots: int, case: int, cell_size: float) -> Scenario:
    agents = {3: 4}.get(robots, robots)
    sc = load_dhc(40, agents)[case]
    return Scenario(sc.obstacles, sc.starts[:robots], sc.goals[:robots], cell_size, f"{sc.name}[:{robots}]")


def bench(robots: int, steps: int, cell_size: float, config: ExecutorConfig, case: int = 0, seed: int = 0) -> dict:
    sc = scenario_for(robots, case, cell_size)
    t0 = time.perf_counter()
    ex = Executor(sc, config)
    build_s = time.perf_counter() - t0
    policy = GreedyPolicy()
    t0, c0 = time.perf_counter(), time.process_time()
    trace = ex.run_policy(policy, seed=seed, max_steps=steps)
    t1 = time.perf_counter()
    reference, _ = rollout(sc, policy, steps, np.random.default_rng(seed))
    result = audit(trace, reference)
    t2, c2 = time.perf_counter(), time.process_time()
    run_s, audit_s = t1 - t0, t2 - t1
    wall, cpu = t2 - t0, c2 - c0
    rep = result.to_dict()
    return {
        "robots": robots,
        "map": f"{sc.shape[0]}x{sc.shape[1]}",
        "cell_size": cell_size,
        "steps": trace.plan.horizon,
        "sim_s": trace.duration,
        "build_s": build_s,
        "run_s": run_s,
        "audit_s": audit_s,
        "cpu_s": cpu,
        "rtf": trace.duration / cpu,
        "wall_rtf": trace.duration / wall,
        "physics_share": trace.info["physics_wall_s"] / wall,
        "physics_only_rtf": trace.duration / trace.info["physics_wall_s"],
        "contacts": rep["contacts"]["robot_robot"] + rep["contacts"]["robot_obstacle"],
        "min_clearance_m": rep["clearance"]["min"],
        "max_track_error_m": rep["tracking"]["max_overall"],
        "clean": result.clean,
        "target_rtf": TARGETS.get(robots),
        "sim_dt": config.sim_dt,
        "control_dt": config.control_dt,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--steps", type=int, default=8, help="decision steps per run (default 8)")
    ap.add_argument("--robots", type=int, nargs="+", default=[3, 16, 64])
    ap.add_argument("--repeats", type=int, default=1, help="runs per row; the fastest is reported (shared machines)")
    ap.add_argument("--cell-size", type=float, default=0.5, help="cell size in metres (default 0.5)")
    ap.add_argument("--sim-dt", type=float, default=ExecutorConfig().sim_dt)
    ap.add_argument("--control-dt", type=float, default=ExecutorConfig().control_dt)
    args = ap.parse_args()
    config = ExecutorConfig(sim_dt=args.sim_dt, control_dt=args.control_dt)
    rows = []
    for n in args.robots:
        runs = [bench(n, args.steps, args.cell_size, config) for _ in range(max(1, args.repeats))]
        rows.append(max(runs, key=lambda r: r["rtf"]))
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(
        f"sim_dt {config.sim_dt * 1000:g} ms, control_dt {config.control_dt * 1000:g} ms, cell {args.cell_size:g} m, "
        f"greedy policy, DHC 40x40 case 0"
    )
    print(
        f"{'robots':>6} {'steps':>5} {'sim s':>7} {'run s':>7} {'audit s':>7} {'cpu s':>7} {'RTF':>7} {'target':>6} "
        f"{'wall RTF':>8} {'physics':>7} {'contacts':>8} {'min clear mm':>12} {'max track mm':>12} {'clean':>5}"
    )
    for r in rows:
        target = f"{r['target_rtf']:.0f}x" if r["target_rtf"] else "-"
        clear = "-" if r["min_clearance_m"] is None else f"{r['min_clearance_m'] * 1000:.1f}"
        print(
            f"{r['robots']:>6} {r['steps']:>5} {r['sim_s']:>7.1f} {r['run_s']:>7.2f} {r['audit_s']:>7.3f} "
            f"{r['cpu_s']:>7.2f} {r['rtf']:>6.1f}x {target:>6} {r['wall_rtf']:>7.1f}x {r['physics_share']:>6.0%} "
            f"{r['contacts']:>8} {clear:>12} {r['max_track_error_m'] * 1000:>12.2f} {str(r['clean']):>5}"
        )


if __name__ == "__main__":
    main()
