"""Issue 18 point 4: tirl_m (motion and cost-to-go channels), and lazy optional channels (issue 20's grid part)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tirl_phys import observation as ob
from tirl_phys.grid import BatchGridEnv
from tirl_phys.observation import RADIUS, BatchObserver, cost_to_go, make_observation, motion
from tirl_phys.policy import ObservationSpec, build_network, load, save_checkpoint
from tirl_phys.policy.action_selection import ActionSelection
from tirl_phys.policy.inference import Policy
from tirl_phys.rules import STAY
from tirl_phys.scenario import Scenario, parse_grid
from tirl_phys.train import dataset as ds

torch.set_num_threads(1)
UP, DOWN, LEFT, RIGHT = 1, 2, 3, 4


def test_motion_shows_each_robots_last_move_at_its_cell():
    prev = np.array([[[2, 2], [2, 4], [0, 0]]])
    now = np.array([[[2, 2], [2, 5], [1, 0]]])  # 0 stays, 1 moved right, 2 moved down
    m = motion(now, prev)  # [1, 3, 4, 9, 9]
    # agent 0 sees agent 1 three columns right of it, with "moved right" only
    assert m[0, 0, :, RADIUS, RADIUS + 3].tolist() == [False, False, False, True]
    assert m[0, 0, :, RADIUS - 1, RADIUS - 2].tolist() == [False, True, False, False]  # agent 2, moved down
    assert not m[0, 0, :, RADIUS, RADIUS].any()  # agent 0 stayed
    assert m[0, 1, 3, RADIUS, RADIUS]  # agent 1's own cell: it moved right
    # the two movers: agent 0 sees both, each sees its own move, and agents 1 and 2 are 5 columns apart (out of view)
    assert int(m.sum()) == 4


def test_cost_to_go_is_a_thermometer_of_the_relative_goal_distance_with_obstacles_apart():
    grid = parse_grid([".......", "...#...", "......."])
    obs = BatchObserver("wall")
    goals = np.array([[[0, 6]]])
    obs.reset(grid[None], goals)
    c = cost_to_go(obs, np.array([[[0, 0]]]))[0, 0]  # [4, 9, 9]; the robot at (0, 0), goal 6 cells right
    # one cell right: 1 closer -> "rel <= -1" only; three right: "rel <= -3" too; one down: farther by 1
    assert c[:, RADIUS, RADIUS + 1].tolist() == [False, True, False, False]
    assert c[:, RADIUS, RADIUS + 3].tolist() == [True, True, False, False]
    assert c[:, RADIUS + 1, RADIUS].tolist() == [False, False, True, False]
    assert not c[:, RADIUS, RADIUS].any()  # the centre: rel = 0
    assert not c[:, RADIUS + 1, RADIUS + 3].any()  # the obstacle at (1, 3): coded apart (obstacle channel)
    assert not c[:, RADIUS - 1].any()  # outside the map


def test_optional_channels_are_computed_only_when_read(monkeypatch):
    calls = {"rank": 0, "motion": 0}
    real_rank, real_motion = ob.outranking, ob.motion
    monkeypatch.setattr(ob, "outranking", lambda p: calls.__setitem__("rank", calls["rank"] + 1) or real_rank(p))
    monkeypatch.setattr(
        ob, "motion", lambda p, q: calls.__setitem__("motion", calls["motion"] + 1) or real_motion(p, q)
    )
    sc = Scenario(parse_grid(["....", "...."]), [[0, 0], [1, 3]], [[0, 3], [1, 0]], 1.0, "lazy")
    env = BatchGridEnv([sc])
    o = env.observe().flat()
    assert calls == {"rank": 0, "motion": 0}  # a six-channel policy never pays for them
    first = o.rank
    assert calls["rank"] == 1 and o.rank is first  # computed once, then kept
    assert o.take(slice(0, 1)).rank.shape == (1, 9, 9) and calls["rank"] == 1
    assert o.motion.shape == (2, 4, 9, 9) and calls["motion"] == 1


def test_grid_env_motion_uses_the_real_displacement_not_the_bounced_action():
    sc = Scenario(parse_grid(["...", "..."]), [[0, 0], [0, 1]], [[0, 2], [1, 1]], 1.0, "bounce")
    env = BatchGridEnv([sc])
    env.step(np.array([[RIGHT, STAY]]))  # agent 0 bumps into the staying agent 1: it does not move
    o = env.observe()
    assert not o.motion[0, 0].any()  # nobody moved
    guess = make_observation(env.observer, env.positions, env.prev_actions)  # no frame before: from the actions
    assert guess.motion[0, 0, 3, RADIUS, RADIUS]  # the action-based guess believes it moved right


def test_demo_samples_of_tirl_m_hold_the_channels_the_env_builds():
    sc = Scenario(parse_grid(["....", "....", "...."]), [[0, 0], [2, 3]], [[0, 3], [2, 0]], 1.0, "demo")
    from tirl_phys.experts import solve

    plan = solve(sc, solver="odrmstar", epsilon=10.0, time_limit=5.0).trimmed()
    s = ds.demo_samples(ds.Demo(sc, plan, 0), "wall", 1.0, np.random.default_rng(0), 14)
    f = ds.unpack_fields(s.field, 14)  # [T*N, 14, 9, 9]
    env = BatchGridEnv([sc])
    for t in range(plan.horizon):
        o = env.observe().flat()
        want = np.concatenate([o.field, o.motion, o.ctg], axis=1)
        assert np.array_equal(f[t * 2 : t * 2 + 2], want), t
        env.step(plan.actions[t][None])


@pytest.fixture(scope="module")
def tirl_m_ckpt(tmp_path_factory):
    net = build_network("tirl_m", {"dim": 32, "depth": 1, "heads": 2, "ffn": 64, "head_hidden": 32}, seed=0)
    path = tmp_path_factory.mktemp("tm") / "tirl_m.pt"
    save_checkpoint(path, net, ObservationSpec(channels=14), ActionSelection("softmax", 0.3))
    return path


def test_tirl_m_checkpoint_records_its_channels_and_refuses_observations_without_them(tirl_m_ckpt):
    pol = load(tirl_m_ckpt)
    assert pol.spec.channels == 14 and pol.spec.channel_names[-8:] == ob.MOTION_CHANNELS + ob.CTG_CHANNELS
    env = BatchGridEnv([Scenario(parse_grid(["...."]), [[0, 0]], [[0, 3]], 1.0, "one")])
    o = env.observe().flat()
    assert pol.q_values(o).shape == (1, 5)
    with pytest.raises(ValueError, match="motion"):
        pol.q_values(ob.Observation(o.field, o.prev_action, o.position))
    assert isinstance(pol, Policy)


def test_tirl_m_onnx_matches_torch(tirl_m_ckpt, tmp_path):
    pytest.importorskip("onnxruntime")
    from tirl_phys.policy.onnx_export import OnnxPolicy, example_observation, export_onnx

    path = export_onnx(load(tirl_m_ckpt), tmp_path / "m.onnx")
    obs = example_observation(16)
    a, b = load(tirl_m_ckpt).q_values(obs), OnnxPolicy(path).q_values(obs)
    assert np.allclose(a, b, atol=1e-4)


def test_eval_shield_simulate_run_a_tirl_m_policy(tirl_m_ckpt, scenario_file, tmp_path, capsys):
    from conftest import run_cli

    for extra in ([], ["--shield", "pibt"]):
        out = tmp_path / f"eval{len(extra)}"
        code, _, err = run_cli(
            capsys, "eval", "--solver", f"policy:{tirl_m_ckpt}", "--suite", "random:12:4:0.2:1", "--cases", "2",
            "--max-steps", "20", "--workers", "1", "--out", out, *extra,
        )  # fmt: skip
        assert code == 0, err
        assert json.loads((out / "report.json").read_text())["results"][0]["cases"] == 2
    code, _, err = run_cli(capsys, "simulate", scenario_file, "--policy", tirl_m_ckpt, "--out", tmp_path / "sim")
    assert code in (0, 1), err  # an untrained policy may miss its goals; it must run and be audited
    assert (tmp_path / "sim" / "audit.json").is_file()
