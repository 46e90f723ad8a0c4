"""``tirl-phys train``: imitative RL (Double DQN + contrastive imitation of ODrM*) with a committed config."""

from __future__ import annotations

import os

from ..errors import InputError
from ..train import load_config
from ..train.config import available_configs
from ._options import add_ray_option

NAME = "train"
HELP = "train a TIRL policy (Double DQN + supervised contrastive imitation of ODrM*) from a config"


def add_arguments(p) -> None:
    p.add_argument(
        "--config", required=True, help=f"committed config name ({', '.join(available_configs())}) or a JSON file"
    )
    p.add_argument("--out", required=True, help="run folder: checkpoint.pt, metrics.jsonl/csv, plots, policy.pt")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    p.add_argument(
        "--device",
        default="auto",
        choices=("auto", "cpu", "cuda"),
        help="torch device of the updates: auto (cuda when a GPU is available, else cpu; default), cpu or cuda",
    )
    p.add_argument(
        "--network", default=None, help="override the config's network (tirl, tirl_p, tirl_pe, res2, dhc_cnn)"
    )
    p.add_argument("--demos", default=None, help="expert demo folder (default OUT/demos; generated if missing)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes for expert demos and DAgger relabels (default: every core; results do not depend on it)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: the CPUs are shared)")
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    p.add_argument("--updates", type=int, default=None, help="override the config's total updates")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (log files only)")
    add_ray_option(p, "the expert demos and DAgger relabels (instead of --workers processes)")


def run(args) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch  # lazy: torch reads OMP_NUM_THREADS when it is imported, so after the line above

    from ..train import Trainer  # lazy: imports torch, as above

    torch.set_num_threads(max(1, args.threads))
    config = load_config(args.config)
    changes = {}
    if args.network:
        from ..policy import network_names  # lazy: imports torch, as above

        if args.network not in network_names():
            raise InputError(f"unknown network {args.network!r} (known: {', '.join(network_names())})")
        changes["network"] = args.network
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.updates is not None:
        if args.updates < 1:
            raise InputError("--updates must be positive")
        changes["updates"] = args.updates
    if changes:
        config = config.replace(**changes)
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers must be at least 1")
    device = args.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    trainer = Trainer(
        config,
        args.out,
        args.demos,
        device,
        resume=args.resume,
        progress=not args.no_progress,
        ray_address=args.ray,
        workers=args.workers or os.cpu_count() or 1,
    )
    summary = trainer.run()
    final = summary.get("final_validation")
    if final:
        ms = final["mean_success"]
        print(
            f"trained {summary['updates']} updates in {summary['train_seconds']:.0f} s; validation success "
            + ", ".join(f"{k} {v:.2f}" for k, v in ms.items())
            + f"; shipped temperature {final['temperature']:g} -> {os.path.join(args.out, 'policy.pt')}"
        )
    return 0
