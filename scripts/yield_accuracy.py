#!/usr/bin/env python
"""Argmax accuracy of policies on expert yield states of held-out ODrM* demos (own seeds, never DHC cases).

    python scripts/yield_accuracy.py POLICY.pt [POLICY.pt ...] [--instances 120] [--side 40]
        [--agents 32,64] [--seed 777001] [--time-limit 5] [--json]

A *yield state* (the learning diagnosis' definition): a robot off its goal whose expert action is
'stay' while a robot within 2 cells (Chebyshev) moves.  Reported per policy: argmax accuracy on yield
states, on all off-goal states, and how often argmax picks 'stay' off goal (the expert: the wait rate).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")


def yield_states(demos, border: str, channels: int = 6):
    """(samples, is_yield bool[M], off_goal bool[M]) of the demos: all (time, robot) states."""
    import numpy as np

    from tirl_phys.rules import STAY
    from tirl_phys.train import dataset as ds

    parts, ys, offs = [], [], []
    for d in demos:
        s = ds.demo_samples(d, border, 1.0, np.random.default_rng(0), channels)
        pos = d.plan.positions[: d.plan.horizon]  # [T, N, 2]
        act = d.plan.actions  # [T, N]
        off = np.any(pos != d.scenario.goals[None], axis=-1)  # [T, N]
        moving = act != STAY  # [T, N]
        cheb = np.abs(pos[:, :, None, :] - pos[:, None, :, :]).max(-1)  # [T, N, N]
        near = (cheb <= 2) & (cheb > 0)
        near_mover = (near & moving[:, None, :]).any(-1)  # [T, N]
        ys.append((off & (act == STAY) & near_mover).reshape(-1))
        offs.append(off.reshape(-1))
        parts.append(s)
    out = ds.ExpertSamples.empty(channels)
    for p in parts:
        out.extend(p)
    return out, np.concatenate(ys), np.concatenate(offs)


def main(argv=None) -> int:
    import numpy as np
    import torch

    from tirl_phys.observation import Observation
    from tirl_phys.plan import Plan
    from tirl_phys.policy import load
    from tirl_phys.rules import STAY
    from tirl_phys.train import dataset as ds

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--instances", type=int, default=120)
    ap.add_argument("--side", type=int, default=40)
    ap.add_argument("--agents", default="32,64", help="team-size range lo,hi")
    ap.add_argument("--seed", type=int, default=777001)
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    lo, hi = (int(v) for v in args.agents.split(","))
    specs = [
        ds.InstanceSpec(args.seed, 0, k, (args.side, args.side), (lo, hi), (0.3, 0.3), 10.0, args.time_limit)
        for k in range(args.instances)
    ]
    demos = []
    for sp in specs:
        r = ds.solve_instance(sp)
        if r["status"] == ds.SOLVED:
            demos.append(ds.Demo(ds.instance_scenario(sp), Plan(r["positions"]), 0))
    rows = []
    for path in args.policies:
        pol = load(path)
        channels = pol.net.in_channels  # 7: tirl_p also sees who outranks it; 14: tirl_m's motion and cost-to-go
        samples, is_yield, off = yield_states(demos, pol.border, channels)
        field = ds.unpack_fields(samples.field, channels)
        rank = field[:, 6] if channels == 7 else None
        motion, ctg = (field[:, 6:10], field[:, 10:14]) if channels == 14 else (None, None)
        obs = Observation(field[:, :6], ds.onehot(samples.prev), samples.position.astype(np.int64), rank, motion, ctg)
        am = np.argmax(pol.q_values(obs), axis=-1)
        lab = samples.label
        rows.append(
            {
                "policy": path,
                "yield_states": int(is_yield.sum()),
                "yield_acc": float((am[is_yield] == lab[is_yield]).mean()) if is_yield.any() else None,
                "off_goal_acc": float((am[off] == lab[off]).mean()),
                "argmax_stay_off_goal": float((am[off] == STAY).mean()),
                "expert_stay_off_goal": float((lab[off] == STAY).mean()),
            }
        )
    res = {"demos": len(demos), "instances": args.instances, "side": args.side, "agents": [lo, hi], "rows": rows}
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"{len(demos)} held-out ODrM* demos ({args.side}x{args.side}, {lo}-{hi} robots, seed {args.seed})")
        print("| policy | yield states | yield-state argmax acc | off-goal acc | argmax stay off goal | expert |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['policy']} | {r['yield_states']} | {r['yield_acc']:.3f} | {r['off_goal_acc']:.3f} | "
                f"{r['argmax_stay_off_goal']:.3f} | {r['expert_stay_off_goal']:.3f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
