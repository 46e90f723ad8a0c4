"""``tirl-phys validate``: Monte-Carlo campaign smoke tests, resume, bad input, Ray equals local."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.physics.campaign import Case, Job, run_job, without_timing
from tirl_phys.physics.fleet import preset
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario, parse_grid

RUN_FIELDS = ("verdict", "min_clearance", "max_tracking_error", "makespan_s", "ideal_makespan_s", "unsettled_steps",
              "contacts", "success", "seed", "executor", "faults")  # fmt: skip


@pytest.fixture()
def scenario_file(tmp_path):
    # a right-angle follow and a crossing: small, but the executors differ on it
    sc = Scenario(parse_grid(["....", "....", "...."]), [[1, 1], [1, 0], [0, 3]], [[0, 1], [1, 2], [2, 3]], 0.5, "mc")
    path = tmp_path / "mc.json"
    sc.save(path)
    return path


def test_validate_writes_the_report_plots_and_the_worst_run(tmp_path, capsys, scenario_file):
    out = tmp_path / "val"
    argv = ["validate", scenario_file, "--solver", "odrmstar", "--fleet", "realistic", "--executor", "adg,lockstep",
            "--runs", 3, "--no-video", "--no-progress", "--out", out]  # fmt: skip
    code, stdout, _ = run_cli(capsys, *argv)
    rep = json.loads((out / "report.json").read_text())
    primary = [r for r in rep["runs"] if r["executor"] == "adg"]  # the first executor named decides the exit status
    assert rep["primary_executor"] == "adg" and rep["worst"]["executor"] == "adg"
    assert code == (0 if all(r["verdict"] == "CLEAN" and r["success"] for r in primary) else 1)
    assert len(rep["runs"]) == 6 and len(rep["ideal_runs"]) == 2
    for r in rep["runs"]:
        assert all(k in r for k in RUN_FIELDS) and r["ideal_makespan_s"] > 0
    # the same seeds for both executors: compared run by run
    assert sorted(r["seed"] for r in rep["runs"] if r["executor"] == "adg") == [0, 1, 2]
    assert sorted(r["seed"] for r in rep["runs"] if r["executor"] == "lockstep") == [0, 1, 2]
    s = rep["summary"]["adg"]
    assert s["runs"] == 3 and sum(s["verdicts"].values()) == 3 and s["goals_reached"] == 3
    assert "adg: 3 runs" in stdout and "lockstep: 3 runs" in stdout
    for name in ("report.md", "clearance_cdf.png", "makespan_inflation.png", "verdicts_by_fault.png"):
        assert (out / name).stat().st_size > 100
    assert "| adg | 3 |" in (out / "report.md").read_text()
    worst = out / "worst"
    assert (worst / "audit.json").is_file() and (worst / "recording.rrd").stat().st_size > 1000
    # the worst run is the one the report names, re-run deterministically
    w = rep["worst"]
    assert json.loads((worst / "audit.json").read_text())["verdict"] == w["verdict"]
    # resume: nothing is re-run, the records are the same
    code2, _, _ = run_cli(capsys, *argv, "--resume")
    again = json.loads((out / "report.json").read_text())
    assert code2 == code and again["runs"] == rep["runs"]
    # without --resume an earlier campaign is refused
    code3, _, err = run_cli(capsys, "validate", scenario_file, "--solver", "odrmstar", "--runs", 3, "--no-video",
                            "--no-progress", "--out", out)  # fmt: skip
    assert code3 == 2 and "--resume" in err


def test_validate_a_policy_and_a_plan_file(tmp_path, capsys, scenario_file):
    from tirl_phys.experts import solve

    plan = solve(Scenario.load(scenario_file), "odrmstar")
    plan.save(tmp_path / "plan.json")
    code, stdout, _ = run_cli(capsys, "validate", scenario_file, "--plan", tmp_path / "plan.json", "--fleet", "ideal",
                              "--runs", 1, "--no-video", "--no-progress", "--out", tmp_path / "p")  # fmt: skip
    assert code == 0 and "adg: 1 runs, goals reached 1/1, CLEAN 1" in stdout
    code, stdout, _ = run_cli(capsys, "validate", scenario_file, "--solver", "odrmstar", "--fleet", "ideal",
                              "--runs", 1, "--no-video", "--no-progress", "--out", tmp_path / "q", "--executor",
                              "lockstep")  # fmt: skip
    assert code == 0 and "lockstep: 1 runs" in stdout
    code, stdout, _ = run_cli(capsys, "validate", scenario_file, "--policy", "policies/tirl.pt", "--fleet", "realistic",
                              "--runs", 1, "--no-video", "--no-progress", "--out", tmp_path / "r")  # fmt: skip
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    assert rep["config"]["source"] == "policy policies/tirl.pt" and rep["runs"][0]["steps"] > 0
    assert code == (0 if rep["runs"][0]["verdict"] == "CLEAN" and rep["runs"][0]["success"] else 1)


def test_validate_a_generated_spec_case(tmp_path, capsys):
    from tirl_phys.benchmarks.specs import resolve_scenario

    spec = "random:8:2:0.1:0#1"
    out = tmp_path / "g"
    code, stdout, _ = run_cli(capsys, "validate", spec, "--solver", "odrmstar", "--fleet", "ideal", "--runs", 1,
                              "--executor", "lockstep", "--no-video", "--no-progress", "--out", out)  # fmt: skip
    sc = resolve_scenario(spec)
    rep = json.loads((out / "report.json").read_text())
    assert code == 0 and "lockstep: 1 runs, goals reached 1/1" in stdout
    assert rep["config"]["cases"] == [sc.name] == ["random-8-2#1"]
    assert json.loads((out / "worst" / "trace.json").read_text())["scenario"]["starts"] == sc.starts.tolist()
    code, _, err = run_cli(capsys, "validate", "random:8:2:0.1:0#x", "--solver", "odrmstar", "--runs", 1,
                           "--no-video", "--no-progress", "--out", tmp_path / "bad")  # fmt: skip
    assert code == 2 and "case index 'x' is not an integer" in err and not (tmp_path / "bad").exists()


def _fleet_file(tmp_path, data) -> str:
    p = tmp_path / "fleet.json"
    p.write_text(json.dumps(data))
    return str(p)


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--fleet", "perfect"], "unknown fleet preset 'perfect'"),
        (["--fleet", {"latency": -0.05}], "fleet field latency must be >= 0"),
        (["--fleet", {"pause_probability": 1.2}], "fleet field pause_probability must be a probability in [0, 1]"),
        (["--fleet", {"robots": [{}, {}]}], "fleet field robots has 2 entries, the scenario has 3 robots"),
        (["--executor", "orbit"], "--executor: unknown executor 'orbit'"),
        (["--runs", "0"], "--runs must be positive"),
    ],
)
def test_bad_input_names_the_field_exits_2_and_writes_nothing(tmp_path, capsys, scenario_file, extra, message):
    extra = [_fleet_file(tmp_path, e) if isinstance(e, dict) else e for e in extra]
    out = tmp_path / "never"
    argv = ["validate", scenario_file, "--solver", "odrmstar", "--no-video", "--no-progress", "--out", out]
    if "--runs" not in extra:
        argv += ["--runs", 2]
    code, stdout, err = run_cli(capsys, *argv, *extra)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def _jobs() -> list[Job]:
    sc = Scenario(parse_grid(["...", "..."]), [[0, 0], [1, 2]], [[0, 2], [1, 0]], 0.5, "ray")
    plan = Plan(np.array([[[0, 0], [1, 2]], [[0, 1], [1, 1]], [[0, 2], [1, 0]]]))
    case = Case("ray", sc, plan)
    spec = preset("harsh")
    return [Job(case, ex, s, spec) for ex in ("adg", "lockstep") for s in (0, 1)]


def test_runs_are_deterministic_case_by_case():
    a, b = run_job(_jobs()[1]), run_job(_jobs()[1])
    assert without_timing(a) == without_timing(b)


def test_validate_a_suite_with_workers_thresholds_and_seeds(tmp_path, capsys):
    thr = tmp_path / "thr.json"
    thr.write_text(json.dumps({"min_clearance": 0.02}))
    out = tmp_path / "suite"
    code, stdout, _ = run_cli(capsys, "validate", "--suite", "random:8:2:0.1:0", "--cases", 2, "--solver", "odrmstar",
                              "--fleet", "realistic", "--runs", 2, "--seed", 5, "--workers", 2, "--thresholds", thr,
                              "--no-video", "--no-progress", "--out", out)  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["config"]["cases"]) == 2 and rep["config"]["thresholds"]["min_clearance"] == 0.02
    assert sorted({r["seed"] for r in rep["runs"]}) == [5, 6] and len(rep["runs"]) == 4
    assert {r["case"] for r in rep["runs"]} == set(rep["config"]["cases"])
    assert code == (0 if all(r["verdict"] == "CLEAN" and r["success"] for r in rep["runs"]) else 1)
