"""``tirl-phys validate`` with a lifelong PROBLEM: Monte-Carlo over fleet seeds of physical lifelong runs."""

from __future__ import annotations

import json

import pytest

from tirl_phys.cli import main
from tirl_phys.lifelong.campaign import is_lifelong_problem, spread


def test_validate_a_lifelong_spec_runs_every_fleet_seed_and_summarises(tmp_path):
    out = tmp_path / "v"
    rc = main(["validate", "pogema-lifelong:8:3:0:0.0", "--solver", "pibt", "--steps", "8", "--runs", "2",
               "--seed", "3", "--no-video", "--no-progress", "--out", str(out)])  # fmt: skip
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["kind"] == "lifelong" and rep["ok"]
    assert [r["fleet_seed"] for r in rep["runs"]] == [3, 4]
    s = rep["summary"]
    assert s["runs"] == 2 and s["verdicts"] == {"CLEAN": 2} and s["contacts"] == 0
    tph = [r["tasks_per_hour"] for r in rep["runs"]]
    assert s["tasks_per_hour"]["min"] == pytest.approx(min(tph), abs=1e-3)
    assert s["tasks_per_hour"]["max"] == pytest.approx(max(tph), abs=1e-3)
    assert all(r["grid_steps"] == 8 and r["tasks_per_hour"] > 0 for r in rep["runs"])
    # one grid plan for every fleet seed: the prediction is the same, the realised figure is the fleet's
    assert len({r["grid_tasks_per_hour"] for r in rep["runs"]}) == 1
    assert (out / "tasks_per_hour.png").stat().st_size > 0 and "| 3 | CLEAN |" in (out / "report.md").read_text()
    assert (out / "runs" / "fleet_seed_4" / "audit.json").is_file()


@pytest.mark.parametrize(
    "extra",
    [
        ["--solver", "cbs"],  # not a lifelong solver
        ["--solver", "pibt", "--executor", "lockstep"],
        ["--solver", "pibt", "--steps", "0"],
        ["--solver", "pibt", "--steps", "4", "--sim-hours", "1"],
        ["--solver", "pibt", "--resume"],
    ],
)
def test_validate_lifelong_bad_options_exit_2(tmp_path, extra, capsys):
    rc = main(["validate", "pogema-lifelong:8:3:0:0.0", "--runs", "1", "--out", str(tmp_path / "v"), *extra])
    assert rc == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "v" / "report.json").exists()


def test_validate_lifelong_sleep_parks_the_fleet_in_every_run(tmp_path):
    out = tmp_path / "v"
    rc = main(["validate", "pogema-lifelong:8:3:0:0.0", "--solver", "pibt", "--steps", "8", "--runs", "1",
               "--sleep", "--fleet", "realistic", "--no-video", "--no-progress", "--out", str(out)])  # fmt: skip
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["config"]["sleep"] is True and rep["summary"]["verdicts"] == {"CLEAN": 1}
    run = json.loads((out / "runs" / "fleet_seed_0" / "report.json").read_text())
    assert run["sleep"] is True


def test_one_shot_validate_rejects_lifelong_options_and_unknown_solvers(tmp_path, capsys):
    assert main(["validate", "random:8:2:0.1:0", "--solver", "pibt", "--runs", "1", "--steps", "4",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert "--steps is for a lifelong PROBLEM" in capsys.readouterr().err
    assert main(["validate", "random:8:2:0.1:0", "--solver", "pibt", "--runs", "1", "--sleep",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert "--sleep is for a lifelong PROBLEM" in capsys.readouterr().err
    assert main(["validate", "random:8:2:0.1:0", "--solver", "lacam:2:1", "--runs", "1", "--out", str(tmp_path)]) == 2
    assert "unknown planner" in capsys.readouterr().err
    assert main(["validate", "random:8:2:0.1:0", "--solver", "lns", "--runs", "1", "--out", str(tmp_path)]) == 2
    assert "unknown planner" in capsys.readouterr().err


def test_lifelong_problem_detection(tmp_path):
    assert is_lifelong_problem("warehouse-lifelong:33:8:0") and is_lifelong_problem("pogema-lifelong:8:3:0")
    assert is_lifelong_problem("assets/lorr/2026/random.domain/random-example_400.json")
    assert not is_lifelong_problem("random:8:2:0.1:0") and not is_lifelong_problem(None)
    other = tmp_path / "s.json"
    other.write_text('{"obstacles": []}')
    assert not is_lifelong_problem(str(other))
    assert spread([1.0, 2.0, 3.0])["mean"] == 2.0 and spread([None]) == {}


def test_validate_a_lifelong_problem_with_windowed_lns(tmp_path):
    out = tmp_path / "v"
    rc = main(["validate", "pogema-lifelong:8:3:0:0.0", "--solver", "lns:4:10", "--steps", "8", "--runs", "1",
               "--no-video", "--no-progress", "--out", str(out)])  # fmt: skip
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["kind"] == "lifelong" and rep["config"]["solver"] == "lns:4:10"
    assert rep["summary"]["verdicts"] == {"CLEAN": 1}
