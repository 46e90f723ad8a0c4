#!/usr/bin/env python
"""Training throughput: ODrM* demo generation, expert-sample rebuilding, and updates per network.

    python scripts/bench_train.py [--networks tirl tirl_pe res2] [--updates 20] [--json]

Prints one table (with --json, a machine-readable copy instead).  One torch thread, like the shipped
trainings.  The update figures include experience collection (one env step of 4 scenarios)
and both losses at the session config's batch sizes (512 expert + 256 replay samples).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv=None) -> int:
    import torch

    from tirl_phys.plan import Plan
    from tirl_phys.train import Trainer, load_config
    from tirl_phys.train import dataset as ds

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--networks", nargs="+", default=["tirl", "tirl_pe", "res2"])
    ap.add_argument("--updates", type=int, default=20, help="timed updates per network (after 5 warm-up)")
    ap.add_argument("--instances", type=int, default=20, help="demo instances per stage timed")
    ap.add_argument("--device", default="cpu", help="torch device of the updates (cpu, cuda)")
    ap.add_argument("--skip-demos", action="store_true", help="time the updates only")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    session = load_config("session")
    rows = []

    # ODrM* demos: single process, instances of every session stage
    for s, st in enumerate([] if args.skip_demos else session.stages):
        specs = ds.instance_specs(session, s)[: args.instances]
        t0 = time.perf_counter()
        res = [ds.solve_instance(sp) for sp in specs]
        dt = time.perf_counter() - t0
        ok = [r for r in res if r["status"] == ds.SOLVED]
        steps = sum(r["positions"].shape[0] * r["positions"].shape[1] for r in ok)
        demos = [
            ds.Demo(ds.instance_scenario(specs[r["index"]]), Plan(r["positions"]), s) for r in ok
        ]  # what the trainer loads
        t1 = time.perf_counter()
        n = len(ds.build_samples(demos, "wall", 1.0, 0, progress=False))
        dt2 = time.perf_counter() - t1
        rows.append(
            {
                "what": f"ODrM* demos, stage {s} (sides {st.sides[0]}-{st.sides[1]}, "
                f"agents {st.agents[0]}-{st.agents[1]})",
                "rate": f"{len(res) / dt:.1f} inst/s, {steps / dt:.0f} agent-steps/s, solved {len(ok)}/{len(res)}",
                "rebuild": f"{n / dt2:.0f} samples/s",
            }
        )

    # updates: a small demo set of stage 1 shape, session batch sizes; the combined loss (session) and the
    # crowd config's imitation + cross-entropy update without experience collection
    with tempfile.TemporaryDirectory() as tmp:
        crowd = load_config("crowd")
        variants = [(net, "session (DDQN + SupCon)", session.replace(network=net)) for net in args.networks]
        variants.append(
            (
                "tirl",
                "crowd (SupCon + CE, no RL)",
                session.replace(
                    alpha=0.0,
                    ce_weight=crowd.ce_weight,
                    env_steps_per_update=0,
                    position_augment=True,
                    batch_rl=0,
                ),
            )
        )
        for net, what, base in variants:
            cfg = base.replace(
                stages=(
                    {"sides": (20, 30), "agents": (8, 16), "demo_instances": 30, "val_side": 25, "val_agents": 16},
                ),
                learning_starts=300,
                demo_workers=1,
            )
            tr = Trainer(cfg, os.path.join(tmp, f"{net}-{len(rows)}"), os.path.join(tmp, "demos"), args.device, False)
            for _ in range(5):
                tr.update()
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(args.updates):
                tr.update()
            dt = (time.perf_counter() - t0) / args.updates
            dc = (time.process_time() - c0) / args.updates
            n_par = sum(p.numel() for p in tr.net.parameters())
            samples = cfg.batch_expert + (cfg.batch_rl if cfg.alpha > 0 else 0)
            rows.append(
                {
                    "what": f"update, {net} ({n_par / 1e3:.0f}k params), {what}, {args.device}",
                    "rate": f"{1 / dt:.2f} updates/s, {samples / dt:.0f} samples/s (wall); "
                    f"{1 / dc:.2f} updates/s, {samples / dc:.0f} samples/s (CPU time)",
                    "rebuild": "",
                    "updates_per_s": 1 / dt,
                    "samples_per_s": samples / dt,
                    "updates_per_cpu_s": 1 / dc,
                }
            )
    machine = f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, 1 thread"
    if args.json:  # JSON alone on stdout, so a caller can parse it
        print(json.dumps({"machine": machine, "rows": rows}, indent=1))
        return 0
    w = max(len(r["what"]) for r in rows)
    print(f"# bench_train ({machine})")
    print(f"| {'measure':{w}s} | rate | observation rebuild |")
    print(f"|{'-' * (w + 2)}|------|------|")
    for r in rows:
        print(f"| {r['what']:{w}s} | {r['rate']} | {r['rebuild']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
