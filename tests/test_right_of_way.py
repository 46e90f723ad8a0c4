"""Issue 14: the right-of-way channel and tirl_p, the index-order expert, n-step returns, deployment collection."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from conftest import tiny_config as _cfg

from tirl_phys.errors import InputError
from tirl_phys.experts.priority import solve_priority
from tirl_phys.generate import random_suite
from tirl_phys.observation import FOV, RADIUS, outranking
from tirl_phys.policy import build_network, load, save_checkpoint
from tirl_phys.policy.inference import Policy
from tirl_phys.rollout import rollout
from tirl_phys.scenario import Scenario
from tirl_phys.train import Trainer, load_config
from tirl_phys.train import dataset as ds
from tirl_phys.train.replay import ReplayBuffer
from tirl_phys.validate import is_valid

torch.set_num_threads(1)


# ------------------------------------------------------------------ the channel
def test_outranking_marks_exactly_the_lower_indices_in_view():
    rng = np.random.default_rng(3)
    cells = np.stack([rng.choice(25 * 25, 40, replace=False) for _ in range(3)])  # distinct cells, as in any state
    pos = np.stack([cells // 25, cells % 25], axis=-1)  # [3, 40, 2]
    out = outranking(pos)  # [3, 40, 9, 9]
    for b in range(3):
        for i in range(40):
            want = np.zeros((FOV, FOV), bool)
            for j in range(i):  # only lower indices outrank agent i
                d = pos[b, j] - pos[b, i]
                if np.all(np.abs(d) <= RADIUS):
                    want[d[0] + RADIUS, d[1] + RADIUS] = True
            assert np.array_equal(out[b, i], want), (b, i)
    assert not outranking(pos[:, :1]).any()  # a lone robot is outranked by nobody


def test_rank_channel_is_a_subset_of_the_agent_channel_in_every_observation():
    from tirl_phys.grid import BatchGridEnv

    env = BatchGridEnv(random_suite(4, 15, 10, 0.2, 3))
    obs = env.observe()
    assert obs.rank.shape == obs.field.shape[:2] + (FOV, FOV)
    assert not (obs.rank & ~obs.field[:, :, 0]).any()
    assert obs.rank[:, 0].sum() == 0  # agent 0 has right of way over everyone
    assert obs.flat().rank.shape == (30, FOV, FOV)


def test_tirl_p_checkpoint_round_trip_and_spec(tmp_path):
    net = build_network("tirl_p", seed=1)
    assert net.in_channels == 7
    path = save_checkpoint(tmp_path / "p.pt", net)
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["observation"]["channels"] == 7 and card["observation"]["channel_names"][-1] == "outranking_agents"
    pol = load(path)
    sc = random_suite(2, 12, 6, 0.2, 1)[0]
    a, _ = rollout(sc, pol, 30, np.random.default_rng(0))
    b, _ = rollout(sc, Policy.from_network(net), 30, np.random.default_rng(0))
    assert np.array_equal(a.positions, b.positions)  # the traced checkpoint and the live net agree


def test_tirl_p_reads_the_channel_and_refuses_observations_without_it():
    net = build_network("tirl_p", seed=1)
    pol = Policy.from_network(net)
    from tirl_phys.grid import BatchGridEnv

    obs = BatchGridEnv(random_suite(4, 15, 10, 0.2, 1)).observe().flat()
    q = pol.q_values(obs)
    flipped = type(obs)(obs.field, obs.prev_action, obs.position, ~obs.rank)
    assert not np.allclose(q, pol.q_values(flipped))  # the 7th channel reaches the output
    with pytest.raises(ValueError, match="right-of-way"):
        pol.q_values(type(obs)(obs.field, obs.prev_action, obs.position))
    tirl = Policy.from_network(build_network("tirl", seed=1))
    assert np.allclose(tirl.q_values(obs), tirl.q_values(flipped))  # TIRL ignores it


def test_a_checkpoint_whose_spec_disagrees_with_its_network_is_refused(tmp_path):
    net = build_network("tirl", seed=1)
    path = save_checkpoint(tmp_path / "t.pt", net)
    raw = torch.load(path, weights_only=False)
    raw["observation"]["channels"] = 7
    raw["observation"]["channel_names"].append("outranking_agents")
    torch.save(raw, path)
    with pytest.raises(InputError, match="takes 6 channels"):
        load(path)


# ------------------------------------------------------------------ the index-order expert
def test_priority_plans_are_valid_and_give_way_by_index():
    solved = 0
    for sc in random_suite(11, 20, 12, 0.2, 10):
        res = solve_priority(sc, time_limit=10)
        if not res.solved:
            assert res.status in ("no_solution", "timeout")
            continue
        solved += 1
        assert is_valid(sc, res.plan)
        # agent 0 plans on the bare map: its path is a shortest one
        from tirl_phys.distance import distance_table

        d0 = distance_table(sc.obstacles, sc.goals[0])[tuple(sc.starts[0])]
        arrive = np.flatnonzero(~np.all(res.plan.positions[:, 0] == sc.goals[0], axis=-1))
        assert (arrive[-1] + 1 if len(arrive) else 0) == d0
    assert solved >= 8


def test_priority_corridor_the_lower_index_goes_first():
    # a 1-wide corridor with a side pocket: agents 0 and 1 want to pass each other; 1 must step aside
    grid = np.ones((3, 7), bool)
    grid[1, :] = False
    grid[0, 5] = False  # a pocket next to agent 1's start
    sc = Scenario(grid, np.array([[1, 0], [1, 6]]), np.array([[1, 6], [1, 0]]), 1.0, "corridor")
    res = solve_priority(sc)
    assert res.solved and is_valid(sc, res.plan)
    # agent 0 walks straight through (6 moves) while 1 waits in the pocket, then follows it out (t=6) and
    # walks to its goal (5 more moves)
    assert np.array_equal(res.plan.positions[:7, 0, 1], np.arange(7))
    assert np.any(np.all(res.plan.positions[:, 1] == [0, 5], axis=-1))  # agent 1 yields into the pocket
    assert res.plan.trimmed().horizon == 11


def test_priority_reports_an_order_without_a_plan():
    # agent 0's goal is the corridor cell agent 1 must cross: in index order 1 can never pass
    grid = np.ones((3, 5), bool)
    grid[1, :] = False
    sc = Scenario(grid, np.array([[1, 1], [1, 0]]), np.array([[1, 2], [1, 4]]), 1.0, "blocked")
    res = solve_priority(sc)
    assert res.status == "no_solution" and "agent 1" in res.reason
    plan, status = ds.solve_expert_detailed(sc, 10.0, 5.0, "priority")
    assert plan is None  # ODrM* (the fallback) proves it unsolvable too: 0 parks on the only corridor


def test_priority_demos_fall_back_to_odrmstar_and_record_the_labeller(tmp_path):
    cfg = load_config("tiny").replace(demo_expert="priority", network="tirl_p")
    index = ds.generate_demos(cfg, tmp_path, progress=False)
    demos = ds.load_demos(tmp_path)
    assert index["stages"][0]["solved"] == len(demos) > 0
    assert {d.plan.solver for d in demos} <= {"priority", "odrmstar"}
    assert any(d.plan.solver == "priority" for d in demos)
    for d in demos:
        assert is_valid(d.scenario, d.plan)
    s = ds.demo_samples(demos[0], "wall", 1.0, np.random.default_rng(0), channels=7)
    f = ds.unpack_fields(s.field, 7)  # [M, 7, 9, 9]
    assert f.shape[1] == 7 and not (f[:, 6] & ~f[:, 0]).any()
    s6 = ds.demo_samples(demos[0], "wall", 1.0, np.random.default_rng(0))
    assert np.array_equal(ds.unpack_fields(s6.field), f[:, :6])


def test_bad_demo_expert_is_refused():
    with pytest.raises(InputError, match="demo_expert"):
        load_config("tiny").replace(demo_expert="oracle")


# ------------------------------------------------------------------ n-step returns and deployment collection
def test_n_step_returns_are_the_discounted_sums_cut_at_the_episode_end(demos, tmp_path):
    n, gamma = 3, 0.9
    tr = Trainer(_cfg(n_step=n, gamma=gamma, env_max_steps=12), tmp_path, demos, progress=False)
    one = Trainer(_cfg(n_step=1, gamma=gamma, env_max_steps=12), tmp_path / "one", demos, progress=False)
    bounds, slots = [0], []  # one-step rows of step t: bounds[t] + j for the j-th running robot slots[t][j]
    while tr.episodes == 0:
        slots.append(np.flatnonzero(np.repeat(one.env.active, one.env.num_agents)).tolist())
        tr.collect()
        one.collect()  # same seeds: the same episodes, stored one step at a time
        bounds.append(one.replay.size)
    r1, rn = one.replay.arrays, tr.replay.arrays
    assert tr.replay.size == one.replay.size > 0
    assert np.array_equal(rn["field"][: bounds[-1]], r1["field"][: bounds[-1]])  # same rows, same order
    T, lengths = len(slots), set()
    for t in range(T):
        for j, s in enumerate(slots[t]):
            ret, k, end_row = 0.0, 0, None
            while k < n and t + k < T and s in slots[t + k]:  # the window stops where the robot's episode ended
                end_row = bounds[t + k] + slots[t + k].index(s)
                ret += gamma**k * float(r1["reward"][end_row])
                k += 1
            row = bounds[t] + j
            lengths.add(k)
            assert rn["reward"][row] == pytest.approx(ret, abs=1e-5)
            assert rn["discount"][row] == pytest.approx(gamma**k, rel=1e-6)
            assert np.array_equal(rn["next_field"][row], r1["next_field"][end_row])
            assert rn["done"][row] == r1["done"][end_row]
    assert n in lengths and min(lengths) == 1  # full windows and windows cut by the episode's end


def test_n_step_training_resumes_exactly(demos, tmp_path):
    cfg = _cfg(
        n_step=4,
        collect_temperature=0.5,
        target_tau=0.05,
        updates=500,
        checkpoint_every=40,
        val_every=400,
        env_max_steps=15,
        learning_starts=50,
        log_every=10,
    )
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    a = Trainer(cfg, a_dir, demos, progress=False)
    a.run(stop_after=40)
    assert a._pending  # interrupted inside an episode batch: the pending steps are part of the state
    shutil.copytree(a_dir, b_dir)
    a.run(stop_after=40)
    b = Trainer(cfg, b_dir, demos, resume=True, progress=False)
    b.run(stop_after=40)
    ra = [json.loads(x) for x in (a_dir / "metrics.jsonl").read_text().splitlines()]
    rb = [json.loads(x) for x in (b_dir / "metrics.jsonl").read_text().splitlines()]
    for r in ra + rb:
        r.pop("train_seconds", None)
    assert ra == rb and any(r.get("l1_ddqn") is not None for r in ra)
    for k, v in a.net.state_dict().items():
        assert torch.equal(v, b.net.state_dict()[k]), k


def test_deployment_collection_samples_the_softmax(demos, tmp_path):
    tr = Trainer(_cfg(collect_temperature=0.3), tmp_path, demos, progress=False)
    assert tr.epsilon() == 1.0  # epsilon-greedy would be uniformly random now; softmax at T=0.3 is not
    with torch.no_grad():
        tr.net.head[-1].bias.copy_(torch.tensor([0.0, 0.0, 5.0, 0.0, 0.0]))  # Q favours "down" by ~5
    for _ in range(10):
        tr.collect()
    acts = tr.replay.arrays["action"][: tr.replay.size]
    assert np.mean(acts == 2) > 0.9  # softmax(Q / 0.3) samples the preferred action
    with pytest.raises(InputError, match="n_step"):
        _cfg(n_step=0)


def test_tirl_p_trains_on_priority_labels_with_seven_channel_replay(tmp_path):
    cfg = _cfg(network="tirl_p", demo_expert="priority", updates=400, learning_starts=10)
    root = tmp_path / "demos"
    tr = Trainer(cfg, tmp_path / "run", root, progress=False)
    assert tr.samples.field.shape[1] == (7 * 81 + 7) // 8
    tr.run(stop_after=5)
    assert tr.replay.arrays["field"].shape[1] == 71
    clone = ReplayBuffer.from_state_dict(tr.replay.state_dict())
    assert clone.arrays["field"].shape[1] == 71


# ------------------------------------------------------------------ CLI: tirl_p runs wherever a policy runs
@pytest.fixture(scope="module")
def tirl_p_ckpt(tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("tp") / "tirl_p.pt", build_network("tirl_p", seed=3))


def test_eval_and_shield_run_a_tirl_p_policy(tirl_p_ckpt, tmp_path, capsys):
    from conftest import run_cli

    for extra in ([], ["--shield", "pibt"]):
        out = tmp_path / f"eval{len(extra)}"
        code, _, err = run_cli(
            capsys,
            "eval",
            "--solver",
            f"policy:{tirl_p_ckpt}",
            "--suite",
            "random:12:4:0.2:1",
            "--cases",
            "2",
            "--max-steps",
            "20",
            "--workers",
            "1",
            "--out",
            out,
            *extra,
        )
        assert code == 0, err
        rep = json.loads((out / "report.json").read_text())
        assert rep["solver"].startswith("policy:") and ("shield pibt" in rep["solver"]) == bool(extra)
        assert rep["results"][0]["cases"] == 2


def test_simulate_runs_a_tirl_p_policy_on_the_agvs(tirl_p_ckpt, scenario_file, tmp_path, capsys):
    from conftest import run_cli

    code, out, err = run_cli(capsys, "simulate", scenario_file, "--policy", tirl_p_ckpt, "--out", tmp_path / "sim")
    assert code in (0, 1), err  # an untrained policy may miss its goals; it must run and be audited
    assert (tmp_path / "sim" / "audit.json").is_file()
