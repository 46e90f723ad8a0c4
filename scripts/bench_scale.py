"""Warehouse scale: CPU-time real-time factor, scene build time and peak memory for 16 to 1,024 AGVs, one core.

    python scripts/bench_scale.py [--json] [--robots 16 64 256 1024] [--steps 12] [--baseline GIT_REF]

Each row is one large-warehouse case (``warehouse:SIZE:AGENTS:SEED``, case 0; SIZE 40 / 64 / 100 / 160 for
16 / 64 / 256 / 1,024 robots unless ``--size``) planned by LaCAM and executed with ``--executor adg`` on a
``realistic`` fleet sample (start delays, speed and latency spread, localisation noise), the per-physics-step
safety monitor on, then audited against the plan, in a fresh process of its own (so that its peak memory is
its own).  Only the first ``--steps`` decision steps of the plan are driven (the run's length does not
change its real-time factor; the whole plan of 1,024 robots is several simulated minutes).

RTF = simulated seconds / CPU seconds of (execution + audit) of that process (one thread; on a shared machine
CPU time is the figure that does not count other jobs); "build" is the executor's construction (the MuJoCo
scene: spec, compile, ids), CPU seconds; "plan" is LaCAM's CPU time (not in the RTF); "peak MB" is the
process's maximum resident set.  Targets (issue 20): 1,024 robots >= 1.0x, build <= 5 s, <= 4 GB;
256 robots >= 4x.

``--baseline GIT_REF`` also runs ``bench_physics.py`` and ``bench_grid.py`` on that commit (a read-only
``git worktree`` under /tmp, removed afterwards) and on this checkout in the same run, and prints the ratios
(this checkout / baseline; > 1 is faster): a regression shows as a number.  Both trees are measured by the
same script (this checkout's), falling back to the ref's own script where this one cannot run there.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
SIDES = {16: 40, 64: 64, 256: 100, 1024: 160}
TARGETS = {1024: 1.0, 256: 4.0}
BUILD_TARGET_S = 5.0
MEMORY_TARGET_MB = 4096.0


def side_for(robots: int) -> int:
    """The warehouse side of a row: the table's, else about 6 free cells per robot."""
    return SIDES.get(robots, max(24, int(round((robots * 12) ** 0.5))))


def row(robots: int, size: int, steps: int, seed: int, time_limit: float, sleep: bool = False,
        planner: str = "lacam", sim_dt: float = 0.005) -> dict:  # fmt: skip
    """One measured row, in this process (the parent runs each row in a child process)."""
    import numpy as np

    from tirl_phys.benchmarks.specs import resolve_scenario
    from tirl_phys.experts.solver import solve_detailed
    from tirl_phys.physics.audit import audit
    from tirl_phys.physics.executor import ExecutorConfig, make_executor
    from tirl_phys.physics.fleet import preset
    from tirl_phys.plan import Plan

    spec = f"warehouse:{size}:{robots}:{seed}"
    sc = resolve_scenario(spec)
    c0 = time.process_time()
    res = solve_detailed(sc, planner, time_limit=time_limit, clock="cpu", seed=seed)
    plan_cpu = time.process_time() - c0
    if res.plan is None:
        return {"robots": robots, "scenario": spec, "error": f"{planner}: {res.status} after {plan_cpu:.1f} s CPU"}
    full = res.plan
    driven = Plan(np.asarray(full.positions)[: steps + 1], solver=full.solver)
    fleet = preset("realistic").sample(robots, seed)
    c0, t0 = time.process_time(), time.perf_counter()
    config = ExecutorConfig(sleep=sleep, sim_dt=sim_dt, control_dt=max(sim_dt, ExecutorConfig().control_dt))
    ex = make_executor("adg", sc, config=config, fleet=fleet)
    build_cpu, build_wall = time.process_time() - c0, time.perf_counter() - t0
    c0, t0 = time.process_time(), time.perf_counter()
    trace = ex.run_plan(driven)
    result = audit(trace, driven)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    rep = result.to_dict()
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    return {
        "robots": robots,
        "scenario": spec,
        "map": f"{size}x{size}",
        "plan_steps": int(full.horizon),
        "steps": int(driven.horizon),
        "plan_cpu_s": plan_cpu,
        "sim_s": float(trace.duration),
        "build_s": build_cpu,
        "build_wall_s": build_wall,
        "cpu_s": cpu,
        "wall_s": wall,
        "rtf": float(trace.duration) / cpu,
        "wall_rtf": float(trace.duration) / wall,
        "physics_share": trace.info["physics_wall_s"] / wall,
        "peak_mb": peak_mb,
        "contacts": rep["contacts"]["robot_robot"] + rep["contacts"]["robot_obstacle"],
        "min_clearance_m": rep["clearance"]["min"],
        "max_track_error_m": rep["tracking"]["max_overall"],
        "audit": result.grade,
        "target_rtf": TARGETS.get(robots),
        "sleep": sleep,
        "planner": planner,
        "sim_dt": sim_dt,
        "control_dt": config.control_dt,
    }


