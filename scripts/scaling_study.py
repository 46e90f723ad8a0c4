#!/usr/bin/env python
"""Scaling study (issue 18 point 2): validation success and steps against expert samples seen, per training curve.

    python scripts/scaling_study.py --curve "LABEL=RUN_DIR" [--curve ...] [--reference NAME=POLICY.pt ...]
        [--milestones 0.125,0.25,0.5,1,2,4] [--settings 40/32,40/64,80/64] [--cases 24] [--temperature 0.3]
        [--seed 90210] --out policies/curves [--json]

For each run folder (a ``tirl-phys train`` run with ``snapshot_every``) the snapshot nearest each milestone
(millions of samples seen, read from the run's metrics.jsonl) is evaluated on OUR validation cases
(``random_suite(seed + 1000 * side + agents, side, agents, 0.3, cases)``, the cases of
``scripts/validate_policies.py``; never the DHC test set), softmax at ``--temperature``, sampling streams per
case as in ``tirl-phys eval``.  Points already in OUT/scaling.json (same curve, snapshot and settings) are kept,
so the script can be re-run as runs go on.  ``--card DEST.pt=SNAPSHOT.pt`` copies a run snapshot to DEST with a
model card (its run's config, the stream counts at that update, the run's summary, the curve's points).
Writes OUT/scaling.json (a ``points`` list: ``curve``,
``samples_seen``, ``parameters``, per setting success and average steps over successes) and OUT/scaling.png
(success and steps against samples seen, log axis; references as horizontal lines).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]


def _snapshot_points(run: Path, milestones: list[float]) -> list[tuple[int, Path, int]]:
    """(samples seen, snapshot path, update) nearest each milestone (millions), without repeats."""
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines() if ln.strip()]
    seen = {r["update"]: r["samples_seen"] for r in rows if "samples_seen" in r}
    snaps = []
    for p in sorted((run / "snapshots").glob("policy_u*.pt")):
        u = int(p.stem.split("_u")[1])
        if u in seen:
            snaps.append((seen[u], p, u))
    out = []
    for m in milestones:
        target = m * 1e6
        if target <= 0:
            continue
        best = min(snaps, key=lambda s: abs(s[0] - target), default=None)
        if best is not None and abs(best[0] - target) <= 0.2 * target and best not in out:
            out.append(best)
    return out


def evaluate(path: str, settings, cases: int, temperature: float, seed: int) -> dict:
    """{"40/32": {"solved", "cases", "success", "avg_steps"}, ...} of one policy (softmax at ``temperature``)."""
    import dataclasses

    import numpy as np

    from tirl_phys.evaluate.episodes import policy_episodes
    from tirl_phys.generate import random_suite
    from tirl_phys.policy import load

    base = load(path)
    pol = base.with_selection(dataclasses.replace(base.selection, mode="softmax", temperature=temperature))
    res = {}
    for side, n in settings:
        scs = random_suite(seed + 1000 * side + n, side, n, 0.3, cases)
        limit = 256 if side <= 40 else 386
        recs = policy_episodes(scs, range(len(scs)), pol, limit, seed=seed)
        ok = [r for r in recs if r.success]
        res[f"{side}/{n}"] = {
            "solved": len(ok),
            "cases": len(recs),
            "success": round(len(ok) / len(recs), 4),
            "avg_steps": round(float(np.mean([r.steps for r in ok])), 2) if ok else None,
        }
    return res


def plot(result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    from tirl_phys.atomic import atomic_path

    settings = result["settings"]
    fig, axes = plt.subplots(2, len(settings), figsize=(4.2 * len(settings), 6.4), squeeze=False)
    curves = sorted({p["curve"] for p in result["points"]})
    for j, s in enumerate(settings):
        for c in curves:
            pts = sorted((p for p in result["points"] if p["curve"] == c), key=lambda p: p["samples_seen"])
            x = [p["samples_seen"] for p in pts]
            axes[0, j].plot(x, [p["results"][s]["success"] for p in pts], "o-", label=c, ms=4)
            axes[1, j].plot(x, [p["results"][s]["avg_steps"] or float("nan") for p in pts], "o-", label=c, ms=4)
        for k, ref in enumerate(result.get("references", [])):
            ls = ("--", ":", "-.")[k % 3]
            axes[0, j].axhline(ref["results"][s]["success"], color="grey", ls=ls, lw=1, label=ref["name"])
            if ref["results"][s]["avg_steps"] is not None:
                axes[1, j].axhline(ref["results"][s]["avg_steps"], color="grey", ls=ls, lw=1, label=ref["name"])
        side, n = s.split("/")
        axes[0, j].set_title(f"{side}x{side}, {n} robots")
        axes[0, j].set_ylim(-0.02, 1.02)
        axes[0, j].set_ylabel("validation success")
        axes[1, j].set_ylabel("average steps (successes)")
        for i in (0, 1):
            axes[i, j].set_xscale("log")
            axes[i, j].xaxis.set_minor_formatter(NullFormatter())  # decades only: minor labels overlap
            axes[i, j].set_xlabel("expert samples seen")
            axes[i, j].grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"Scaling: own validation set (seed {result['seed']}, {result['cases']} cases per setting, "
        f"softmax T={result['temperature']:g}); never the DHC test set",
        fontsize=9,
    )
    fig.tight_layout()
    with atomic_path(out / "scaling.png", suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    import torch
    from tqdm import tqdm

    from tirl_phys.atomic import write_text_atomic
    from tirl_phys.policy import load

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--curve", action="append", default=[], help="LABEL=RUN_DIR[+N] (repeatable; +N: samples its init had seen)"
    )
    ap.add_argument("--reference", action="append", default=[], help="NAME=POLICY.pt: a horizontal line")
    ap.add_argument("--milestones", default="0.125,0.25,0.5,1,2,4,8,16", help="millions of samples seen")
    ap.add_argument("--settings", default="40/32,40/64,80/64", help="SIDE/AGENTS,...")
    ap.add_argument("--cases", type=int, default=24)
    ap.add_argument("--temperature", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=90210, help="validation seed (own cases; not the DHC set)")
    ap.add_argument(
        "--merge", action="append", default=[], help="another scaling.json whose points (same cases) are taken in"
    )
    ap.add_argument(
        "--card", action="append", default=[], help="DEST.pt=RUN/snapshots/policy_uN.pt: ship a snapshot with a card"
    )
    ap.add_argument("--out", required=True)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    settings = [tuple(int(v) for v in s.split("/")) for s in args.settings.split(",") if s.strip()]
    keys = [f"{s}/{n}" for s, n in settings]
    milestones = [float(v) for v in args.milestones.split(",") if v.strip()]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    old = json.loads((out / "scaling.json").read_text()) if (out / "scaling.json").exists() else {}
    same = all(
        old.get(k) == v for k, v in (("seed", args.seed), ("cases", args.cases), ("temperature", args.temperature))
    )
    cache = {(p["curve"], p["snapshot"]): p for p in old.get("points", [])} if same else {}
    refs_old = {r["policy"]: r for r in old.get("references", [])} if same else {}
    for other in args.merge:  # points measured by another call (e.g. in parallel) on the same cases
        o = json.loads(Path(other).read_text())
        if all(
            o.get(k) == v for k, v in (("seed", args.seed), ("cases", args.cases), ("temperature", args.temperature))
        ):
            cache.update({(p["curve"], p["snapshot"]): p for p in o.get("points", [])})
            refs_old.update({r["policy"]: r for r in o.get("references", [])})
    todo = []
    for spec in args.curve:
        label, run = spec.split("=", 1)
        # RUN+N: the run started from weights that had seen N samples already (init_from), so they count
        run, _, offset = run.partition("+")
        off = int(float(offset)) if offset else 0
        for samples, path, update in _snapshot_points(Path(run), [m - off / 1e6 for m in milestones]):
            todo.append((label, samples + off, path, update))
    points, references = [], []
    t0 = time.process_time()
    bar = tqdm(total=len(todo) + len(args.reference), desc="scaling points", unit="policy")
    for spec in args.reference:
        name, path = spec.split("=", 1)
        r = refs_old.get(path)
        if r is None or any(k not in r["results"] for k in keys):
            r = {
                "name": name,
                "policy": path,
                "results": evaluate(path, settings, args.cases, args.temperature, args.seed),
            }
        references.append(r)
        bar.update(1)
        result = _result(args, keys, list(cache.values()), references, t0)  # saved at once: evaluations are slow
        write_text_atomic(out / "scaling.json", json.dumps(result, indent=1) + "\n")
    for label, samples, path, update in todo:
        p = cache.get((label, str(path)))
        if p is None or any(k not in p["results"] for k in keys):
            pol = load(str(path))
            p = {
                "curve": label,
                "samples_seen": int(samples),
                "update": update,
                "snapshot": str(path),
                "network": pol.net.name,
                "parameters": int(sum(t.numel() for t in pol.net.parameters())),
                "results": evaluate(str(path), settings, args.cases, args.temperature, args.seed),
            }
        points.append(p)
        bar.update(1)
        result = _result(args, keys, points + [q for q in cache.values() if q not in points], references, t0)
        write_text_atomic(out / "scaling.json", json.dumps(result, indent=1) + "\n")
    bar.close()
    # points of curves not named this time stay in the file
    result = _result(args, keys, points + [q for q in cache.values() if q not in points], references, t0)
    write_text_atomic(out / "scaling.json", json.dumps(result, indent=1) + "\n")
    plot(result, out)
    for spec in args.card:
        dest, snap = spec.split("=", 1)
        write_card(Path(dest), Path(snap), result)
    lines = ["| curve | samples seen | parameters | " + " | ".join(keys) + " |", "|---|---|---|" + "---|" * len(keys)]
    for p in sorted(result["points"], key=lambda p: (p["curve"], p["samples_seen"])):
        cells = [_cell(p["results"][k]) for k in keys]
        lines.append(
            f"| {p['curve']} | {p['samples_seen'] / 1e6:.3g}M | {p['parameters']} | " + " | ".join(cells) + " |"
        )
    for r in references:
        lines.append(f"| {r['name']} (reference) | - | - | " + " | ".join(_cell(r["results"][k]) for k in keys) + " |")
    print(json.dumps(result, indent=1) if args.json else "\n".join(lines))
    return 0


def write_card(dest: Path, snapshot: Path, result: dict) -> None:
    """Copy a run snapshot to ``dest`` and write its model card from the run and the scaling points."""
    import shutil

    from tirl_phys.policy import write_model_card

    run = snapshot.parent.parent
    update = int(snapshot.stem.split("_u")[1])
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines() if ln.strip()]
    at = next((r for r in rows if r.get("update") == update and "samples_seen" in r), {})
    # the curve of this snapshot, else the curve of another snapshot of the same run (a snapshot between milestones)
    mine = [p for p in result["points"] if Path(p["snapshot"]) == snapshot]
    mine = mine or [p for p in result["points"] if Path(p["snapshot"]).parent == snapshot.parent]
    curve = mine[0]["curve"] if mine else None
    snap_card = snapshot.with_suffix(".json")
    name = json.loads(snap_card.read_text()).get("training", {}).get("config_name") if snap_card.exists() else None
    cfg_file = ROOT / "tirl_phys" / "train" / "configs" / f"{name}.json"
    cfg = json.loads(cfg_file.read_text()) if name and cfg_file.exists() else None
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else None
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(snapshot, dest)
    keys = ("samples_seen", "stream_blocks", "stream_produced", "stream_produce_cpu_s", "stream_starved_s")
    write_model_card(
        dest,
        training={
            "run": str(run),
            "config_name": name,
            "config": cfg,
            "run_last_logged_update": max((r.get("update", 0) for r in rows), default=0),
            "snapshot_update": update,
            "samples_seen": at.get("samples_seen"),
            "curve": curve,
            "stream_at_snapshot": {k: at[k] for k in keys if k in at},
            "run_summary": summary,
        },
        validation={
            "note": result["note"],
            "seed": result["seed"],
            "cases": result["cases"],
            "temperature": result["temperature"],
            "points": [
                {k: p[k] for k in ("samples_seen", "update", "snapshot", "results")}
                for p in result["points"]
                if p["curve"] == curve
            ],
        },
    )


def _cell(r: dict) -> str:
    return f"{r['solved']}/{r['cases']}" + (f" ({r['avg_steps']:.1f})" if r["avg_steps"] is not None else "")


def _result(args, keys, points, references, t0) -> dict:
    import platform

    return {
        "seed": args.seed,
        "cases": args.cases,
        "temperature": args.temperature,
        "density": 0.3,
        "settings": keys,
        "note": "own validation cases (scripts/validate_policies.py's generator), never the DHC test set",
        "points": sorted(points, key=lambda p: (p["curve"], p["samples_seen"])),
        "references": references,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores shared with other jobs, 1 torch thread",
        "cpu_s_last_call": round(time.process_time() - t0, 1),
    }


if __name__ == "__main__":
    sys.exit(main())
