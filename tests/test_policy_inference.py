"""Policy inference: selection rules (greedy ties, seeded softmax), batching equivalences, the PolicyLike contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tirl_phys.generate import random_scenario
from tirl_phys.grid import BatchGridEnv
from tirl_phys.observation import Observation
from tirl_phys.policy import ActionSelection, Policy, PolicyLike, build_network, load, save_checkpoint, select_actions
from tirl_phys.policy.onnx_export import example_observation
from tirl_phys.rollout import rollout

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def policy():
    return Policy.from_network(build_network("tirl", seed=0))


def test_greedy_breaks_ties_by_lowest_index():
    q = np.array([[1.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0, 2.0], [0.0] * 5, [-1, -1, -1, -1, -0.5]])
    got = select_actions(q, ActionSelection("greedy"), np.random.default_rng(0))
    np.testing.assert_array_equal(got, [0, 3, 0, 4])


def test_softmax_is_reproducible_per_seed_and_samples_each_robot_independently():
    q = np.tile(np.array([0.0, 1.0, 2.0, 0.5, -1.0]), (20000, 1))
    sel = ActionSelection("softmax", temperature=1.0)
    a = select_actions(q, sel, np.random.default_rng(42))
    np.testing.assert_array_equal(a, select_actions(q, sel, np.random.default_rng(42)))
    assert not np.array_equal(a, select_actions(q, sel, np.random.default_rng(43)))
    p = np.exp(q[0]) / np.exp(q[0]).sum()
    freq = np.bincount(a, minlength=5) / len(a)
    np.testing.assert_allclose(freq, p, atol=0.01)  # 20k draws: standard error < 0.004
    # one draw per robot: a generator that already drew once gives the next robots' draws
    rng = np.random.default_rng(7)
    first = select_actions(q[:10], sel, rng)
    rest = select_actions(q[:10], sel, rng)
    both = select_actions(q[:20], sel, np.random.default_rng(7))
    np.testing.assert_array_equal(np.concatenate([first, rest]), both)


def test_softmax_temperature():
    q = np.tile(np.array([0.0, 1.0, 0.0, 0.0, 0.0]), (5000, 1))
    cold = select_actions(q, ActionSelection("softmax", 0.01), np.random.default_rng(0))
    assert np.all(cold == 1)
    hot = select_actions(q, ActionSelection("softmax", 100.0), np.random.default_rng(0))
    np.testing.assert_allclose(np.bincount(hot, minlength=5) / 5000, 0.2, atol=0.03)
    # never picks an action whose probability underflows to zero
    q = np.array([[0.0, -1e4, -1e4, -1e4, -1e4]] * 100)
    assert np.all(select_actions(q, ActionSelection("softmax", 1.0), np.random.default_rng(0)) == 0)


def test_selection_validation():
    with pytest.raises(ValueError, match="mode"):
        ActionSelection("argmax")
    with pytest.raises(ValueError, match="temperature"):
        ActionSelection("softmax", 0.0)


def test_policy_act_greedy_and_softmax(policy):
    obs = example_observation(50, seed=1)
    q = policy.q_values(obs)
    assert q.shape == (50, 5) and q.dtype == np.float32
    np.testing.assert_array_equal(policy.act(obs), np.argmax(q, axis=1))
    assert policy.deterministic and not policy.with_selection(ActionSelection("softmax")).deterministic
    soft = policy.with_selection(ActionSelection("softmax", 0.05))
    a1, a2 = soft.act(obs, np.random.default_rng(5)), soft.act(obs, np.random.default_rng(5))
    np.testing.assert_array_equal(a1, a2)
    assert a1.dtype == np.int64 and a1.shape == (50,)
    # without an rng: the policy's own generator, seeded by the selection config
    b1 = policy.with_selection(ActionSelection("softmax", 1.0, seed=3)).act(obs)
    b2 = policy.with_selection(ActionSelection("softmax", 1.0, seed=3)).act(obs)
    np.testing.assert_array_equal(b1, b2)


def test_chunked_batches_equal_one_pass_and_leading_axes_are_kept(policy):
    obs = example_observation(1100, seed=4)
    q = policy.q_values(obs)
    one = Policy.from_network(policy.net)
    one.chunk = 10**6
    np.testing.assert_allclose(q, one.q_values(obs), atol=1e-5)
    for i in (0, 517, 1099):  # batch of one == row of the batch
        single = Observation(obs.field[i : i + 1], obs.prev_action[i : i + 1], obs.position[i : i + 1])
        np.testing.assert_allclose(policy.q_values(single)[0], q[i], atol=1e-5)
    grid = Observation(
        obs.field.reshape(11, 100, 6, 9, 9), obs.prev_action.reshape(11, 100, 5), obs.position.reshape(11, 100, 2)
    )
    np.testing.assert_allclose(policy.q_values(grid), q.reshape(11, 100, 5), atol=1e-5)
    assert policy.act(grid).shape == (11, 100)


def test_loaded_policy_runs_a_trace_equal_to_the_module(tmp_path):
    net = build_network("tirl", seed=4)
    pol = load(save_checkpoint(tmp_path / "p.pt", net))
    assert pol.frozen and isinstance(pol._forward, torch.jit.ScriptModule)
    live = Policy.from_network(net)
    assert not live.frozen and live._forward is net
    for batch in (1, 3, 700):  # the traced batch axis is dynamic, chunks included
        obs = example_observation(batch, seed=batch)
        np.testing.assert_allclose(pol.q_values(obs), live.q_values(obs), atol=1e-6)
    assert pol.with_selection(ActionSelection("softmax"))._forward is pol._forward


def test_uint8_and_bool_fields_agree(policy):
    obs = example_observation(8, seed=6)
    as_u8 = Observation(obs.field.astype(np.uint8), obs.prev_action, obs.position)
    np.testing.assert_array_equal(policy.q_values(obs), policy.q_values(as_u8))


def test_malformed_observation_is_refused(policy):
    obs = example_observation(4)
    with pytest.raises(ValueError, match="6, 9, 9"):
        policy.q_values(Observation(obs.field[:, :5], obs.prev_action, obs.position))
    with pytest.raises(ValueError, match="disagree"):
        policy.q_values(Observation(obs.field, obs.prev_action[:3], obs.position))


def test_policy_leaves_a_training_network_in_training_mode():
    net = build_network("tirl", seed=0).train()
    Policy.from_network(net).q_values(example_observation(2))
    assert net.training
    assert all(p.requires_grad for p in net.parameters())


def test_policy_drives_the_grid_env_and_the_reference_rollout(policy):
    assert isinstance(policy, PolicyLike)
    sc = random_scenario(np.random.default_rng(0), 12, 4, 0.2)
    env = BatchGridEnv([sc, sc], max_steps=6, border=policy.border)
    obs = env.reset()
    soft = policy.with_selection(ActionSelection("softmax", 1.0))
    rng = np.random.default_rng(9)
    while env.active.any():
        a = soft.act(obs.flat(), rng).reshape(2, 4)
        obs, *_ = env.step(a)
    plan, _ = rollout(sc, soft, 6, np.random.default_rng(9))
    plan2, _ = rollout(sc, soft, 6, np.random.default_rng(9))
    np.testing.assert_array_equal(plan.positions, plan2.positions)
    assert plan.positions.shape == (7, 4, 2)


def test_protocol_and_cli_imports_stay_torch_free():
    import subprocess
    import sys

    code = (
        "import sys; import tirl_phys.policy; from tirl_phys.policy.base import PolicyLike; "
        "import tirl_phys.commands.export_onnx; assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