def run_row(robots: int, size: int, steps: int, seed: int, time_limit: float, sleep: bool = False,
            planner: str = "lacam", sim_dt: float = 0.005) -> dict:  # fmt: skip
    """``row`` in a fresh Python process: its peak memory is that row's alone."""
    cmd = [sys.executable, __file__, "--row", str(robots), "--size", str(size), "--steps", str(steps),
           "--seed", str(seed), "--time-limit", str(time_limit), "--planner", planner,
           "--sim-dt", str(sim_dt)]  # fmt: skip
    cmd += ["--sleep"] if sleep else []
    out = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if out.returncode != 0:
        return {"robots": robots, "error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed"}
    return json.loads(out.stdout)


# ---------------------------------------------------------------------------------------------- baseline
def _bench(script: str, tree: Path, args: list[str]) -> object:
    """JSON of this checkout's ``script`` run against the package in ``tree``; the tree's own script if it fails."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(tree)}
    for path in (REPO / "scripts" / script, tree / "scripts" / script):
        out = subprocess.run([sys.executable, str(path), *args, "--json"], capture_output=True, text=True, env=env,
                             cwd=tree)  # fmt: skip
        if out.returncode == 0:
            return json.loads(out.stdout)
    raise RuntimeError(f"{script} fails on {tree}: {out.stderr.strip().splitlines()[-1:]}")


def baseline(ref: str, physics_args: list[str], grid_args: list[str]) -> dict:
    """bench_physics and bench_grid on ``ref`` and on this checkout, interleaved in one run -> rows with ratios."""
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", f"{ref}^{{commit}}"], capture_output=True,
                         text=True)  # fmt: skip
    if sha.returncode != 0:
        raise SystemExit(f"--baseline: {ref!r} is not a commit of {REPO}")
    sha = sha.stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="tirl_phys_baseline_"))
    tree = tmp / sha[:10]
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), sha], check=True,
                   capture_output=True)  # fmt: skip
    try:
        out: dict = {"ref": ref, "commit": sha}
        phys_base = _bench("bench_physics.py", tree, physics_args)
        phys_head = _bench("bench_physics.py", REPO, physics_args)
        out["physics"] = [
            {"robots": h["robots"], "rtf": h["rtf"], "baseline_rtf": b["rtf"], "ratio": h["rtf"] / b["rtf"]}
            for h, b in zip(phys_head, phys_base)
        ]
        grid_base = _bench("bench_grid.py", tree, grid_args)
        grid_head = _bench("bench_grid.py", REPO, grid_args)
        out["grid"] = [
            {
                "map_size": h["map_size"],
                "agents": h["agents"],
                "batch": h["batch"],
                "agent_steps_per_s": h["agent_steps_per_s"],
                "baseline_agent_steps_per_s": b["agent_steps_per_s"],
                "ratio": h["agent_steps_per_s"] / b["agent_steps_per_s"],
            }
            for h, b in zip(grid_head, grid_base)
        ]
        return out
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True)
        subprocess.run(["git", "-C", str(REPO), "worktree", "prune"], capture_output=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--robots", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--size", type=int, default=None, help="warehouse side for every row (default: per row)")
    ap.add_argument("--steps", type=int, default=12, help="decision steps of the plan driven per row (default 12)")
    ap.add_argument("--seed", type=int, default=0, help="scenario seed, fleet sample and LaCAM tie-breaks")
    ap.add_argument("--time-limit", type=float, default=300.0, help="LaCAM's CPU-time limit per row (s)")
    ap.add_argument("--planner", default="lacam", help="planner of the driven plan (default lacam; e.g. pibt)")
    ap.add_argument("--sleep", action="store_true", help="robots standing still sleep in MuJoCo (ExecutorConfig.sleep)")
    ap.add_argument("--sim-dt", type=float, default=0.005,
                    help="physics step (s; default 0.005); the control period is max(sim_dt, 0.01)")  # fmt: skip
    ap.add_argument("--baseline", default=None, metavar="GIT_REF", help="also compare bench_physics/bench_grid")
    ap.add_argument("--physics-args", default="", help="arguments for bench_physics under --baseline")
    ap.add_argument("--grid-args", default="", help="arguments for bench_grid under --baseline")
    ap.add_argument("--row", type=int, default=None, help=argparse.SUPPRESS)  # one row, in this process
    args = ap.parse_args()
    if args.row is not None:
        size = args.size or side_for(args.row)
        print(json.dumps(row(args.row, size, args.steps, args.seed, args.time_limit, args.sleep, args.planner,
                             args.sim_dt)))  # fmt: skip
        return 0
    rows = [
        run_row(
            n, args.size or side_for(n), args.steps, args.seed, args.time_limit, args.sleep, args.planner, args.sim_dt
        )
        for n in args.robots
    ]
    res: dict = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, one thread per process",
        "rows": rows,
    }
    if args.baseline:
        res["baseline"] = baseline(args.baseline, args.physics_args.split(), args.grid_args.split())
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    asleep = (", robots at rest asleep" if args.sleep else "") + f", sim_dt {args.sim_dt * 1000:g} ms"
    print(f"# {res['machine']}; {args.planner} plan, adg executor, realistic fleet{asleep}, per-step monitor, audit; "
          "CPU time")  # fmt: skip
    print(f"{'robots':>6} {'map':>8} {'steps':>5} {'sim s':>7} {'build s':>7} {'cpu s':>7} {'RTF':>7} {'target':>6} "
          f"{'peak MB':>8} {'plan s':>7} {'mj_step':>7} {'track mm':>8} {'contacts':>8} {'audit':>9}")  # fmt: skip
    for r in rows:
        if "error" in r:
            print(f"{r['robots']:>6} error: {r['error']}")
            continue
        target = f"{r['target_rtf']:g}x" if r["target_rtf"] else "-"
        print(f"{r['robots']:>6} {r['map']:>8} {r['steps']:>5} {r['sim_s']:>7.1f} {r['build_s']:>7.2f} "
              f"{r['cpu_s']:>7.1f} {r['rtf']:>6.2f}x {target:>6} {r['peak_mb']:>8.0f} {r['plan_cpu_s']:>7.1f} "
              f"{r['physics_share']:>6.0%} {r['max_track_error_m'] * 1000:>8.2f} {r['contacts']:>8} "
              f"{r['audit']:>9}")  # fmt: skip
    if "baseline" in res:
        b = res["baseline"]
        print(f"\n# this checkout / {b['ref']} ({b['commit'][:10]}), measured in this run (> 1: faster)")
        for r in b["physics"]:
            print(f"bench_physics {r['robots']:>4} robots: RTF {r['rtf']:6.1f}x vs {r['baseline_rtf']:6.1f}x "
                  f"= {r['ratio']:.2f}")  # fmt: skip
        for r in b["grid"]:
            print(f"bench_grid {r['map_size']}x{r['map_size']}/{r['agents']:<3} batch {r['batch']:<3}: "
                  f"{r['agent_steps_per_s']:>11,.0f} vs {r['baseline_agent_steps_per_s']:>11,.0f} agent-steps/s "
                  f"= {r['ratio']:.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
