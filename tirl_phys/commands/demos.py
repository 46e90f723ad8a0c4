"""``tirl-phys demos``: generate the expert demonstrations (ODrM*) of a training config, resumably."""

from __future__ import annotations

from ..errors import InputError
from ..train import generate_demos, load_config
from ..train.config import available_configs
from ._options import add_ray_option

NAME = "demos"
HELP = (
    "write training data: expert demonstrations (plans of a config's curriculum instances by its demo_expert, "
    "ODrM* by default) as .npz shards, resumable (demo, singular, is the grid-world showcase)"
)


def add_arguments(p) -> None:
    p.add_argument(
        "--config", required=True, help=f"committed config name ({', '.join(available_configs())}) or a JSON file"
    )
    p.add_argument("--out", required=True, help="demo folder (shards + index.json); rerun to resume")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the config's)")
    add_ray_option(p, "the instances (instead of --workers processes)")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    config = load_config(args.config)
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers must be at least 1")
    index = generate_demos(config, args.out, workers=args.workers, progress=not args.no_progress, ray_address=args.ray)
    for s, c in enumerate(index["stages"]):
        st = config.stages[s]
        print(
            f"stage {s} (sides {st.sides[0]}-{st.sides[1]}, agents {st.agents[0]}-{st.agents[1]}): "
            f"{c['solved']} solved, {c['timeout']} timed out, {c['no_solution']} without solution, "
            f"{c['unplaceable']} unplaceable, {c['invalid'] + c['error']} failed; {c['samples']} agent-steps"
        )
    return 0
