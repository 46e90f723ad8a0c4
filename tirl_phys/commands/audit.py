"""``tirl-phys audit DIR``: re-check a saved physics run (reload the trace, run the audit again).

The reference is DIR/reference.json (saved by ``simulate``); with ``--policy``/``--solver greedy|random``
the grid rollout is recomputed instead, with the run's seed and step limit.  Prints the verdict;
exit 0 only when every robot reached its goal and the verdict is CLEAN (1 when not, 2 on bad input).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..atomic import write_text_atomic
from ..errors import InputError
from ..physics.audit import audit
from ..physics.executors import grid_reference
from ..physics.margins import Thresholds
from ..physics.trace import PhysicsTrace
from ..plan import Plan
from ._options import policy_from_args

NAME = "audit"
HELP = "re-audit a saved physics run (DIR from 'tirl-phys simulate'); exit 0 only when goals reached and CLEAN"


def add_arguments(p) -> None:
    p.add_argument("dir", help="run folder written by 'tirl-phys simulate'")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--policy", metavar="CKPT", help="recompute the grid reference with this policy checkpoint")
    src.add_argument("--solver", choices=("greedy", "random"), help="recompute the grid reference with a baseline")
    p.add_argument("--json", action="store_true", help="print the full audit as JSON instead of the verdict")
    p.add_argument("--write", action="store_true", help="rewrite DIR/audit.json with the new audit")
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")


def run(args) -> int:
    d = Path(args.dir)
    if not d.is_dir():
        raise InputError(f"{d}: no such run folder")
    trace = PhysicsTrace.load(d)
    policy = policy_from_args(args) if (args.policy or args.solver) else None
    if policy is not None:
        if trace.mode != "policy":
            raise InputError(f"{d}: a plan run has no policy reference; drop --policy/--solver")
        seed, max_steps = trace.info.get("seed"), trace.info.get("max_steps")
        if seed is None or max_steps is None:
            raise InputError(f"{d}/trace.json: the run's seed and max_steps are not recorded")
        reference = grid_reference(trace.scenario, policy, seed, max_steps)
    elif (d / "reference.json").is_file():
        reference = Plan.load(d / "reference.json")
    else:
        reference = None

    result = audit(trace, reference, Thresholds.load(args.thresholds))
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
    else:
        print(result.verdict())
        saved = d / "audit.json"
        if saved.is_file():
            try:
                before = json.loads(saved.read_text()).get("clean")
            except json.JSONDecodeError:
                before = None
            if before is not None and before != result.clean:
                print(f"note: {saved} says clean={before}, the re-audit says clean={result.clean}")
    if args.write:
        write_text_atomic(d / "audit.json", json.dumps(result.to_dict(), indent=1) + "\n")
    return 0 if result.ok else 1
