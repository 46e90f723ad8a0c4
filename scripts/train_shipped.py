#!/usr/bin/env python
"""Train the shipped policies (tirl, tirl_pe, res2) with one committed config, then copy them into policies/.

    python scripts/train_shipped.py launch  [--config session] [--runs runs]   # demos, then 3 background trainings
    python scripts/train_shipped.py status  [--runs runs]                        # where each run stands
    python scripts/train_shipped.py collect [--config session] [--runs runs]     # policies/*.pt + cards + curves
    python scripts/train_shipped.py card --network tirl --eval runs/eval_tirl   # DHC results into the card

``launch`` generates the config's ODrM* demos once (shared by the three runs), then starts
``tirl-phys train`` for each network in the background (nohup, one torch thread each, logs
in RUNS/<config>_<network>.log).  Rerunning ``launch`` resumes interrupted runs (--resume).
``collect`` copies each finished run's policy.pt and model card to policies/<network>.pt/.json,
its curves to policies/curves/, and adds the training command to the card.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

NETWORKS = ("tirl", "tirl_pe", "res2")
ROOT = Path(__file__).resolve().parents[1]


def _cmd(config: str, net: str, runs: Path, resume: bool) -> list[str]:
    out = runs / f"{config}_{net}"
    cmd = ["tirl-phys", "train", "--config", config, "--network", net, "--out", str(out)]
    cmd += ["--demos", str(runs / f"demos_{config}"), "--threads", "1", "--no-progress"]
    return cmd + (["--resume"] if resume else [])


def launch(args) -> int:
    runs = Path(args.runs)
    runs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    subprocess.run(
        ["tirl-phys", "demos", "--config", args.config, "--out", str(runs / f"demos_{args.config}")], check=True
    )
    for net in args.networks:
        out = runs / f"{args.config}_{net}"
        resume = (out / "checkpoint.pt").exists()
        if (out / "policy.pt").exists():
            print(f"{net}: already finished ({out / 'policy.pt'})")
            continue
        log = open(runs / f"{args.config}_{net}.log", "a")
        p = subprocess.Popen(
            _cmd(args.config, net, runs, resume), stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        print(f"{net}: pid {p.pid}{' (resumed)' if resume else ''}, log {log.name}")
    return 0


def status(args) -> int:
    runs = Path(args.runs)
    for net in args.networks:
        out = runs / f"{args.config}_{net}"
        m = out / "metrics.jsonl"
        last = [json.loads(x) for x in m.read_text().splitlines()] if m.exists() else []
        train = [r for r in last if "loss" in r]
        val = [r for r in last if "val_greedy" in r]
        t = train[-1] if train else {}
        v = val[-1] if val else {}
        done = "finished" if (out / "policy.pt").exists() else "running/stopped"
        print(
            f"{net:8s} {done:16s} update {t.get('update', 0):5d} stage {t.get('stage', '-')} "
            f"loss {t.get('loss', float('nan')):.3f} acc {t.get('expert_acc', float('nan')):.3f} "
            f"val greedy {v.get('val_greedy', float('nan')):.2f} sampled {v.get('val_sampled', float('nan')):.2f} "
            f"({t.get('train_seconds', 0) / 60:.0f} min)"
        )
    return 0


def collect(args) -> int:
    from tirl_phys.policy import write_model_card

    runs = Path(args.runs)
    dest = ROOT / "policies"
    curves = dest / "curves"
    curves.mkdir(parents=True, exist_ok=True)
    for net in args.networks:
        out = runs / f"{args.config}_{net}"
        if not (out / "policy.pt").exists():
            print(f"{net}: not finished, skipped")
            continue
        shutil.copyfile(out / "policy.pt", dest / f"{net}.pt")
        shutil.copyfile(out / "policy.json", dest / f"{net}.json")
        for name in ("loss.png", "validation.png", "metrics.csv", "validation.csv", "summary.json"):
            if (out / name).exists():
                shutil.copyfile(out / name, curves / f"{net}_{name}")
        cmd = " ".join(_cmd(args.config, net, Path("runs"), False))
        write_model_card(
            dest / f"{net}.pt",
            training_command=f"python scripts/train_shipped.py launch --config {args.config}  # runs: {cmd}",
            curves=[f"curves/{net}_loss.png", f"curves/{net}_validation.png", f"curves/{net}_metrics.csv"],
        )
        print(f"{net}: -> {dest / f'{net}.pt'}")
    return 0


def card(args) -> int:
    """Merge a `tirl-phys eval` report (DIR/report.json) into policies/<network>.json as dhc_eval."""
    from tirl_phys.policy import write_model_card

    if len(args.networks) != 1 or not args.eval:
        raise SystemExit("card needs exactly one --networks NAME and --eval DIR")
    net = args.networks[0]
    rep = json.loads((Path(args.eval) / "report.json").read_text())
    keep = ("map_size", "agents", "cases", "success_rate", "success_rate_std", "avg_steps_success")
    keep += ("avg_steps_success_std", "seeds", "limit", "ends")

    def rows(key):
        return [{k: r[k] for k in keep if k in r} for r in rep.get(key, [])]

    cfg = rep.get("config", {})
    card_path = ROOT / "policies" / f"{net}.json"
    old = json.loads(card_path.read_text()).get("dhc_eval", {}) if card_path.exists() else {}
    merged = {}
    for key, rep_key in (("sampled", "results"), ("greedy", "greedy_results")):
        new_rows = rows(rep_key)
        fresh = {(r["map_size"], r["agents"]) for r in new_rows}
        kept = [r for r in old.get(key, []) if (r["map_size"], r["agents"]) not in fresh]
        merged[key] = sorted(kept + new_rows, key=lambda r: (r["map_size"], r["agents"]))
    sizes = sorted({r["map_size"] for r in merged["sampled"]})
    cases = sorted({r["cases"] for r in merged["sampled"]})
    write_model_card(
        ROOT / "policies" / f"{net}.pt",
        dhc_eval={
            "command": f"tirl-phys eval --solver policy:policies/{net}.pt --sizes SIZE --cases {cases[0]} --out DIR "
            f"(run for sizes {sizes})",
            "config": {k: v for k, v in cfg.items() if k in ("suite", "seeds", "max_steps", "selection")},
            "note": f"DHC test suite, the first {'/'.join(map(str, cases))} cases of each setting; "
            "one sampling seed; never used for training or tuning",
            **merged,
        },
    )
    print(f"{net}: dhc_eval merged from {args.eval}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("launch", "status", "collect", "card"))
    ap.add_argument("--eval", default=None, help="card: a `tirl-phys eval` output folder")
    ap.add_argument("--config", default="session")
    ap.add_argument("--runs", default=str(ROOT / "runs"))
    ap.add_argument(
        "--networks",
        nargs="+",
        default=list(NETWORKS),
        help=f"subset of {', '.join(NETWORKS)}; card: any policies/NAME.pt",
    )
    args = ap.parse_args(argv)
    return {"launch": launch, "status": status, "collect": collect, "card": card}[args.action](args)


if __name__ == "__main__":
    sys.exit(main())
