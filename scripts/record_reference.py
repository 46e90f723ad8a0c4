"""Record the reference trajectories of the three-robot reproduction into trajectories/real3/.

    python scripts/record_reference.py                      # the shipped policy, policies/tirl.pt
    python scripts/record_reference.py --policy CKPT [--seed 0]
    python scripts/record_reference.py --solver odrmstar    # the expert's plan (no trained policy needed)
    python scripts/record_reference.py --check              # compare a fresh run, write nothing

Writes plan.json (executed cells), poses.csv (every trace sample), meta.json (how it was made:
policy path + sha256 or solver, seed, executor settings, tolerances, versions, figures) and
audit.json.  tests/test_reproduce_reference.py re-runs exactly this and compares.  A policy
reference is only recorded from a run that reached every goal with a clean audit (override with
--allow-failure, e.g. to pin a failure under investigation).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tirl_phys.atomic import write_text_atomic  # noqa: E402
from tirl_phys.errors import InputError  # noqa: E402
from tirl_phys.physics.executors import DEFAULT_EXECUTOR, EXECUTORS  # noqa: E402
from tirl_phys.physics.reference import Reference, reference_meta  # noqa: E402
from tirl_phys.physics.run import run_physics, summary  # noqa: E402
from tirl_phys.resources import REAL3_DIR, REAL3_SCENARIO, SHIPPED_POLICY, data_root  # noqa: E402
from tirl_phys.scenario import Scenario  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--policy", default=None, help="policy checkpoint (default: the shipped policies/tirl.pt)")
    src.add_argument("--solver", choices=("odrmstar",), help="record the expert plan's execution instead")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(REAL3_DIR), help="reference folder (default trajectories/real3)")
    ap.add_argument("--check", action="store_true", help="compare a fresh run with the stored reference only")
    ap.add_argument(
        "--executor", choices=EXECUTORS, default=DEFAULT_EXECUTOR, help=f"executor (default {DEFAULT_EXECUTOR})"
    )
    ap.add_argument("--allow-failure", action="store_true", help="record even when the run fails or is not clean")
    args = ap.parse_args()
    try:
        return record(args)
    except InputError as exc:
        print(f"record_reference: error: {exc}", file=sys.stderr)
        return 2


def record(args) -> int:
    import tempfile

    scenario = Scenario.load(REAL3_SCENARIO)
    out = Path(args.out)
    if args.check:
        ref = Reference.load(out)
        args.solver = ref.meta["solver"] if ref.meta["mode"] == "plan" else None
        args.policy = None if args.solver else str(data_root() / ref.meta["policy"]["path"])
        args.seed = int(ref.meta["seed"])
        args.executor = ref.meta.get("executor_kind", "lockstep")  # references before issue 11 were lockstep
    with tempfile.TemporaryDirectory() as tmp:
        if args.solver:
            from tirl_phys.plan import Plan

            # the stored plan is re-executed on --check, so an improved expert cannot move the reference
            stored = out / "plan.json"
            if args.check:
                plan = Plan.load(stored)
            else:
                from tirl_phys.experts import solve_detailed

                res = solve_detailed(scenario, args.solver)
                if res.plan is None:
                    raise InputError(f"{args.solver} found no plan ({res.status}: {res.reason})")
                plan = res.plan
            rep = run_physics(
                scenario, tmp, plan=plan, video=False, rerun=False, source=f"solver {args.solver}",
                executor=args.executor,
            )  # fmt: skip
            meta = reference_meta(rep, mode="plan", seed=args.seed, solver=args.solver)
        else:
            from tirl_phys.policy import load

            path = Path(args.policy) if args.policy else SHIPPED_POLICY
            if not path.is_file():
                raise InputError(f"policy file {path} not found")
            rep = run_physics(
                scenario, tmp, policy=load(path), seed=args.seed, video=False, rerun=False, source=f"policy {path}",
                executor=args.executor,
            )  # fmt: skip
            meta = reference_meta(rep, mode="policy", seed=args.seed, policy=str(path))
        print(summary(rep))
        if args.check:
            problems = Reference.load(out).compare(rep.trace)
            for p in problems:
                print(f"DIFFERS: {p}")
            print("reproduces the reference" if not problems else f"{len(problems)} difference(s)")
            return 0 if not problems else 1
        if not rep.ok and not args.allow_failure:
            print("not recorded: the run failed or its audit is not clean (use --allow-failure)", file=sys.stderr)
            return 1
        Reference.from_trace(rep.trace, meta).save(out)
        write_text_atomic(out / "audit.json", json.dumps(rep.audit.to_dict(), indent=1) + "\n")
    print(f"recorded {out}/ (plan.json, poses.csv, meta.json, audit.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
