"""``validate``'s report: the primary executor decides the exit status and worst/, the makespan inflation is
over finished runs only, the tables and the header speak mm; ``simulate``'s fleet default and real-time factor."""

from __future__ import annotations

import json

import numpy as np
from conftest import run_cli

from tirl_phys.baselines import GreedyPolicy
from tirl_phys.cli import build_parser
from tirl_phys.physics.campaign import Case, Job, campaign_ok, inflation, report_markdown, summarise, worst_run
from tirl_phys.physics.executors import make_executor
from tirl_phys.physics.fleet import preset
from tirl_phys.physics.margins import Thresholds
from tirl_phys.scenario import Scenario, parse_grid


def _rec(executor, seed, verdict="CLEAN", success=True, makespan=10.0, failure="", ideal=False, clearance=0.2):
    return {"case": "c", "executor": executor, "fleet": "realistic", "seed": seed, "ideal": ideal, "verdict": verdict,
            "success": success, "min_clearance": clearance, "min_obstacle_clearance": 0.3,
            "max_tracking_error": 0.01, "makespan_s": makespan, "ideal_makespan_s": 8.0, "unsettled_steps": 0,
            "contacts": 0, "broken_thresholds": [], "faults": [], "steps": 5, "failure": failure,
            "merge_time_saved_s": None, "cpu_s": 1.0, "wall_s": 1.0}  # fmt: skip


RECORDS = [
    _rec("adg", 0, ideal=True, makespan=8.0),
    _rec("adg", 0, makespan=10.0),
    _rec("adg", 1, makespan=12.0, clearance=0.1),
    _rec("lockstep", 0, ideal=True, makespan=8.0),
    _rec("lockstep", 0, verdict="COLLISION", clearance=-0.01),
    _rec("lockstep", 1, verdict="MARGIN", success=False, makespan=30.0, failure="deadlock: robot 0 ..."),
]


def test_only_the_primary_executor_decides_the_exit_status_and_the_worst_run():
    case = Case("c", Scenario(parse_grid([".."]), [[0, 0]], [[0, 1]], 0.5, "c"))
    jobs = [Job(case, r["executor"], r["seed"], preset("realistic"), ideal=r["ideal"]) for r in RECORDS]
    assert campaign_ok(RECORDS, "adg") and not campaign_ok(RECORDS, "lockstep")
    job, worst = worst_run(jobs, RECORDS, "adg")
    assert job.executor == worst["executor"] == "adg" and worst["seed"] == 1  # the comparison's collision is not it
    assert worst_run(jobs, RECORDS, "lockstep")[1]["verdict"] == "COLLISION"


def test_makespan_inflation_is_over_finished_runs_and_stopped_runs_are_counted_apart():
    assert inflation(RECORDS[1]) == 10.0 / 8.0 and inflation(RECORDS[5]) is None
    s = summarise(RECORDS)
    assert list(s) == ["adg", "lockstep"]  # the order asked: the primary one first
    assert s["adg"]["makespan_inflation"]["mean"] == np.mean([10 / 8, 12 / 8]) and s["adg"]["stopped"] == 0
    lock = s["lockstep"]
    assert lock["makespan_inflation"]["mean"] == 1.25 and lock["makespan_inflation"]["runs"] == 1  # not 30 / 8
    assert lock["stopped"] == 1 and lock["unfinished"] == 0


def test_report_speaks_mm_in_the_header_and_the_tables():
    config = {"source": "solver odrmstar", "fleet": "realistic", "runs": 2, "cases": ["c"], "seed": 0,
              "executors": ["adg", "lockstep"], "thresholds": Thresholds().to_dict()}  # fmt: skip
    md = report_markdown(config, summarise(RECORDS), RECORDS[2])
    header = next(line for line in md.splitlines() if line.startswith("- thresholds:"))
    assert f"min_clearance {Thresholds().min_clearance * 1000:.1f} mm" in header and "max_tilt 5.0 deg" in header
    assert "0.01" not in header and " rad" not in header
    assert "primary executor (the exit status and worst/): adg; compared with: lockstep" in md
    assert "min clearance mm" in md and "| stopped |" in md


def _option_help(command: str, option: str) -> str:
    sub = next(a for a in build_parser(command)._actions if a.dest == "command").choices[command]
    return next(a for a in sub._actions if option in a.option_strings).help


def test_fleet_defaults_are_stated_in_the_help():
    assert "default realistic" in _option_help("validate", "--fleet")
    for command in ("simulate", "reproduce"):
        assert "default ideal" in _option_help(command, "--fleet") and "realistic" in _option_help(command, "--fleet")


def test_the_progress_bar_counts_the_run_not_the_step_limit():
    sc = Scenario(parse_grid(["....."]), [[0, 0]], [[0, 3]], 0.5, "bar")
    for kind in ("lockstep", "adg"):
        ex = make_executor(kind, sc)
        trace = ex.run_policy(GreedyPolicy(tie_break="first"), seed=0, progress=True)
        assert trace.success and trace.info["max_steps"] == 256
        assert ex._bar.n == ex._bar.total == trace.plan.horizon == 3  # 3/3 at the end, not 3/256


def test_simulate_prints_the_real_time_factor_and_the_fleet(tmp_path, capsys):
    path = tmp_path / "lane.json"
    path.write_text(json.dumps({"grid": ["...."], "starts": [[0, 0]], "goals": [[0, 2]]}))
    code, out, _ = run_cli(capsys, "simulate", path, "--solver", "odrmstar", "--out", tmp_path / "o", "--no-progress")
    assert code == 0
    line = next(line for line in out.splitlines() if "real-time factor" in line)
    assert line.startswith("executor adg, fleet ideal (the default):") and line.endswith("x")
    assert float(line.rsplit(" ", 1)[1][:-1]) > 0
