#!/usr/bin/env python
"""Model and temperature selection on OUR validation set (own generator seeds; never the DHC test set).

    python scripts/validate_policies.py POLICY.pt [POLICY.pt ...] [--temperatures 0.1,0.15,0.2]
        [--sizes 40] [--agents 4,8,16,32,64] [--cases 60] [--seed 90210] [--greedy] [--shield pibt]
        [--memory 0,3,6] --out DIR [--json]

Every policy runs softmax at every temperature (and greedy with --greedy) on the same cases:
``random_suite(seed + 1000 * side + agents, side, agents, 0.3, cases)`` per (side, team size),
sampling streams ``case_rng(seed, ...)`` per case as in ``tirl-phys eval``.  The choice per policy
(its temperature) and over all policies follows :mod:`tirl_phys.train.selection` (solved cases,
then solved at the largest team, then fewer steps, then the colder temperature / earlier policy).
``--memory K,...``: each selection also runs under the own-memory decoding rule
(:class:`tirl_phys.policy.memory_rule.OwnMemoryRule`: no step into a cell visited in the last K steps
while another move is free; K = 0 is the plain selection).
Writes DIR/validation.json and DIR/validation.md; prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def main(argv=None) -> int:
    import dataclasses

    import numpy as np
    import torch
    from tqdm import tqdm

    from tirl_phys.atomic import write_text_atomic
    from tirl_phys.evaluate.episodes import policy_episodes
    from tirl_phys.generate import random_suite
    from tirl_phys.policy import load
    from tirl_phys.policy.memory_rule import OwnMemoryRule
    from tirl_phys.policy.selection import ActionSelection
    from tirl_phys.train.selection import Outcome, choose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--temperatures", default="0.1,0.15,0.2,0.3")
    ap.add_argument("--sizes", default="40")
    ap.add_argument("--agents", default="4,8,16,32,64")
    ap.add_argument("--cases", type=int, default=60)
    ap.add_argument("--seed", type=int, default=90210, help="validation seed (own cases; not the DHC set)")
    ap.add_argument("--greedy", action="store_true", help="also run argmax selection")
    ap.add_argument("--shield", default=None, choices=("pibt",), help="run under the PIBT collision shield")
    ap.add_argument("--shield-order", default="policy", choices=("policy", "heuristic", "first+heuristic"))
    ap.add_argument(
        "--memory", default="0", help="K,...: also run the own-memory rule over the last K steps (0: without it)"
    )
    ap.add_argument("--out", required=True)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    temps, sizes, agents = _floats(args.temperatures), _ints(args.sizes), _ints(args.agents)
    memories = _ints(args.memory)
    if args.shield and any(memories):
        ap.error("--memory and --shield do not combine (both decide from the joint state)")
    suites = {(s, n): random_suite(args.seed + 1000 * s + n, s, n, 0.3, args.cases) for s in sizes for n in agents}
    rows, cands_all = [], []
    t_start = time.process_time()
    bar = tqdm(
        total=len(args.policies) * (len(temps) + args.greedy) * len(memories) * len(suites),
        desc="validation",
        unit="set",
    )
    for path in args.policies:
        base = load(path)
        sels = [(f"T={T:g}", ActionSelection("softmax", T)) for T in temps]
        if args.greedy:
            sels.append(("greedy", ActionSelection("greedy")))
        cands = []
        for (label0, sel), k in ((s, k) for s in sels for k in memories):
            label = label0 if k == 0 else f"{label0}+memory{k}"
            pol = base.with_selection(
                dataclasses.replace(base.selection, **{"mode": sel.mode, "temperature": sel.temperature})
            )
            if k:
                pol = OwnMemoryRule(pol, k)
            if args.shield:
                from tirl_phys.shield import shielded

                pol = shielded(pol, args.shield, args.shield_order)
            outcomes = {}
            for (s, n), scs in suites.items():
                limit = 256 if s <= 40 else 386
                recs = policy_episodes(
                    scs,
                    range(len(scs)),
                    pol,
                    limit,
                    seed=None if sel.mode == "greedy" else args.seed,
                    deterministic=sel.mode == "greedy" and k == 0,  # the memory is state: no cycle stop
                )
                ok = [r for r in recs if r.success]
                steps = float(np.mean([r.steps for r in ok])) if ok else None
                outcomes[(s, n)] = Outcome(len(ok), len(recs), steps, limit)
                rows.append(
                    {
                        "policy": path,
                        "selection": label,
                        "side": s,
                        "agents": n,
                        "solved": len(ok),
                        "cases": len(recs),
                        "steps": steps,
                    }
                )
                bar.update(1)
            # team-size key for the selection order: the largest (side, agents) pair last
            keyed = {i: outcomes[k] for i, k in enumerate(sorted(outcomes, key=lambda k: (k[1], k[0])))}
            cands.append(((path, label), keyed))
            if sel.mode != "greedy":
                cands_all.append(((path, label), keyed))
        best_T = choose([c for c in cands if c[0][1] != "greedy"])
        rows.append({"policy": path, "chosen": best_T[1]})
    bar.close()
    best = choose(cands_all)
    result = {
        "seed": args.seed,
        "cases": args.cases,
        "density": 0.3,
        "shield": args.shield,
        "rows": rows,
        "best": {"policy": best[0], "selection": best[1]},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), 1 torch thread",
        "cpu_s": round(time.process_time() - t_start, 1),
        "command": " ".join(["python", *sys.argv]),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "validation.json", json.dumps(result, indent=1) + "\n")
    cols = [f"{s}/{n}" for s in sizes for n in agents]
    lines = [
        f"Own validation set: seed {args.seed}, {args.cases} cases per setting, density 0.3"
        + (f", shield {args.shield}" if args.shield else ""),
        "",
        "| policy | selection | " + " | ".join(cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    table: dict[tuple[str, str], dict[str, str]] = {}
    for r in rows:
        if "selection" in r:
            cell = f"{r['solved']}/{r['cases']}" + (f" ({r['steps']:.1f})" if r["steps"] is not None else "")
            table.setdefault((r["policy"], r["selection"]), {})[f"{r['side']}/{r['agents']}"] = cell
    chosen = {r["policy"]: r["chosen"] for r in rows if "chosen" in r}
    for (p, sel), cells in table.items():
        mark = " (chosen)" if chosen.get(p) == sel else ""
        lines.append(f"| {p} | {sel}{mark} | " + " | ".join(cells.get(c, "-") for c in cols) + " |")
    lines += ["", f"Best: {best[0]} at {best[1]} (order: tirl_phys/train/selection.py)."]
    write_text_atomic(out / "validation.md", "\n".join(lines) + "\n")
    print(json.dumps(result, indent=1) if args.json else "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
