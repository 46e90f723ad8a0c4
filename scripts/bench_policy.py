"""Policy inference time per agent-step, one thread: torch and onnxruntime, per network, batch 1 / 64 / 4096.

    python scripts/bench_policy.py [--json] [--networks tirl,res2] [--batches 1,64,4096] [--seconds 1.0]
    python scripts/bench_policy.py --checkpoint policies/tirl.pt      # a trained policy instead of fresh weights

A row times ``policy.act(obs)`` (greedy) end to end on a policy loaded from a checkpoint
(``tirl_phys.policy.load``: the traced path; ``--eager`` adds the live-module path): numpy
observation in (bool field as the grid backend builds it), actions out, so input conversion
and action selection are included.
Each figure is the best of three timed rounds (each ~``--seconds``/3 of repeated calls) of
CPU time (process time: with one thread, the work done), with wall time alongside: on a
shared machine wall time also counts the moments other jobs held the core.
Targets (issue 6): <= 50 us per agent-step at batch 4096, <= 1 ms per call at batch 1.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from tirl_phys.observation import Observation  # noqa: E402
from tirl_phys.policy import (  # noqa: E402
    OnnxPolicy,
    Policy,
    build_network,
    export_onnx,
    load,
    network_names,
    save_checkpoint,
)
from tirl_phys.policy.onnx_export import example_observation  # noqa: E402

TARGET_US_4096 = 50.0
TARGET_MS_1 = 1.0


def time_call(fn, seconds: float, rounds: int = 3) -> tuple[float, float]:
    """Best mean (wall, CPU) seconds per call over ``rounds`` rounds of ~seconds/rounds each.

    CPU time (``time.process_time``; one thread, so it is the work done) is the figure to read on
    a shared machine: wall time also counts the moments other jobs held the core.
    """
    fn()  # warm-up: allocations, ORT arenas, MKL/oneDNN kernel selection
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-6)
    n = max(1, int(seconds / rounds / once))
    wall = cpu = float("inf")
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            fn()
        wall = min(wall, (time.perf_counter() - t0) / n)
        cpu = min(cpu, (time.process_time() - c0) / n)
    return wall, cpu


def multiply_adds(net) -> float:
    """Multiply-adds of one robot's forward pass (torch's FLOP counter / 2): a contention-free cost figure."""
    from torch.utils.flop_counter import FlopCounterMode

    x = (torch.zeros(1, net.in_channels, 9, 9), torch.zeros(1, 5), torch.zeros(1, 2))  # 6 or 7 channels (tirl_p)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        net(*x)
    return counter.get_total_flops() / 2


def subset(obs: Observation, b: int) -> Observation:
    rank = None if obs.rank is None else obs.rank[:b].copy()  # the right-of-way channel tirl_p reads
    return Observation(obs.field[:b].copy(), obs.prev_action[:b].copy(), obs.position[:b].copy(), rank)


def bench_policy(label: str, policy, backend: str, batches: list[int], seconds: float, obs: Observation) -> list[dict]:
    rows = []
    for b in batches:
        o = subset(obs, b)
        wall, cpu = time_call(lambda o=o: policy.act(o), seconds)
        rows.append(
            {
                "network": label,
                "backend": backend,
                "batch": b,
                "ms_per_call": cpu * 1e3,
                "us_per_agent_step": cpu / b * 1e6,
                "agent_steps_per_s": b / cpu,
                "wall_ms_per_call": wall * 1e3,
                "wall_us_per_agent_step": wall / b * 1e6,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--networks", default=",".join(network_names()), help="comma-separated registry names")
    ap.add_argument("--checkpoint", action="append", default=[], help="time this checkpoint (repeatable)")
    ap.add_argument("--batches", default="1,64,4096")
    ap.add_argument("--seconds", type=float, default=1.5, help="timing budget per row")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-onnx", action="store_true", help="skip onnxruntime")
    ap.add_argument("--eager", action="store_true", help="also time the untraced module (Policy.from_network)")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    batches = [int(b) for b in args.batches.split(",")]
    obs = example_observation(max(batches), seed=0)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        # time what users get: a policy loaded from a checkpoint (fresh weights saved first)
        policies: list[tuple[str, Policy]] = [(Path(p).stem, load(p)) for p in args.checkpoint]
        if not args.checkpoint:
            for name in args.networks.split(","):
                path = save_checkpoint(Path(tmp) / f"{name.strip()}.pt", build_network(name.strip(), seed=0))
                policies.append((name.strip(), load(path)))
        for label, pol in policies:
            params = pol.net.num_parameters()
            macs = multiply_adds(pol.net)
            got = bench_policy(label, pol, "torch", batches, args.seconds, obs)
            if args.eager:  # the live-module path (what Policy.from_network gives a trainer)
                got += bench_policy(label, Policy.from_network(pol.net), "torch-eager", batches, args.seconds, obs)
            if not args.no_onnx:
                onnx_path = export_onnx(pol, Path(tmp) / f"{label}.onnx")
                got += bench_policy(
                    label, OnnxPolicy(onnx_path, threads=args.threads), "onnxruntime", batches, args.seconds, obs
                )
            for r in got:
                r["parameters"] = params
                r["multiply_adds"] = macs
            rows += got

    meta = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip() + f", {os.cpu_count()} cores",
        "threads": args.threads,
        "torch": torch.__version__,
    }
    if args.json:
        print(json.dumps({"meta": meta, "rows": rows}, indent=1))
        return
    print(f"# {meta['machine']}, {args.threads} thread(s), torch {meta['torch']}")
    print("# CPU time per call (best of 3 rounds); wall time in brackets (inflated when other jobs share the cores)")
    print(
        f"{'network':>8} {'params':>7} {'MMAC':>5} {'backend':>11} {'batch':>5} {'ms/call':>9} {'us/agent-step':>13} "
        f"{'(wall us)':>10}  target"
    )
    for r in rows:
        target = ""
        if r["batch"] == 4096:
            target = "ok" if r["us_per_agent_step"] <= TARGET_US_4096 else f"> {TARGET_US_4096:g} us"
        elif r["batch"] == 1:
            target = "ok" if r["ms_per_call"] <= TARGET_MS_1 else f"> {TARGET_MS_1:g} ms"
        wall = f"({r['wall_us_per_agent_step']:.1f})"
        print(
            f"{r['network']:>8} {r['parameters']:>7,} {r['multiply_adds'] / 1e6:>5.2f} {r['backend']:>11} "
            f"{r['batch']:>5} "
            f"{r['ms_per_call']:>9.3f} {r['us_per_agent_step']:>13.1f} {wall:>10}  {target}"
        )


if __name__ == "__main__":
    main()
