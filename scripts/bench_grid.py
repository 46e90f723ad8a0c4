"""Grid backend throughput: agent-steps per second, observations included, one core.

    python scripts/bench_grid.py [--json] [--steps 200] [--sizes 40,80] [--agents 4,16,64] [--batches 1,64]
                                 [--repeat 1] [--pogema [PYTHON]]

Each row steps B DHC benchmark cases of one setting together with random joint
actions (drawn up front) and builds every agent's observation after every step.
"agent-steps/s" is per second of this process's CPU time (the one-core figure, robust on a
shared machine); "wall" is the same per wall-clock second.  ``--repeat K`` measures every row K times and
keeps the fastest (other jobs on a shared machine only ever slow a run down).

``--pogema [PYTHON]`` adds POGEMA (the optional comparison; ``pip install pogema``) on the same setting:
40x40, 64 agents, density 0.3, a 9x9 view (obs_radius 4), ``on_target="nothing"`` (robots stay on their
goals, as in DHC's rules: POGEMA's default "finish" removes them, which would count agent-steps nobody
stepped), ``--batches`` environments stepped one after the other with random actions (each ``step`` moves
every robot and builds every robot's observation, as ours does), CPU time of a child process.  POGEMA pins
an older numpy and gymnasium than this project, so it usually lives in its own environment: pass that
environment's interpreter as PYTHON.  Without pogema the row is skipped with a message.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tirl_phys.benchmarks import load_dhc  # noqa: E402
from tirl_phys.grid import BatchGridEnv  # noqa: E402


def bench(size: int, agents: int, batch: int, steps: int, seed: int = 0) -> dict:
    cases = load_dhc(size, agents)[:batch]
    t0 = time.perf_counter()
    env = BatchGridEnv(cases, max_steps=10**9)
    reset_s = time.perf_counter() - t0
    actions = np.random.default_rng(seed).integers(0, 5, (steps, batch, agents))
    env.step(actions[0])  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        env.step(actions[k])
    cpu = max(time.process_time() - c0, 1e-9)
    wall = max(time.perf_counter() - t0, 1e-9)
    return {
        "map_size": size,
        "agents": agents,
        "batch": batch,
        "steps": steps,
        "agent_steps_per_s": batch * agents * steps / cpu,
        "env_steps_per_s": batch * steps / cpu,
        "wall_agent_steps_per_s": batch * agents * steps / wall,
        "reset_s": reset_s,
    }


POGEMA = """
import json, sys, time
import numpy as np
try:
    from pogema import GridConfig, pogema_v0
except ImportError as exc:
    print(json.dumps({"error": f"pogema not importable ({exc})"})); sys.exit(0)
size, agents, batch, steps = (int(v) for v in sys.argv[1:5])
envs = [pogema_v0(GridConfig(size=size, num_agents=agents, density=0.3, obs_radius=4, seed=k,
                             on_target="nothing", max_episode_steps=10**9)) for k in range(batch)]
for e in envs:
    e.reset()
rng = np.random.default_rng(0)
acts = rng.integers(0, 5, (steps, batch, agents)).tolist()
c0 = time.process_time()
for t in range(steps):
    for k, e in enumerate(envs):
        e.step(acts[t][k])
cpu = time.process_time() - c0
print(json.dumps({"agent_steps_per_s": batch * agents * steps / cpu}))
"""


def bench_pogema(python: str, size: int, agents: int, batch: int, steps: int) -> dict:
    """POGEMA's agent-steps per CPU second on one setting, in a child process of ``python``."""
    try:
        out = subprocess.run([python, "-c", POGEMA, str(size), str(agents), str(batch), str(steps)],
                             capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    except OSError as exc:  # no such interpreter
        return {"error": f"cannot run {python} ({exc.strerror})"}
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["failed"])[-1]}
    got = json.loads(out.stdout.strip().splitlines()[-1])
    return {"map_size": size, "agents": agents, "batch": batch, "steps": steps, **got}


def ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def best(runs: list[dict]) -> dict:
    """The fastest of repeated measurements of one row (agent-steps per CPU second)."""
    return max(runs, key=lambda r: r["agent_steps_per_s"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--sizes", type=ints, default=[40, 80], help="comma-separated DHC map sizes (40, 80)")
    ap.add_argument("--agents", type=ints, default=[4, 16, 64], help="comma-separated robot counts")
    ap.add_argument("--batches", type=ints, default=[1, 64], help="comma-separated batch sizes")
    ap.add_argument("--repeat", type=int, default=1, help="measure each row this many times, keep the fastest")
    ap.add_argument("--pogema", nargs="?", const=sys.executable, default=None, metavar="PYTHON",
                    help="also time POGEMA at 40x40/64 (PYTHON: its environment; default this one)")  # fmt: skip
    args = ap.parse_args()
    K = max(args.repeat, 1)
    settings = [(s, a, b) for s in args.sizes for a in args.agents for b in args.batches]
    rows = [best([bench(s, a, b, args.steps) for _ in range(K)]) for s, a, b in settings]
    pogema = None
    if args.pogema:
        batch = max(args.batches)
        theirs, ours = [], []
        for _ in range(K):  # alternated, so that both sides see the same machine
            theirs.append(bench_pogema(args.pogema, 40, 64, batch, args.steps))
            ours.append(bench(40, 64, batch, args.steps))
            if "error" in theirs[-1]:
                break
        pogema = theirs[-1] if "error" in theirs[-1] else best(theirs)
        ours = best(ours)
        if "error" in pogema:
            print(f"POGEMA comparison skipped: {pogema['error']}", file=sys.stderr)
        else:
            pogema["ours_agent_steps_per_s"] = ours["agent_steps_per_s"]
            pogema["ratio"] = ours["agent_steps_per_s"] / pogema["agent_steps_per_s"]
    if args.json:
        print(json.dumps(rows if pogema is None else {"rows": rows, "pogema": pogema}, indent=1))
        return
    print("# per CPU second of this process (one core); wall-clock rate alongside")
    print(
        f"{'map':>6} {'agents':>6} {'batch':>5} {'agent-steps/s':>14} {'env-steps/s':>12} {'(wall)':>12} {'reset s':>8}"
    )
    for r in rows:
        print(
            f"{r['map_size']:>4}^2 {r['agents']:>6} {r['batch']:>5} {r['agent_steps_per_s']:>14,.0f} "
            f"{r['env_steps_per_s']:>12,.0f} {r['wall_agent_steps_per_s']:>12,.0f} {r['reset_s']:>8.3f}"
        )
    if pogema and "error" not in pogema:
        print(
            f"POGEMA 40x40/64 batch {pogema['batch']}: {pogema['agent_steps_per_s']:,.0f} agent-steps/s (CPU); "
            f"ours {pogema['ours_agent_steps_per_s']:,.0f} = {pogema['ratio']:.1f}x"
        )


if __name__ == "__main__":
    main()
