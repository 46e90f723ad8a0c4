"""``--safety`` and ``--obstacles`` (simulate, validate, reproduce): the safety layer of issue 21 (docs/safety.md)."""

from __future__ import annotations

SAFETY_HELP = (
    "the robots' safety layer (tirl_phys.physics.safety: safety scanner, protective / warning fields, "
    "following-error, slip and localisation watchdogs, delay-aware control, odometry calibration): on or off "
    "(today's executor, bit for bit).  Default: on for --executor adg, off for the executors that cannot "
    "delay one robot (lockstep, orca)"
)


def add_safety_options(p, obstacles: bool = True) -> None:
    """``--safety on|off`` and (``obstacles``) ``--obstacles FILE``."""
    p.add_argument("--safety", choices=("on", "off"), default=None, help=SAFETY_HELP)
    if obstacles:
        p.add_argument(
            "--obstacles",
            metavar="FILE",
            default=None,
            help="unplanned obstacles (pallets, persons) dropped into free cells during the run: a JSON file "
            '{"drops": [{"kind": "pallet", "cell": [r, c], "time": s}], "random": K, "time": [lo, hi]} '
            "(tirl_phys.physics.obstacles); the planner and the grid reference never see them",
        )


def safety_mode(args, executor: str) -> str:
    """The mode ``--safety`` asks for, with its default resolved for ``executor``."""
    from ..physics.safety import default_mode  # lazy: the safety layer imports MuJoCo, validate runs without it

    return args.safety if getattr(args, "safety", None) else default_mode(executor)


def obstacle_spec(args):
    """The ObstacleSpec of ``--obstacles`` (None without it); InputError naming the file."""
    path = getattr(args, "obstacles", None)
    if not path:
        return None
    from ..physics.obstacles import ObstacleSpec  # lazy: imports MuJoCo, only needed with --obstacles

    return ObstacleSpec.load(path)
