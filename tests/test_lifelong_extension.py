"""Plans extended while the robots drive (tirl_phys.lifelong.extension): the appended graph is the whole plan's
graph, and a physical lifelong run extends its plan at the commit horizon and drives all of it, CLEAN."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tirl_phys.lifelong import load_problem, make_solver, run_lifelong
from tirl_phys.lifelong.extension import append_moves
from tirl_phys.lifelong.run import GridSession
from tirl_phys.physics.executors.adg import ActionDependencyGraph
from tirl_phys.plan import Plan


def _plan(spec: str, steps: int, solver: str = "pibt") -> np.ndarray:
    return run_lifelong(load_problem(spec), make_solver(solver), steps, record=True).history  # [T+1, N, 2]


@pytest.mark.parametrize("spec", ["pogema-lifelong:8:12:3:0.2", "pogema-lifelong:10:24:1:0.1"])
def test_appending_chunks_from_the_start_builds_the_whole_plans_graph(spec):
    pos = _plan(spec, 40, "lacam:0:1")
    whole = ActionDependencyGraph.from_plan(Plan(pos))
    assert whole.num_edges > 0
    graph = ActionDependencyGraph.from_plan(Plan(pos[:8]))
    for t_old in range(7, 40, 5):
        t_new = min(t_old + 5, 40)
        graph = append_moves(graph, pos[: t_new + 1], 0, t_old)
        assert graph == ActionDependencyGraph.from_plan(Plan(pos[: t_new + 1]))
    assert graph == whole


def test_appending_from_a_later_window_drops_only_dependencies_on_moves_already_done():
    pos = _plan("pogema-lifelong:8:12:3:0.2", 40)
    whole = ActionDependencyGraph.from_plan(Plan(pos))
    s0, t_old = 15, 25
    graph = append_moves(ActionDependencyGraph.from_plan(Plan(pos[: t_old + 1])), pos, s0, t_old)
    assert [len(m) for m in graph.moves] == [len(m) for m in whole.moves]
    assert graph.groups == whole.groups
    step = {(mv.robot, mv.index): mv.step for ms in whole.moves for mv in ms}
    dropped = 0
    for ms_a, ms_b in zip(graph.moves, whole.moves):
        for a, b in zip(ms_a, ms_b):
            assert (a.robot, a.index, a.step, a.src, a.dst, a.action, a.group) == (
                b.robot, b.index, b.step, b.src, b.dst, b.action, b.group)  # fmt: skip
            assert set(a.deps) <= set(b.deps)
            missing = set(b.deps) - set(a.deps)
            assert all(L >= 0 and step[(j, L)] < s0 for j, L in missing)  # only moves done before s0
            dropped += len(missing)
            if a.step < t_old:
                assert a == b  # the committed moves are untouched
    assert dropped > 0


@pytest.mark.slow
def test_physical_run_extends_its_plan_while_driving_and_is_clean(tmp_path):
    from tirl_phys.lifelong.physical import run_physical
    from tirl_phys.physics.fleet import resolve

    problem = load_problem("pogema-lifelong:8:6:2:0.1")
    steps = 24
    fleet = resolve("realistic").sample(problem.team_size, 0)
    run, phys = run_physical(
        GridSession(problem, make_solver("pibt"), record=True),
        tmp_path,
        steps=steps,
        commit=4,
        extend=3,
        fleet=fleet,
        fleet_name="realistic",
        progress=False,
    )
    assert run.steps == steps
    assert phys["extensions"] == (steps - 7 + 2) // 3  # 7 steps first, then 3 per extension until 24
    assert phys["verdict"] == "CLEAN" and phys["contacts"] == 0 and phys["plan_completed"]
    # the driven plan is the grid run, step for step: extended, not recomputed
    import json

    driven = np.array(json.loads((tmp_path / "plan.json").read_text())["positions"])
    assert np.array_equal(driven, run.history)
    assert phys["tasks_finished_physical"] == run.tasks_finished
    shares = phys["phase_robot_s"]
    assert shares["move"] > 0 and abs(sum(shares.values()) - problem.team_size * phys["sim_seconds"]) < 0.05 * (
        problem.team_size * phys["sim_seconds"]
    )


def test_physical_run_stops_extending_at_the_simulated_time(tmp_path):
    from tirl_phys.lifelong.physical import run_physical

    problem = dataclasses.replace(load_problem("pogema-lifelong:8:3:0:0.0"))
    run, phys = run_physical(
        GridSession(problem, make_solver("pibt"), record=True), tmp_path, sim_seconds=20.0, commit=2, extend=2,
        progress=False,
    )  # fmt: skip
    assert phys["verdict"] == "CLEAN"
    # the planner stopped once 20 s were simulated: the robots then drove at most the committed steps
    assert 20.0 <= phys["sim_seconds"] < 20.0 + 6 * 1.7 * 3
    assert run.steps < 40


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--commit-horizon", "3"], "--commit-horizon, --extend and --sim-dt need --physics"),
        (["--sim-dt", "0.01"], "--commit-horizon, --extend and --sim-dt need --physics"),
        (["--sleep"], "--sleep needs --physics"),
        (
            ["--physics", "--steps", "4", "--sim-dt", "0.003"],
            "--sim-dt 0.003: control_dt 0.01 s is not a whole multiple",
        ),
        (["--physics", "--commit-horizon", "0"], "must be >= 1"),
        (["--physics", "--extend", "-1"], "must be >= 1"),
    ],
)
def test_extension_options_bad_input_exit_2(tmp_path, capsys, extra, message):
    from tirl_phys.cli import main

    rc = main(["lifelong", "pogema-lifelong:8:3:0:0.0", "--solver", "pibt", "--out", str(tmp_path / "o"), *extra])
    assert rc == 2 and message in capsys.readouterr().err


def test_lacam_keep_goes_on_along_the_last_plan_when_a_replan_times_out(monkeypatch):
    """keep=True: a replan that finds nothing is followed by the last plan's next step (still a valid joint plan)."""
    import tirl_phys.lifelong.solvers as solvers
    from tirl_phys.experts.lacam import solve_lacam

    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        res = solve_lacam(*a, **k)
        return dataclasses.replace(res, plan=None, status="timeout") if calls["n"] % 2 == 0 else res  # every other one

    monkeypatch.setattr(solvers, "solve_lacam", flaky)
    problem = load_problem("pogema-lifelong:10:16:4:0.15")
    kept = run_lifelong(problem, solvers.LacamSolver(keep=True), 40)
    assert kept.bounces == 0 and kept.extra["timeouts"] == 20 and kept.extra["kept"] > 0
    assert kept.extra["fallbacks"] == kept.extra["timeouts"] - kept.extra["kept"]
    calls["n"] = 0
    bare = run_lifelong(problem, solvers.LacamSolver(keep=False), 40)
    assert bare.bounces == 0 and bare.extra["kept"] == 0 and bare.extra["fallbacks"] == bare.extra["timeouts"]
