"""Cost of the safety layer (scanner + safety functions + delay prediction): real-time factor with it on and off.

    python scripts/bench_safety.py [--json] [--robots 3 16 64] [--steps 6] [--repeats 1]
    python scripts/bench_safety.py --drops 24 [--json]

Each row runs the greedy baseline policy closed-loop under the adg executor for ``--steps`` decision steps
on a DHC 40x40 benchmark case (3 robots: the first three of a 4-robot case), once with ``--safety off`` and
once with ``on`` (the realistic fleet: odometry, latency; the same fleet seed).  RTF = simulated seconds /
CPU seconds of the run (one core; robust on a shared machine).  "layer" (JSON ``cost``) = 1 - RTF_on / RTF_off:
the share of the real-time factor the whole safety layer takes, from the best RTF of each mode over
``--repeats`` (the modes interleaved); "pair med" = the median over the repeats of each pair's cost (robust to a
load change between pairs); "layer share" = the layer's own wall time (its control-period work: scan, fields,
functions, prediction) / the run's wall time.

A third mode, ``control`` (the layer's delay prediction, gyro heading and odometry self-calibration without the
scanner, its fields and the safety functions), separates the two: "scan+SF" = 1 - RTF_on / RTF_control is what
the scanner and the safety functions themselves cost (issue 21's target names those), "layer" = 1 - RTF_on /
RTF_off what the whole layer costs against ``--safety off``.

``--drops N``: the unplanned-obstacle campaign instead (issue 21 target: an obstacle dropped in front of a
robot moving at 0.5 m/s stops it with clearance > 0 in every run).  Run k (fleet seed k, the realistic fleet
at full speed: ``limit_scale`` 1) drives one robot down a 12-cell lane; a run with ``--safety off`` gives its
true position at a drop time drawn in its cruise (1.5-7.5 s, seeded by k; drawn again while the robot is
slower than 0.45 m/s there: a pause the fleet gave it), and a pallet is dropped into the
cell two ahead of the robot's (the nearest a person could step in beyond its stopping distance).  The same
run with the layer on must stop short (no contact, clearance > 0); with it off the robot hits the pallet.
The robot reports itself stuck after ``stuck_time`` 5 s (the default 60 s only makes the run longer).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

from tqdm import tqdm

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tirl_phys.baselines import GreedyPolicy  # noqa: E402
from tirl_phys.benchmarks import load_dhc  # noqa: E402
from tirl_phys.physics.executors import make_executor  # noqa: E402
from tirl_phys.physics.fleet import preset  # noqa: E402
from tirl_phys.physics.obstacles import ObstacleSpec  # noqa: E402
from tirl_phys.physics.safety import SafetySpec, attach  # noqa: E402
from tirl_phys.plan import Plan  # noqa: E402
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


LANE = {"name": "lane", "cell_size": 0.5, "grid": ["." * 12], "starts": [[0, 0]], "goals": [[0, 11]]}


def drop_run(seed: int) -> dict:
    """One run of the drop campaign (see the module docstring)."""
    sc = Scenario.from_dict(LANE)
    plan = Plan(np.array([[[0, c]] for c in range(12)], dtype=np.int64), np.full((11, 1), 4, dtype=np.int64), "lane")
    fleet = dataclasses.replace(preset("realistic"), limit_scale=(1.0, 1.0)).sample(1, seed)
    spec = SafetySpec(stuck_time=5.0)

    def run(mode, drops=()):
        ex = make_executor("adg", sc, fleet=fleet)
        attach(ex, mode, spec=spec, drops=drops, seed=seed)
        return ex.run(plan=plan)

    free = run("off")
    rng = np.random.default_rng([seed, 21])
    for _ in range(100):  # a time at which the robot cruises (not in a pause the fleet gave it)
        t = float(rng.uniform(1.5, 7.5))
        k = int(np.searchsorted(free.time, t))
        dx = free.pose[k + 1, 0, :2] - free.pose[k - 1, 0, :2]
        speed = float(np.hypot(*dx) / (free.time[k + 1] - free.time[k - 1]))
        if speed > 0.45:
            break
    cell = int(free.pose[k, 0, 0] / sc.cell_size) + 2
    drops = ObstacleSpec(drops=({"kind": "pallet", "cell": [0, cell], "time": t},)).sample(sc, seed)
    on = run("on", drops)
    off = run("off", drops)
    s = on.info["safety"]
    return {
        "seed": seed,
        "drop_time": round(t, 3),
        "speed_at_drop": round(speed, 3),
        "gap_at_drop": round((cell + 0.5) * sc.cell_size - 0.2 - float(free.pose[k, 0, 0]) - 0.12, 3),
        "protective_stops": s["summary"]["protective_stop"]["count"],
        "contacts_on": len(on.contacts),
        "clearance_on": s["unplanned_min_clearance"],
        "hit_off": any(c.kind == "robot-obstacle" for c in off.contacts),
    }


def drops_main(runs: int, as_json: bool) -> None:
    rows = [drop_run(k) for k in tqdm(range(runs), desc="drops", unit="run")]
    ok = [r["contacts_on"] == 0 and (r["clearance_on"] or 0) > 0 and r["protective_stops"] > 0 for r in rows]
    summary = {
        "runs": runs,
        "stopped_clear": int(sum(ok)),
        "min_clearance_on": min(r["clearance_on"] for r in rows),
        "speed_at_drop": [min(r["speed_at_drop"] for r in rows), max(r["speed_at_drop"] for r in rows)],
        "gap_at_drop": [min(r["gap_at_drop"] for r in rows), max(r["gap_at_drop"] for r in rows)],
        "hit_with_safety_off": int(sum(r["hit_off"] for r in rows)),
    }
    if as_json:
        print(json.dumps({"drops": rows, "summary": summary}, indent=2))
        return
    print(
        f"{'seed':>4} {'drop s':>7} {'speed':>6} {'gap m':>6} {'stops':>5} {'contacts':>8} {'clear mm':>8} "
        f"{'off hit':>7}"
    )
    for r in rows:
        print(
            f"{r['seed']:>4} {r['drop_time']:>7.2f} {r['speed_at_drop']:>6.3f} {r['gap_at_drop']:>6.3f} "
            f"{r['protective_stops']:>5} {r['contacts_on']:>8} {1000 * r['clearance_on']:>8.1f} {str(r['hit_off']):>7}"
        )
    print(
        f"stopped with clearance > 0: {summary['stopped_clear']}/{runs}; min clearance "
        f"{1000 * summary['min_clearance_on']:.1f} mm; with --safety off {summary['hit_with_safety_off']}/{runs} hit it"
    )


def median_pair(base: list[dict], on: list[dict]) -> float:
    """The median over the repeats of each pair's cost of ``on`` against ``base`` (1 - RTF_on / RTF_base)."""
    return round(float(np.median([1.0 - b["rtf"] / a["rtf"] for a, b in zip(base, on)])), 4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[3, 16, 64])
    ap.add_argument("--steps", type=int, default=6, help="decision steps per run (default 6)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per row; the best RTF counts (default 1)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    ap.add_argument("--drops", type=int, default=0, help="run the obstacle-drop campaign with N runs instead")
    args = ap.parse_args()
    if args.drops:
        drops_main(args.drops, args.json)
        return
    rows = []
    for n in args.robots:
        modes = ("off", "control", "on")
        runs = {m: [] for m in modes}
        for _ in range(max(1, args.repeats)):  # the modes interleaved: a load change hits all three
            for mode in modes:
                runs[mode].append(measure(n, args.steps, mode))
        off, ctrl, on = (max(runs[m], key=lambda r: r["rtf"]) for m in modes)
        rows.append({"robots": n, "rtf_off": round(off["rtf"], 3), "rtf_on": round(on["rtf"], 3),
                     "cost": round(1.0 - on["rtf"] / off["rtf"], 4),
                     "median_pair_cost": median_pair(runs["off"], runs["on"]),
                     "rtf_control": round(ctrl["rtf"], 3), "functions_cost": round(1.0 - on["rtf"] / ctrl["rtf"], 4),
                     "median_pair_functions_cost": median_pair(runs["control"], runs["on"]),
                     "layer_share": on["layer_share"], "sim_s": on["sim_s"],
                     "target_cost": TARGET_COST if n >= 64 else None})  # fmt: skip
    if args.json:
        print(json.dumps({"rows": rows}, indent=2))
        return
    print(
        f"{'robots':>6} {'RTF off':>8} {'RTF ctrl':>8} {'RTF on':>8} {'layer':>7} {'pair med':>8} "
        f"{'scan+SF':>8} {'pair med':>8} {'layer share':>11} {'sim s':>7}"
    )
    for r in rows:
        tgt = f"  (target: scan+SF <= {TARGET_COST:.0%})" if r["target_cost"] else ""
        print(
            f"{r['robots']:>6} {r['rtf_off']:>8.2f} {r['rtf_control']:>8.2f} {r['rtf_on']:>8.2f} {r['cost']:>7.1%} "
            f"{r['median_pair_cost']:>8.1%} {r['functions_cost']:>8.1%} {r['median_pair_functions_cost']:>8.1%} "
            f"{r['layer_share']:>11.1%} {r['sim_s']:>7.1f}{tgt}"
        )


if __name__ == "__main__":
    main()
