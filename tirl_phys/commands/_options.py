"""Options shared by commands: video (``reproduce``, ``simulate``), the policy to run (``simulate``, ``audit``),
``--ray`` (``eval``, ``validate``, ``train``, ``demos``)."""

from __future__ import annotations

from .. import policy_loader
from ..baselines import BASELINES
from ..errors import InputError
from ..physics.fleet import resolve
from ..physics.margins import Thresholds
from ..physics.video_limits import check_video_size
from ..shield import ORDERS, SHIELD_NOTE, shielded


def add_video_options(p) -> None:
    p.add_argument("--video-size", default="640x480", metavar="WxH", help="video resolution (default 640x480)")
    p.add_argument(
        "--video-speed",
        type=float,
        default=None,
        metavar="X",
        help="sim seconds per video second (default: real time, sped up so a long run plays in about a minute)",
    )


def video_options(args) -> tuple[tuple[int, int], float | None]:
    """(width, height) and the speed (None: automatic) from the parsed options; InputError naming the option."""
    text = args.video_size
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--video-size must look like 640x480, got {text!r}") from None
    check_video_size(w, h, "--video-size")
    if args.video_speed is not None and not args.video_speed > 0:
        raise InputError(f"--video-speed must be positive, got {args.video_speed}")
    return (w, h), args.video_speed


BASELINE_SOLVERS = tuple(BASELINES)  # the hand-written policies a --solver names


def add_shield_options(p) -> None:
    """--shield / --shield-order (``simulate``, ``reproduce``; ``eval`` has its own copy for policy:PATH)."""
    p.add_argument(
        "--shield",
        choices=("pibt",),
        default=None,
        help="policy runs: Causal PIBT collision shield over the policy's action preferences "
        f"(off by default; {SHIELD_NOTE})",
    )
    p.add_argument(
        "--shield-order",
        choices=ORDERS,
        default="policy",
        help="with --shield: how robots rank their actions (policy: the selected action, then by Q-value)",
    )


def shield_of(args) -> tuple[str | None, str]:
    """(shield or None, order) from the parsed options; InputError where no policy runs."""
    shield = getattr(args, "shield", None)
    order = getattr(args, "shield_order", "policy")
    if shield is None and order != "policy":
        raise InputError("--shield-order needs --shield pibt")
    if shield is not None and not getattr(args, "policy", None) and getattr(args, "solver", None):
        raise InputError(f"--shield needs a learned policy (--policy CKPT), not --solver {args.solver}")
    if shield is not None and getattr(args, "plan", None):
        raise InputError("--shield needs a learned policy (--policy CKPT), not --plan")
    return shield, order


def policy_from_args(args):
    """The PolicyLike named by ``--policy CKPT`` (under ``--shield``) or a baseline ``--solver greedy|random``."""
    shield, order = shield_of(args)
    if getattr(args, "policy", None):
        return shielded(policy_loader.load_policy(args.policy), shield, order)
    if getattr(args, "solver", None) in BASELINE_SOLVERS:
        return BASELINES[args.solver]()
    return None


def add_fleet_options(p, fleet_default: str = "ideal") -> None:
    """``--executor``, ``--fleet``, ``--fleet-seed``, ``--thresholds`` (``simulate``, ``reproduce``)."""
    # lazy: the executors import mujoco; eval, train and demos use this module too
    from ..physics.executors import DEFAULT_EXECUTOR, help_text

    p.add_argument(
        "--executor",
        default=DEFAULT_EXECUTOR,
        help=f"how the robots execute (default {DEFAULT_EXECUTOR}): {help_text()}",
    )
    p.add_argument(
        "--fleet",
        default=fleet_default,
        metavar="PRESET|FILE",
        help=f"fleet model: ideal, realistic, harsh or a JSON file (default {fleet_default}: one run of the nominal "
        "robots; validate, a Monte-Carlo campaign, defaults to realistic)",
    )
    p.add_argument("--fleet-seed", type=int, default=0, help="seed of the fleet's per-robot draws (default 0)")
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")


def fleet_options(args, num_robots: int):
    """(executor name, Fleet, Thresholds) from the parsed options; InputError naming the field."""
    from ..physics.executors import executor_info  # lazy: mujoco, as in add_fleet_options

    executor_info(args.executor, "--executor")  # InputError naming the known executors
    fleet = resolve(args.fleet).sample(num_robots, args.fleet_seed)
    return args.executor, fleet, Thresholds.load(args.thresholds)


def add_ray_option(p, what: str) -> None:
    """``--ray [ADDRESS]`` of every command that spreads work: absent None, bare "" (``ray.init()`` finds or
    starts a cluster), else the cluster's address ("auto", "HOST:PORT", "ray://HOST:PORT")."""
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help=f"spread {what} over a Ray cluster (optional extra 'ray'; same results as local); without ADDRESS "
        "ray.init() finds or starts one",
    )
