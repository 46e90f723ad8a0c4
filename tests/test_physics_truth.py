"""Verdicts rest on the truth (issue: verdict inputs from belief, a foreign plan that runs, an audit that crashed
on a CLEAN adg run, false deadlocks, a clearance threshold below ADG's gate)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.frames import world_to_cell
from tirl_phys.identity import scenario_identity, stamp
from tirl_phys.physics.audit import audit
from tirl_phys.physics.executors import AdgSettings, make_executor
from tirl_phys.physics.fleet import FleetSpec
from tirl_phys.physics.margins import Thresholds
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario, parse_grid


def _write(path, grid, starts, goals):
    path.write_text(json.dumps({"grid": grid, "starts": starts, "goals": goals}))
    return path


# ------------------------------------------------------------------ goals and cells from the true poses
def _drifting_fleet():
    """Odometry that believes both tyres 30% larger and never sees a floor code: it overestimates every metre,
    so the robot truly stops short of where it believes it is (equal on both wheels: it drives straight)."""
    spec = FleetSpec(name="drift", localisation="odometry", wheel_radius_error=0.3, code_radius=0.0)
    return dataclasses.replace(spec.sample(1, 0), wheel_radius_error=np.array([[0.3, 0.3]]))


def test_goals_and_cells_are_the_true_ones_and_a_wrong_estimate_is_flagged():
    sc = Scenario(parse_grid(["......"]), [[0, 0]], [[0, 4]], 0.5, "lane")
    plan = Plan(np.array([[[0, c]] for c in range(5)]))
    for kind in ("adg", "lockstep"):
        trace = make_executor(kind, sc, fleet=_drifting_fleet()).run_plan(plan)
        true_cell = world_to_cell(trace.pose[-1, :, :2], sc.shape, sc.cell_size)[0]
        assert trace.plan.positions[-1].tolist() == true_cell.tolist() != [[0, 4]], kind  # it stopped short
        assert not trace.success, kind  # the goal was NOT reached, whatever the robot believes
        loc = trace.info["localisation"]
        assert not loc["agrees"] and loc["estimated_positions"][-1] != trace.plan.positions[-1].tolist()
        r = audit(trace, plan)
        assert r.grade == "MARGIN" and any("estimate" in i for i in r.issues), (kind, r.issues)


def test_ideal_robots_estimate_and_truth_agree():
    sc = Scenario(parse_grid(["...."]), [[0, 0]], [[0, 2]], 0.5, "lane")
    trace = make_executor("adg", sc).run_plan(Plan(np.array([[[0, 0]], [[0, 1]], [[0, 2]]])))
    assert trace.success and trace.info["localisation"]["agrees"] and audit(trace).clean


# ------------------------------------------------------------------ a plan is judged before any robot moves
def test_a_foreign_plan_is_refused_with_one_line(tmp_path, capsys):
    a = _write(tmp_path / "a.json", ["....", "....", "...."], [[0, 0]], [[0, 3]])
    b = _write(tmp_path / "b.json", ["....", ".##.", "...."], [[0, 0]], [[2, 3]])  # same start, other map/goal
    code, _, _ = run_cli(capsys, "simulate", a, "--solver", "odrmstar", "--out", tmp_path / "ra", "--no-progress")
    assert code == 0
    saved = Plan.load(tmp_path / "ra" / "plan.json")
    assert saved.info["scenario"]["identity"] == scenario_identity(Scenario.load(a))
    for kind in ("adg", "lockstep"):
        code, out, err = run_cli(capsys, "simulate", b, "--plan", tmp_path / "ra" / "plan.json", "--executor", kind,
                                 "--out", tmp_path / f"rb_{kind}", "--no-progress")  # fmt: skip
        assert code == 2 and err.count("\n") == 1 and "made for scenario" in err, err
        assert not (tmp_path / f"rb_{kind}").exists()
    code, _, err = run_cli(capsys, "validate", b, "--plan", tmp_path / "ra" / "plan.json", "--runs", 1, "--no-video",
                           "--no-progress", "--out", tmp_path / "vb")  # fmt: skip
    assert code == 2 and "made for scenario" in err and not (tmp_path / "vb").exists()


def test_an_unstamped_plan_through_a_shelf_never_runs_under_adg():
    sc = Scenario(parse_grid(["...", ".#.", "..."]), [[1, 0]], [[1, 2]], 0.5, "shelf")
    plan = Plan(np.array([[[1, 0]], [[1, 1]], [[1, 2]]]))  # straight through the shelf at (1, 1)
    from tirl_phys.errors import InputError

    with pytest.raises(InputError, match="obstacle"):
        make_executor("adg", sc).run_plan(plan)
    assert stamp(plan, sc).info["scenario"]["name"] == "shelf"


# ------------------------------------------------------------------ the audit samples every step of every robot
def _repro_3x12() -> tuple[Scenario, Plan]:
    sc = Scenario(parse_grid(["." * 12] * 3), [[0, 1], [0, 2], [2, 0]], [[0, 2], [1, 2], [2, 11]], 0.5, "3x12")
    pos = []
    for t in range(12):
        r0 = [0, 1] if t <= 4 else [0, 2]
        r1 = [0, 2] if t <= 4 else [1, 2]
        pos.append([r0, r1, [2, min(t, 11)]])
    return sc, Plan(np.array(pos))


def test_the_audit_samples_a_right_angle_step_while_another_robot_merges_a_long_move(tmp_path, capsys):
    sc, plan = _repro_3x12()
    trace = make_executor("adg", sc).run_plan(plan)
    r = audit(trace, plan)
    jm = r.to_dict()["joint_moves"]
    assert jm["right_angle_follows"] == 1 and jm["min_clearance_in_right_angle_steps"] is not None
    assert r.clean and trace.success and "right-angle follows" in r.verdict()
    assert (trace.robot_step[:, 0] == 4).any() and (trace.robot_step[:, 2] >= 5).any()
    sc.save(tmp_path / "s.json")
    plan.save(tmp_path / "p.json")
    code, out, err = run_cli(capsys, "simulate", tmp_path / "s.json", "--plan", tmp_path / "p.json", "--out",
                             tmp_path / "o", "--no-progress")  # fmt: skip
    assert code == 0 and "Traceback" not in err and out.startswith("CLEAN")
    assert run_cli(capsys, "audit", tmp_path / "o")[0] == 0


@pytest.mark.slow
@pytest.mark.parametrize("case", [0, 3])
def test_the_warehouse_family_audits_without_a_gap(tmp_path, capsys, case):
    code, out, err = run_cli(capsys, "simulate", f"warehouse:40:8:0#{case}", "--solver", "odrmstar", "--out",
                             tmp_path / "w", "--no-progress")  # fmt: skip
    assert "Traceback" not in err and code in (0, 1)
    jm = json.loads((tmp_path / "w" / "audit.json").read_text())["joint_moves"]
    if jm["right_angle_follows"] or jm["rotation_cycles"]:
        assert jm["min_clearance_in_right_angle_steps"] is not None


# ------------------------------------------------------------------ deadlock progress is motion, not state changes
@pytest.mark.slow
def test_a_long_merged_move_is_no_deadlock(tmp_path, capsys):
    lane = _write(tmp_path / "lane.json", ["." * 32], [[0, 0]], [[0, 31]])
    code, out, _ = run_cli(capsys, "simulate", lane, "--solver", "odrmstar", "--executor", "adg", "--out",
                           tmp_path / "o", "--no-progress")  # fmt: skip
    assert code == 0 and out.startswith("CLEAN"), out
    trace = json.loads((tmp_path / "o" / "trace.json").read_text())
    assert trace["info"]["sim_time"] > 30.0  # longer than the deadlock time, and no deadlock


def test_a_paused_robot_is_delayed_not_deadlocked():
    sc = Scenario(parse_grid(["...."]), [[0, 0]], [[0, 1]], 0.5, "pause")
    spec = FleetSpec(name="pause", pause_probability=1.0, pause_duration=8.0)
    ex = make_executor("adg", sc, fleet=spec.sample(1, 0), settings=AdgSettings(deadlock_timeout=5.0))
    trace = ex.run_plan(Plan(np.array([[[0, 0]], [[0, 1]]])))
    assert trace.success and not trace.failure and trace.info["pauses"] == 1 and trace.duration > 8.0


def test_a_true_deadlock_still_ends_the_run_after_deadlock_time(tmp_path, capsys):
    sc = _write(tmp_path / "s.json", ["..."], [[0, 0], [0, 1]], [[0, 1], [0, 2]])
    Plan(np.array([[[0, 0], [0, 1]], [[0, 1], [0, 1]]])).save(tmp_path / "p.json")  # 1 waits on 0 forever
    code, out, _ = run_cli(capsys, "simulate", sc, "--plan", tmp_path / "p.json", "--deadlock-time", "2",
                           "--out", tmp_path / "o", "--no-progress")  # fmt: skip
    assert code == 1
    assert "deadlock: robot 0 has waited 2 s" in json.loads((tmp_path / "o" / "audit.json").read_text())["failure"]


# ------------------------------------------------------------------ margins
def test_the_default_clearance_threshold_is_no_lower_than_adgs_entry_gate():
    assert Thresholds().min_clearance >= AdgSettings().safety_distance
