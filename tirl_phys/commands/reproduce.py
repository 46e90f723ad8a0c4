"""``tirl-phys reproduce``: the paper's three-robot experiment, in MuJoCo, headless, in one command.

The scenario (``trajectories/real3/scenario.json``: 6 columns x 4 rows, three AGVs whose shortest
paths conflict) runs closed loop with the shipped policy on simulated differential-drive AGVs through
:func:`tirl_phys.physics.run.run_physics`, which writes the run folder ``--out`` (default ``out/real3``):
``video.mp4``, ``recording.rrd``, ``audit.json``, ``plan.json``, ``reference.json`` and the trace
(``trace.npz``, ``trace.json``, ``model.xml``).

Exit status: 0 iff every robot reached its goal and the audit is clean; 1 otherwise; 2 on bad
input (a missing policy file, a bad scenario).  ``--solver odrmstar`` executes the expert's plan
instead of the policy (a check of the physics layer that needs no trained policy).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..experts import solve_detailed
from ..experts.solver import solver_choices
from ..physics.run import run_physics, sha256_file, summary
from ..policy_loader import load_policy
from ..resources import REAL3_SCENARIO, SHIPPED_POLICY
from ..scenario import Scenario
from ..shield import shielded
from ._options import add_fleet_options, add_shield_options, add_video_options, fleet_options, shield_of, video_options

NAME = "reproduce"
HELP = (
    "run the three-robot reproduction (trajectories/real3) in physics with the shipped policy: video, recording, audit"
)

# the defaults are shipped with the package (tirl_phys.resources): found from any working directory
DEFAULT_SCENARIO = REAL3_SCENARIO
DEFAULT_POLICY = SHIPPED_POLICY
DEFAULT_OUT = Path("out") / "real3"


def add_arguments(p) -> None:
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help=f"output folder (default {DEFAULT_OUT})")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--policy", metavar="CKPT", help="policy checkpoint (default: the shipped policies/tirl.pt)")
    src.add_argument(
        "--solver",
        choices=solver_choices(),
        help="execute a planner's plan instead of the policy, e.g. odrmstar, the expert (checks the physics layer "
        "without a policy)",
    )
    p.add_argument(
        "--scenario", metavar="FILE", help="scenario file (default: the shipped trajectories/real3/scenario.json)"
    )
    p.add_argument("--no-video", action="store_true", help="skip DIR/video.mp4 (no OpenGL needed)")
    p.add_argument("--no-rerun", action="store_true", help="skip DIR/recording.rrd")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's rng (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="decision-step limit (default: the grid world's, 256)")
    add_video_options(p)
    add_shield_options(p)
    add_fleet_options(p)
    p.add_argument(
        "--safety",
        choices=("on", "off"),
        default="off",
        help="the safety layer (docs/safety.md); default off: the committed reference runs were recorded without "
        "it, and reproduce reproduces them (simulate and validate default to on with --executor adg)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    size, speed = video_options(args)
    if args.max_steps is not None and args.max_steps < 0:
        raise InputError("--max-steps must be >= 0")
    scenario = Scenario.load(Path(args.scenario) if args.scenario else DEFAULT_SCENARIO)
    executor, fleet, thresholds = fleet_options(args, scenario.num_agents)
    policy = plan = None
    shield, order = shield_of(args)
    if args.solver:
        res = solve_detailed(scenario, args.solver)
        if res.plan is None:
            raise InputError(f"{args.solver} found no plan for {scenario.name} ({res.status}: {res.reason})")
        plan, source = res.plan, f"solver {args.solver}"
    else:
        path = Path(args.policy) if args.policy else DEFAULT_POLICY
        if not path.is_file():
            hint = (
                ""
                if args.policy
                else " (the shipped policy; pass --policy CKPT, or --solver odrmstar to run the expert)"
            )
            raise InputError(f"policy file {path} not found{hint}")
        # a decision is one forward pass over 3 observations: extra threads only contend (10x slower
        # on a busy 2-core machine than one thread)
        policy = shielded(load_policy(path, threads=1), shield, order)
        source = f"policy {path} (sha256 {sha256_file(path)[:12]})" + (
            f" + shield {shield} ({order} order)" if shield else ""
        )
    rep = run_physics(
        scenario,
        args.out,
        policy=policy,
        plan=plan,
        seed=args.seed,
        max_steps=args.max_steps,
        video=not args.no_video,
        rerun=not args.no_rerun,
        size=size,
        speed=speed,
        source=source,
        application_id="tirl_phys_reproduce",
        progress=not args.no_progress,
        executor=executor,
        fleet=fleet,
        thresholds=thresholds,
        safety=args.safety,
    )
    print(summary(rep))
    return 0 if rep.ok else 1
