"""From per-case records to the benchmark table: DIR/report.json and DIR/report.md.

Per setting (map size x team size) and run:
- ``success_rate``: fraction of cases solved within the step limit;
- ``avg_steps_success``: mean steps over solved cases only (TIRL Table III's definition);
- ``avg_steps_all``: mean steps with every failure counted at the step limit (DHC's definition);
- ``avg_soc_success``: mean sum of costs over solved cases;
- ``bounces_per_case``: mean number of refused moves (agent-steps) per case;
- ``wall_s``: worker seconds spent on the setting (batched policies: the batch's elapsed time;
  planners: the sum of their per-case times), over all seeds; ``cpu_s`` likewise in CPU seconds
  of the worker process (not inflated by other jobs on a shared machine; report.md shows it per case);
- added fields: ``limit`` (steps), ``ends`` (how many cases ended how, see records.py), and for a
  seeded (stochastic) run ``seeds``, ``per_seed`` (the same fields per seed) and ``<metric>_std``
  (sample standard deviation over seeds; None with one seed); the metrics are then the means over
  seeds (a mean over successes skips seeds without any).
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from pathlib import Path

from ..atomic import write_text_atomic
from ..errors import InputError
from ..json_config import read_json
from .paper import paper_solvers, paper_steps, table3
from .records import ENDS, CaseRecord, sort_key

METRICS = ("success_rate", "avg_steps_success", "avg_steps_all", "avg_soc_success", "bounces_per_case")
REPORT = "report.json"
MARKDOWN = "report.md"


def _mean(xs) -> float | None:
    xs = [x for x in xs if x is not None]
    return round(sum(xs) / len(xs), 4) if xs else None


def _std(xs) -> float | None:
    xs = [x for x in xs if x is not None]
    if len(xs) < 2:
        return None
    m = sum(xs) / len(xs)
    return round(math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)), 4)


def case_stats(recs: list[CaseRecord]) -> dict:
    """The metrics of one group of cases (one setting, run and seed)."""
    ok = [r for r in recs if r.success]
    ends = {e: n for e in ENDS if (n := sum(r.end == e for r in recs))}
    return {
        "cases": len(recs),
        "success_rate": round(len(ok) / len(recs), 4),
        "avg_steps_success": _mean(r.steps for r in ok),
        "avg_steps_all": _mean(r.steps for r in recs),
        "avg_soc_success": _mean(r.soc for r in ok),
        "bounces_per_case": _mean(r.bounces for r in recs),
        "limit": max(r.limit for r in recs),
        "ends": ends,
    }


def _setting_order(key) -> tuple:
    ms, n = key
    return ((0, ms) if isinstance(ms, int) else (1, str(ms)), n)


def run_rows(recs: list[CaseRecord], timings: list[dict], run: str) -> list[dict]:
    """The result rows of one run: one per setting, seeds folded into mean / std / per_seed."""
    by_setting: dict[tuple, dict] = defaultdict(lambda: defaultdict(list))
    for r in recs:
        if r.run == run:
            by_setting[(r.map_size, r.agents)][r.seed].append(r)
    wall: dict[tuple, float] = defaultdict(float)
    cpu: dict[tuple, float] = defaultdict(float)
    for t in timings:
        if t["run"] == run:
            wall[(t["map_size"], t["agents"], t["seed"])] += t["wall_s"]
            cpu[(t["map_size"], t["agents"], t["seed"])] += t.get("cpu_s", t["wall_s"])
    rows = []
    for key in sorted(by_setting, key=_setting_order):
        ms, n = key
        seeds = by_setting[key]
        per = []
        for seed in sorted(seeds, key=lambda s: -1 if s is None else s):
            st = case_stats(seeds[seed])
            per.append(
                {"seed": seed, **st, "wall_s": round(wall[(ms, n, seed)], 3), "cpu_s": round(cpu[(ms, n, seed)], 3)}
            )
        if len(per) == 1 and per[0]["seed"] is None:
            row = {"map_size": ms, "agents": n, **{k: v for k, v in per[0].items() if k != "seed"}}
        else:
            row = {"map_size": ms, "agents": n, "cases": per[0]["cases"]}
            for m in METRICS:
                row[m] = _mean(p[m] for p in per)
            row["wall_s"] = round(sum(p["wall_s"] for p in per), 3)
            row["cpu_s"] = round(sum(p["cpu_s"] for p in per), 3)
            row["limit"] = per[0]["limit"]
            ends: dict[str, int] = defaultdict(int)
            for p in per:
                for e, c in p["ends"].items():
                    ends[e] += c
            row["ends"] = dict(ends)
            row["seeds"] = [p["seed"] for p in per]
            for m in METRICS:
                row[f"{m}_std"] = _std(p[m] for p in per)
            row["per_seed"] = per
        rows.append(row)
    return rows


def build_report(config: dict, records, timings: list[dict]) -> dict:
    """report.json's content from the run's config and its journal."""
    recs = sorted(records, key=sort_key)
    report = {
        "solver": config["solver"],
        "suite": config["suite"],
        "results": run_rows(recs, timings, "main"),
    }
    if any(r.run == "greedy" for r in recs):
        report["greedy_results"] = run_rows(recs, timings, "greedy")
    report["config"] = config
    report["cases"] = [{k: v for k, v in r.to_json().items() if k != "kind"} for r in recs]
    return report


def write_report(report: dict, out: str | os.PathLike) -> Path:
    out = Path(out)
    write_text_atomic(out / REPORT, json.dumps(report, indent=1) + "\n")
    write_text_atomic(out / MARKDOWN, markdown(report))
    return out / REPORT


def load_report(directory: str | os.PathLike) -> dict:
    p = Path(directory)
    p = p / REPORT if p.is_dir() else p
    d = read_json(p, "report", missing=f"no such file (run tirl-phys eval --out {p.parent} first)")
    if not isinstance(d, dict) or not {"solver", "suite", "results"} <= set(d):
        raise InputError(f"{p}: not an evaluation report (needs solver, suite and results)")
    return d


# ---------------------------------------------------------------------------------------- markdown
def fmt(row: dict, metric: str, digits: int) -> str:
    v = row.get(metric)
    if v is None:
        return "-"
    s = f"{v:.{digits}f}"
    sd = row.get(f"{metric}_std")
    return f"{s} ± {sd:.{digits}f}" if sd is not None else s


def _is_dhc(report: dict) -> bool:
    return report.get("suite") == "dhc"


def table(rows: list[dict], with_paper: bool) -> list[str]:
    head = [
        "map",
        "agents",
        "cases",
        "success",
        "avg steps (solved)",
        "avg steps (all)",
        "avg SOC (solved)",
        "bounces / case",
        "wall s",
        "CPU ms / case",
    ]
    solvers = paper_solvers() if with_paper else []
    head += [f"{s} steps (paper)" for s in solvers]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ms = r["map_size"]
        cells = [
            f"{ms}x{ms}" if isinstance(ms, int) else str(ms),
            str(r["agents"]),
            str(r["cases"]),
            fmt(r, "success_rate", 3),
            fmt(r, "avg_steps_success", 2),
            fmt(r, "avg_steps_all", 2),
            fmt(r, "avg_soc_success", 1),
            fmt(r, "bounces_per_case", 1),
            f"{r['wall_s']:.1f}",
            f"{1000.0 * r['cpu_s'] / r['cases']:.1f}" if r.get("cpu_s") is not None and r.get("cases") else "-",
        ]
        paper = paper_steps(ms, r["agents"]) if with_paper else {}
        cells += [f"{paper[s]:.2f}" if s in paper else "-" for s in solvers]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _ends_line(rows: list[dict]) -> list[str]:
    ends: dict[str, int] = defaultdict(int)
    for r in rows:
        for e, c in r.get("ends", {}).items():
            ends[e] += c
    return ["", "Episodes ended: " + ", ".join(f"{e} {c}" for e, c in ends.items()) + "."] if ends else []


def markdown(report: dict) -> str:
    cfg = report.get("config", {})
    with_paper = _is_dhc(report)
    out = [f"# Evaluation: {report['solver']} on {report['suite']}", ""]
    seeds = cfg.get("seeds")
    if seeds and len(seeds) > 1:
        out.append(
            f"Sampled execution over {len(seeds)} seeds {seeds}: each value is the mean over seeds, ± the sample "
            "standard deviation over seeds."
        )
    elif seeds:
        out.append(f"Sampled execution, seed {seeds[0]} (pass --seeds K for the mean and spread over K seeds).")
    limits = sorted({r["limit"] for r in report["results"]})
    out.append(
        f"Step limit: {', '.join(map(str, limits))} steps.  "
        "'avg steps (solved)' averages solved cases only (TIRL Table III's definition); "
        "'avg steps (all)' counts every failure at the step limit (DHC's definition)."
    )
    out += ["", "## Results", ""]
    out += table(report["results"], with_paper)
    out += _ends_line(report["results"])
    if report.get("greedy_results"):
        out += ["", "## Deterministic execution (argmax actions / first-move tie-break, no sampling)", ""]
        out += table(report["greedy_results"], with_paper)
        out += _ends_line(report["greedy_results"])
    if any(r.get("ends", {}).get("repeat") for r in report["results"] + report.get("greedy_results", [])):
        out.append(
            "'repeat': a deterministic policy revisited a joint state (all positions and previous actions), "
            "so it could never succeed; stopped there and counted as a failure at the step limit."
        )
    if with_paper:
        t = table3()
        out += [
            "",
            "## The paper's figures",
            "",
            f"Paper columns: {t['metric']}, from {t['source']}.",
            f"{t['success_rates']}.",
            f"Benchmark: {t['benchmark']}.",
        ]
    return "\n".join(out) + "\n"


TIMING_FIELDS = ("wall_s", "cpu_s")


def without_timing(obj):
    """A report (or part of one) without elapsed and CPU times: all that a resumed, parallel or Ray run
    of the same evaluation may change, so two such reports compare equal."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if k not in TIMING_FIELDS}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj
