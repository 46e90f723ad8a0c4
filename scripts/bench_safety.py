"""Cost of the safety layer (scanner + safety functions + delay prediction): real-time factor with it on and off.

    python scripts/bench_safety.py [--json] [--robots 3 16 64] [--steps 6] [--repeats 1]

Each row runs the greedy baseline policy closed-loop under the adg executor for ``--steps`` decision steps
on a DHC 40x40 benchmark case (3 robots: the first three of a 4-robot case), once with ``--safety off`` and
once with ``on`` (the realistic fleet: odometry, latency; the same fleet seed).  RTF = simulated seconds /
CPU seconds of the run (one core; robust on a shared machine).  "cost" = 1 - RTF_on / RTF_off: the share of
the real-time factor the safety layer takes (issue 21 target: <= 25% at 64 robots); "layer share" = the
layer's own wall time / the run's wall time (what the scanner and the safety functions themselves take).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tirl_phys.baselines import GreedyPolicy  # noqa: E402
from tirl_phys.benchmarks import load_dhc  # noqa: E402
from tirl_phys.physics.executors import make_executor  # noqa: E402
from tirl_phys.physics.fleet import preset  # noqa: E402
from tirl_phys.physics.safety import attach  # noqa: E402
from tirl_phys.scenario import Scenario  # noqa: E402

TARGET_COST = 0.25  # at 64 robots


def scenario_for(robots: int) -> Scenario:
    agents = {3: 4}.get(robots, robots)
    sc = load_dhc(40, agents)[0]
    return Scenario(sc.obstacles, sc.starts[:robots], sc.goals[:robots], 0.5, f"{sc.name}[:{robots}]")


def measure(robots: int, steps: int, mode: str) -> dict:
    sc = scenario_for(robots)
    fleet = preset("realistic").sample(robots, 0)
    ex = make_executor("adg", sc, fleet=fleet)
    layer = attach(ex, mode)
    c0, w0 = time.process_time(), time.perf_counter()
    tr = ex.run(policy=GreedyPolicy(), seed=0, max_steps=steps)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    sim = float(tr.info["sim_time"])
    out = {
        "robots": robots,
        "safety": mode,
        "sim_s": round(sim, 3),
        "cpu_s": round(cpu, 3),
        "rtf": sim / max(cpu, 1e-9),
    }
    out["layer_share"] = round(layer.scan_wall / max(wall, 1e-9), 4) if layer is not None else 0.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[3, 16, 64])
    ap.add_argument("--steps", type=int, default=6, help="decision steps per run (default 6)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per row; the best RTF counts (default 1)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    args = ap.parse_args()
    rows = []
    for n in args.robots:
        best = {}
        for mode in ("off", "on"):
            runs = [measure(n, args.steps, mode) for _ in range(max(1, args.repeats))]
            best[mode] = max(runs, key=lambda r: r["rtf"])
        off, on = best["off"], best["on"]
        cost = 1.0 - on["rtf"] / off["rtf"]
        rows.append({"robots": n, "rtf_off": round(off["rtf"], 3), "rtf_on": round(on["rtf"], 3),
                     "cost": round(cost, 4), "layer_share": on["layer_share"], "sim_s": on["sim_s"],
                     "target_cost": TARGET_COST if n >= 64 else None})  # fmt: skip
    if args.json:
        print(json.dumps({"rows": rows}, indent=2))
        return
    print(f"{'robots':>6} {'RTF off':>8} {'RTF on':>8} {'cost':>7} {'layer share':>11} {'sim s':>7}")
    for r in rows:
        tgt = f"  (target <= {TARGET_COST:.0%})" if r["target_cost"] else ""
        print(
            f"{r['robots']:>6} {r['rtf_off']:>8.2f} {r['rtf_on']:>8.2f} {r['cost']:>7.1%} {r['layer_share']:>11.1%} "
            f"{r['sim_s']:>7.1f}{tgt}"
        )


if __name__ == "__main__":
    main()
