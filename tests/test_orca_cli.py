"""Smoke tests of ``simulate --solver orca`` and ``eval-physics``, and of ORCA's bad-input handling."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

from tirl_phys.evaluate.report import without_timing
from tirl_phys.scenario import Scenario, parse_grid


def test_simulate_orca_writes_an_audited_run_with_recording(tmp_path, capsys, scenario_file):
    out = tmp_path / "orca"
    code, stdout, _ = run_cli(capsys, "simulate", scenario_file, "--solver", "orca", "--out", out, "--rerun",
                              "--no-progress")  # fmt: skip
    assert code == 0, stdout
    assert stdout.startswith("CLEAN: 2 robots") and "goals reached" in stdout and "ORCA: success" in stdout
    for f in ("audit.json", "plan.json", "trace.json", "trace.npz", "model.xml", "recording.rrd"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "audit.json").read_text())
    assert rep["mode"] == "orca" and rep["success"] and rep["contacts"]["robot_robot"] == 0
    info = json.loads((out / "trace.json").read_text())["info"]
    assert info["orca"]["end"] == "success" and len(info["orca"]["arrival_s"]) == 2
    assert run_cli(capsys, "audit", out)[0] == 0  # the saved run re-audits clean


def test_simulate_orca_video(tmp_path, capsys, scenario_file):
    from tirl_phys.physics import gl

    try:
        gl.require()
    except Exception as exc:  # no headless GL on this machine
        pytest.skip(str(exc))
    out = tmp_path / "orca_video"
    code, stdout, _ = run_cli(capsys, "simulate", scenario_file, "--solver", "orca", "--out", out, "--video",
                              "--video-size", "320x240", "--video-speed", "4", "--no-progress")  # fmt: skip
    assert code == 0, stdout
    assert (out / "video.mp4").stat().st_size > 1000


def test_eval_physics_report_and_resume(tmp_path, capsys):
    out = tmp_path / "ev"
    argv = ["eval-physics", "--solver", "orca", "--suite", "random:8:2:0.1:3", "--cases", "2", "--out", out, "--quiet"]
    code, stdout, _ = run_cli(capsys, *argv)
    assert code == 0, stdout
    rep = json.loads((out / "report.json").read_text())
    (row,) = rep["results"]
    assert row["map_size"] == 8 and row["agents"] == 2 and row["cases"] == 2 and row["audited"] == 2
    for field in ("success_rate", "avg_steps_success", "avg_steps_all", "deadlocks", "contacts_robot_robot",
                  "contacts_robot_obstacle", "collision_free_rate", "wall_s", "cpu_s"):  # fmt: skip
        assert field in row, field
    assert row["success_rate"] == 1.0 and row["deadlocks"] == 0 and row["contacts_robot_robot"] == 0
    assert 0 < row["avg_steps_success"] < row["limit"]
    assert len(list((out / "runs").glob("*.json"))) == 2
    assert "## Physics" in (out / "report.md").read_text() and (out / "success.png").is_file()
    # resuming a finished run recomputes nothing and gives the same report
    code, _, _ = run_cli(capsys, *argv, "--resume")
    assert code == 0
    assert without_timing(json.loads((out / "report.json").read_text())) == without_timing(rep)
    # eval-compare takes it beside a grid report
    code, _, _ = run_cli(capsys, "eval", "--solver", "greedy", "--suite", "random:8:2:0.1:3", "--cases", "2",
                         "--out", tmp_path / "grid", "--quiet")  # fmt: skip
    assert code == 0
    code, _, _ = run_cli(capsys, "eval-compare", out, tmp_path / "grid", "--out", tmp_path / "cmp")
    assert code == 0 and "orca" in (tmp_path / "cmp" / "report.md").read_text()


@pytest.mark.parametrize(
    "argv,message",
    [
        (["plan", "{scen}", "--solver", "orca"], "invalid choice: 'orca'"),
        (["eval", "--solver", "orca", "--suite", "dhc", "--out", "{tmp}/o"], "eval-physics --solver orca"),
        (["eval-physics", "--solver", "lacam", "--out", "{tmp}/o"], "unknown physics solver 'lacam'"),
        (["eval-physics", "--solver", "orca", "--deadlock-time", "-1", "--out", "{tmp}/o"], "--deadlock-time"),
        (["simulate", "{scen}", "--solver", "orca2", "--out", "{tmp}/o"], "invalid choice: 'orca2'"),
        (
            [
                "simulate",
                "{scen}",
                "--solver",
                "greedy",
                "--executor",
                "lockstep",
                "--deadlock-time",
                "3",
                "--out",
                "{tmp}/o",
            ],
            "--deadlock-time applies to --executor adg, orca",
        ),  # lockstep has no deadlock detector
        (["simulate", "{scen}", "--solver", "orca", "--video-size", "big", "--out", "{tmp}/o"], "--video-size"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, scenario_file, argv, message):
    argv = [a.format(tmp=tmp_path, scen=scenario_file) for a in argv]
    try:
        code, _, err = run_cli(capsys, *argv)
    except SystemExit as exc:  # argparse's own usage errors
        code, err = exc.code, capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing written


def test_validate_orca_on_an_uncertain_fleet(tmp_path, capsys, scenario_file):
    out = tmp_path / "val"
    code, stdout, _ = run_cli(capsys, "validate", scenario_file, "--solver", "orca", "--fleet", "realistic",
                              "--runs", 2, "--no-video", "--no-progress", "--out", out)  # fmt: skip
    assert code == 0, stdout
    assert stdout.startswith("orca: 2 runs, goals reached 2/2")
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["runs"]) == 2 and len(rep["ideal_runs"]) == 1
    assert all(r["executor"] == "orca" and r["contacts"] == 0 and r["success"] for r in rep["runs"])
    assert (out / "worst" / "audit.json").is_file()


def test_a_robot_facing_away_from_its_goal_turns_round_instead_of_backing_all_the_way():
    from tirl_phys.physics.orca_executor import OrcaExecutor

    sc = Scenario(parse_grid(["......"]), [[0, 5]], [[0, 0]], 0.5, "behind")  # starts facing +x, goal at -x
    trace = OrcaExecutor(sc).run_orca()
    assert trace.success
    yaw = trace.pose[-1, 0, 2]
    assert abs(abs(yaw) - 3.14159) < 0.5  # it arrives facing its direction of travel
    assert trace.info["orca"]["time_s"] < 10.0  # 2.5 m: backing at the turn speed (0.1 m/s) would take 25 s
