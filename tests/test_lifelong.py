"""Lifelong operation: LoRR readers, task streams, the lifelong env on the step rules, solvers, CLI, gym env."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.errors import InputError
from tirl_phys.lifelong import (
    BatchLifelongEnv,
    Dispatcher,
    PolicySolver,
    load_problem,
    make_solver,
    read_lorr,
    run_lifelong,
)
from tirl_phys.lifelong.env import DelayClock
from tirl_phys.lifelong.solvers import distinct_targets
from tirl_phys.lifelong.tasks import DelayConfig
from tirl_phys.rules import step_batch
from tirl_phys.scenario import _components

ROOT = Path(__file__).resolve().parents[1]
LORR = ROOT / "assets" / "lorr"
# (file, team size, robots in the agents file, tasks in the tasks file, assignment): the counts the files state
EXAMPLES = [
    ("2023/random.domain/random_20.json", 20, 20, 2000, "roundrobin"),
    ("2023/warehouse.domain/warehouse_small_10.json", 10, 10, 20000, "roundrobin"),
    ("2026/maze.domain/maze-example_40.json", 40, 40, 160, "nearest"),
    ("2026/random.domain/random-example_400.json", 400, 400, 3200, "nearest"),
    ("2026/room.domain/room-example_150.json", 150, 250, 1375, "nearest"),
]


@pytest.mark.parametrize("name,team,agents,tasks,assignment", EXAMPLES)
def test_lorr_examples_load_with_their_counts(name, team, agents, tasks, assignment):
    p = read_lorr(LORR / name)
    assert p.team_size == team
    assert p.info["agents_in_file"] == agents and p.info["tasks_in_file"] == tasks
    assert len(p.stream.tasks) == tasks and p.stream.assignment == assignment
    assert not p.obstacles[p.starts[:, 0], p.starts[:, 1]].any()
    if name.startswith("2026"):
        assert p.info["multi_errand"] and p.delay is not None
        fields = {f for f, _, _ in p.unmodelled}
        assert {"action model", "agentCounter", "agentSize"} <= fields  # reported, not silently ignored
        assert p.stream.reveal == int(np.ceil(1.5 * team))  # numTasksReveal x teamSize
    else:
        assert p.unmodelled == () and p.delay is None


@pytest.mark.parametrize("solver", ["pibt", "lacam:8:4"])
@pytest.mark.parametrize("name", ["2023/random.domain/random_20.json", "2026/maze.domain/maze-example_40.json"])
def test_lorr_examples_run_with_pibt_and_lacam(name, solver):
    p = read_lorr(LORR / name)
    r = run_lifelong(p, make_solver(solver), 40)
    assert r.bounces == 0  # every step valid under the rules
    assert r.errands_finished > 0 and r.steps == 40


def _problem_dir(tmp_path: Path, agents: str, tasks: str, extra: dict | None = None, mapname="m.map") -> Path:
    (tmp_path / "m.map").write_text("type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n")
    (tmp_path / "a.agents").write_text(agents)
    (tmp_path / "t.tasks").write_text(tasks)
    d = {
        "mapFile": mapname,
        "agentFile": "a.agents",
        "teamSize": 2,
        "taskFile": "t.tasks",
        "numTasksReveal": 1,
        "taskAssignmentStrategy": "roundrobin",
        **(extra or {}),
    }
    (tmp_path / "p.json").write_text(json.dumps(d))
    return tmp_path / "p.json"


def test_lorr_windows_separator_and_linearisation(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "m.map").write_text("type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n")
    f = _problem_dir(tmp_path, "2\n0\n11\n", "3\n3\n8\n4\n", mapname="maps\\m.map")
    p = read_lorr(f)
    assert p.starts.tolist() == [[0, 0], [2, 3]]  # row * width + col
    assert [t.errands for t in p.stream.tasks] == [((0, 3),), ((2, 0),), ((1, 0),)]


@pytest.mark.parametrize(
    "agents,tasks,needle",
    [
        ("3\n0\n11\n", "1\n3\n", "a.agents:1: the file states 3 agents but lists 2"),
        ("2\n0\n99\n", "1\n3\n", "a.agents:3: robot 1 location 99 is off the 3x4 map"),
        ("2\n0\n5\n", "1\n3\n", "a.agents:3: robot 1 location 5 = (row 1, col 1) is on an obstacle"),
        ("2\n0\n11\n", "2\n3\n6\n", "t.tasks:3: task 1 errand location 6 = (row 1, col 2) is on an obstacle"),
        ("2\n0\n11\n", "1\n3,x\n", "t.tasks:2: errand must be an integer"),
        ("1\n0\n", "1\n3\n", "teamSize is 2 but the file holds 1 robots"),
    ],
)
def test_bad_lorr_files_name_file_and_line(tmp_path, agents, tasks, needle):
    f = _problem_dir(tmp_path, agents, tasks)
    with pytest.raises(InputError) as e:
        read_lorr(f)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_bad_lorr_json_names_the_file_and_line(tmp_path):
    f = _problem_dir(tmp_path, "2\n0\n11\n", "1\n3\n")
    f.write_text('{"mapFile": "m.map",\n "teamSize": 2,,}')
    with pytest.raises(InputError, match=r"p\.json: invalid JSON \(.* at line 2 column"):
        read_lorr(f)
    f.write_text("[1, 2]")
    with pytest.raises(InputError, match=r"p\.json: expected a JSON object, got list"):
        read_lorr(f)
    with pytest.raises(InputError, match=r"nope\.json: LoRR problem file not found"):
        read_lorr(tmp_path / "nope.json")
    f = _problem_dir(tmp_path, "2\n0\n11\n", "1\n3\n", {"delayConfig": {"colour": 1}})
    with pytest.raises(InputError, match=r"p\.json: delayConfig field colour is unknown"):
        read_lorr(f)


def test_unreachable_errand_is_refused(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 1\nwidth 5\nmap\n..@..\n")
    (tmp_path / "a.agents").write_text("2\n0\n1\n")
    (tmp_path / "t.tasks").write_text("1\n4\n")
    d = {
        "mapFile": "m.map",
        "agentFile": "a.agents",
        "teamSize": 2,
        "taskFile": "t.tasks",
        "taskAssignmentStrategy": "greedy",
    }
    (tmp_path / "p.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"t.tasks:2: task 0 has an errand no robot can reach"):
        read_lorr(tmp_path / "p.json")


def test_pogema_recipe_goals_uniform_in_component_never_own_cell_and_seeded():
    p = load_problem("pogema-lifelong:17:16:3:0.25")
    comp = _components(p.obstacles)
    d = Dispatcher(p)
    pos = p.starts.copy()
    first = d.assign(0, pos, list(range(16)))
    assert [t.errands for _, t in first] == [tt.errands for tt in p.stream.tasks]  # the placement's goals first
    seen = []
    for _ in range(50):
        got = d.assign(1, pos, list(range(16)))
        for i, t in got:
            (g,) = t.errands
            assert g != tuple(pos[i]) and comp[g] == comp[tuple(pos[i])]
        seen.append([t.errands for _, t in got])
    d2 = Dispatcher(p)
    d2.assign(0, pos, list(range(16)))
    assert [[t.errands for _, t in d2.assign(1, pos, list(range(16)))] for _ in range(50)] == seen
    # per-robot generators: robot 5's stream does not depend on whether others asked
    d3 = Dispatcher(p)
    d3.assign(0, pos, list(range(16)))
    alone = [d3.assign(1, pos, [5])[0][1].errands for _ in range(50)]
    assert alone == [row[5] for row in seen]


def test_warehouse_tasks_are_pick_then_drop():
    p = load_problem("warehouse-lifelong:21:8:1")
    picks, drops = set(p.stream.picks), set(p.stream.drops)
    assert picks and drops and all(r in (0, p.shape[0] - 1) for r, _ in drops)
    d = Dispatcher(p)
    for _, t in d.assign(0, p.starts, list(range(8))):
        assert len(t.errands) == 2 and t.errands[0] in picks and t.errands[1] in drops


def test_env_steps_by_the_rules_and_replaces_goals_on_arrival():
    p = load_problem("pogema-lifelong:12:8:0:0.1")
    env = BatchLifelongEnv([p], record=True)
    sol = make_solver("pibt")
    sol.reset(env)
    rng = np.random.default_rng(0)
    for t in range(60):
        before, goals = env.positions.copy(), env.goals.copy()
        a = sol.act(env) if t % 2 else rng.integers(0, 5, size=(1, 8))
        expect = step_batch(env.obstacles, before, goals, a).positions
        env.step(a)
        assert np.array_equal(env.positions, expect)
        arrived = np.all(expect == goals, axis=-1)[0]
        assert np.all(env.goal_changed[0] == arrived)
        assert not np.any(np.all(env.goals[0][arrived] == env.positions[0][arrived], axis=-1))
    assert env.errands_done.sum() == sum(int(e[0]) for e in env.errands_per_step) == len(env.events)


def test_delays_hold_robots():
    clock = DelayClock(DelayConfig(seed=1, min_delay=3, max_delay=3, p_delay=1.0), 4)
    assert clock.tick().all() and clock.tick().all() and clock.tick().all()
    assert clock.tick().all()  # released after 3 ticks, and at p = 1 drawn again at once
    p = read_lorr(LORR / "2026/maze.domain/maze-example_40.json")
    import dataclasses

    p = dataclasses.replace(p, delay=DelayConfig(seed=0, min_delay=2, max_delay=5, p_delay=0.05))
    env = BatchLifelongEnv([p])
    sol = make_solver("pibt")
    sol.reset(env)
    for _ in range(30):
        held, before = env.held.copy(), env.positions.copy()
        env.step(sol.act(env))
        assert np.array_equal(env.positions[held], before[held])
    assert env.held_steps.sum() > 0 and env.bounces.sum() == 0


def test_distinct_targets():
    obst = np.zeros((3, 3), dtype=bool)
    cur = np.array([[0, 0], [2, 2], [1, 1]])
    want = np.array([[1, 1], [1, 1], [1, 1]])
    out = distinct_targets(obst, cur, want, np.array([2, 2, 0]))
    assert out[2].tolist() == [1, 1] and len({tuple(x) for x in out.tolist()}) == 3


def test_rolling_lacam_and_pibt_on_pogema_are_valid():
    p = load_problem("pogema-lifelong:17:32:5:0.2")
    for spec in ("pibt", "lacam", "lacam:6:3"):
        r = run_lifelong(p, make_solver(spec), 48)
        assert r.bounces == 0 and r.throughput > 0


def test_bad_specs():
    for spec in ("pogema-lifelong:17:64", "pogema-lifelong:x:64:0", "warehouse-lifelong:5:4:0", "lacam-x:1"):
        with pytest.raises(InputError):
            load_problem(spec)
    for s in ("lacam:2:4", "lacam:1", "pibt:3", "cbs"):
        with pytest.raises(InputError):
            make_solver(s)


@pytest.mark.slow
def test_policy_solver_shielded_is_valid():
    from tirl_phys.policy_loader import load_policy
    from tirl_phys.shield import shielded

    p = load_problem("pogema-lifelong:12:8:1:0.1")
    r = run_lifelong(p, PolicySolver(shielded(load_policy(ROOT / "policies" / "tirl.pt"), "pibt")), 24)
    assert r.bounces == 0 and r.errands_finished > 0


def test_gym_lifelong_env_passes_the_checker():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import tirl_phys  # noqa: F401  (registers the envs)

    env = gym.make("tirl_phys/Lifelong-v0", side=10, num_agents=4, max_steps=20)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    total = 0.0
    for _ in range(20):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        total += r
        assert not term
    assert trunc and obs["goal"].shape == (4, 2)


def test_cli_lifelong_writes_the_report(tmp_path, capsys):
    out = tmp_path / "run"
    rc, _, _ = run_cli(
        capsys,
        "lifelong",
        LORR / "2026/maze.domain/maze-example_40.json",
        "--solver",
        "pibt",
        "--steps",
        30,
        "--out",
        out,
    )
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    for key in ("team_size", "tasks_finished", "errands_finished", "steps", "throughput"):
        assert key in rep
    assert rep["team_size"] == 40 and rep["steps"] == 30 and rep["bounces"] == 0
    assert rep["errands_finished"] == round(rep["throughput"] * 30)
    assert any(u["field"] == "agentCounter" for u in rep["unmodelled"])
    assert (out / "report.md").is_file() and (out / "throughput.png").is_file() and (out / "heatmap.png").is_file()


def test_cli_lifelong_bad_input_exits_2(tmp_path, capsys):
    for argv in (
        ("pogema-lifelong:17", "--solver", "pibt"),
        (tmp_path / "missing.json", "--solver", "pibt"),
        ("pogema-lifelong:12:4:0", "--solver", "pibt", "--video"),
        ("pogema-lifelong:12:4:0", "--solver", "lacam:3"),
        ("pogema-lifelong:12:4:0", "--solver", "lns:3"),
    ):
        rc, _, err = run_cli(capsys, "lifelong", *argv, "--out", tmp_path)
        assert rc == 2 and "Traceback" not in err


@pytest.mark.slow
def test_cli_lifelong_physics(tmp_path, capsys):
    out = tmp_path / "phys"
    rc, _, _ = run_cli(
        capsys,
        "lifelong",
        "warehouse-lifelong:11:3:0",
        "--solver",
        "pibt",
        "--steps",
        12,
        "--physics",
        "--fleet",
        "realistic",
        "--out",
        out,
    )
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "CLEAN" and rc == 0
    for key in ("tasks_per_hour", "grid_tasks_per_hour", "verdict"):
        assert key in rep
    assert (out / "audit.json").is_file()
    assert rep["sim_dt"] == 0.005


def test_cli_lifelong_physics_at_a_coarser_timestep(tmp_path, capsys):
    out = tmp_path / "phys"
    rc, _, _ = run_cli(capsys, "lifelong", "warehouse-lifelong:11:3:0", "--solver", "pibt", "--steps", 12, "--physics",
                       "--fleet", "realistic", "--sim-dt", 0.01, "--out", out)  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    assert rc == 0 and rep["verdict"] == "CLEAN" and rep["sim_dt"] == 0.01
    assert json.loads((out / "trace.json").read_text())["sim_dt"] == 0.01


def test_bench_lifelong_smoke(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "b.json"
    cmd = [sys.executable, str(ROOT / "scripts" / "bench_lifelong.py"), "--lorr-steps", "3", "--seeds", "0",
           "--agents", "8", "--steps", "4", "--solvers", "pibt,lacam:4:2,lns:4:10", "--json", str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    rows = json.loads(out.read_text())
    assert [(r["row"], r["solver"]) for r in rows] == [
        ("lorr", "pibt"),
        ("pogema", "pibt"),
        ("pogema", "lacam:4:2"),
        ("pogema", "lns:4:10"),
    ]
    assert all(r["bounces"] == 0 for r in rows)


def test_task_times_follow_the_robots_along_their_moves():
    """A task counts when its robot reaches its last errand cell, at the trace time it got there."""
    from types import SimpleNamespace

    from tirl_phys.frames import cell_to_world
    from tirl_phys.lifelong.physical import lifelong_plan, move_times, nominal_step_s, steps_for_hours, task_times

    p = load_problem("pogema-lifelong:8:2:0:0.0")
    r = run_lifelong(p, make_solver("pibt"), 12, record=True)
    sc, plan = lifelong_plan(r)
    assert np.array_equal(plan.positions, r.history)
    # a fake trace: each robot jumps to its next cell every 1 s (sampled at 4 Hz)
    T = plan.horizon
    t = np.arange(4 * (T + 1)) / 4.0
    pose = np.zeros((len(t), 2, 3))
    for k, tk in enumerate(t):
        pose[k, :, :2] = cell_to_world(plan.positions[int(tk)], sc.shape, sc.cell_size)
    trace = SimpleNamespace(time=t, pose=pose, scenario=sc)
    moves = move_times(trace, plan, sc.cell_size)
    for i in range(2):
        steps = np.flatnonzero(np.any(plan.positions[1:, i] != plan.positions[:-1, i], axis=-1)) + 1
        assert moves[i].tolist() == steps.astype(float).tolist()  # reached at the step it moved in
    done = task_times(r, plan, moves)
    assert len(done) == r.tasks_finished
    for when, i, _tid, cell in done:
        assert tuple(plan.positions[int(when), i]) == cell
    assert steps_for_hours(1.0, 0.5) == int(np.ceil(3600 / nominal_step_s(0.5)))
