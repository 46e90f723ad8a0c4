"""Batched evaluation == the per-case reference loop (tirl_phys.rollout.rollout), case by case.

Seeding contract (streams.py): case k of a setting (H, W, N) under seed s draws from
``case_rng(s, (H, W), N, k)`` only, so the batched run, a run of any subset of cases and the
reference loop with that generator give identical episodes.
"""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.baselines import GreedyPolicy, RandomPolicy
from tirl_phys.benchmarks import load_dhc
from tirl_phys.evaluate.episodes import policy_episodes
from tirl_phys.evaluate.streams import SplitGenerator, SplitUnsupported, case_rng
from tirl_phys.generate import random_suite
from tirl_phys.rollout import rollout


def reference(scenarios, cases, policy, limit, seed):
    """(success, steps, soc, bounces) per case from the plain per-case loop, run to the limit."""
    out = {}
    for sc, k in zip(scenarios, cases):
        rng = None if seed is None else case_rng(seed, sc.shape, sc.num_agents, k)
        plan, ok = rollout(sc, policy, limit, rng)
        pos, act = plan.positions, plan.actions
        bounces = int(((act != 0) & np.all(pos[1:] == pos[:-1], axis=-1)).sum())
        out[k] = (ok, plan.horizon, plan.sum_of_costs(sc.goals) if ok else None, bounces)
    return out


def batched(scenarios, cases, policy, limit, seed, deterministic=False):
    recs = policy_episodes(scenarios, cases, policy, limit, seed=seed, deterministic=deterministic)
    return {r.case: (r.success, r.steps, r.soc, r.bounces) for r in recs}


def test_greedy_random_tie_break_batched_equals_per_case():
    scs = load_dhc(40, 8)[:16]
    cases = list(range(16))
    pol = GreedyPolicy("random")
    got = batched(scs, cases, pol, 256, seed=3)
    assert got == reference(scs, cases, pol, 256, seed=3)
    assert 0 < sum(v[0] for v in got.values()) < 16  # a mix of successes and failures: the test can fail


def test_deterministic_early_stop_equals_running_to_the_limit():
    scs = load_dhc(40, 16)[:12]
    cases = list(range(12))
    pol = GreedyPolicy("first")
    recs = policy_episodes(scs, cases, pol, 256, deterministic=True)
    assert any(r.end == "repeat" for r in recs)  # the early stop did happen
    got = {r.case: (r.success, r.steps, r.soc, r.bounces) for r in recs}
    assert got == reference(scs, cases, pol, 256, seed=None)


def test_random_policy_on_random_suite_and_subsets():
    scs = random_suite(7, 12, 4, 0.2, 10)
    cases = list(range(10))
    pol = RandomPolicy()
    full = batched(scs, cases, pol, 64, seed=11)
    assert full == reference(scs, cases, pol, 64, seed=11)
    # any subset (a resumed run, a chunk, another worker) gives the same episodes
    part = batched([scs[k] for k in (2, 5, 9)], [2, 5, 9], pol, 64, seed=11)
    assert part == {k: full[k] for k in (2, 5, 9)}
    # and another seed gives other episodes
    assert batched(scs, cases, pol, 64, seed=12) != full


class ScalarDrawPolicy:
    """Draws one scalar per call (cannot be split per case): the evaluator must fall back, not diverge."""

    border = "wall"

    def __init__(self):
        self.inner = GreedyPolicy("random")

    def act(self, obs, rng=None):
        if rng.random() < 0.3:  # a scalar draw first
            return rng.integers(0, 5, size=len(obs))
        return self.inner.act(obs, rng)


def test_unsplittable_policy_falls_back_to_per_case_calls():
    scs = random_suite(5, 10, 3, 0.2, 6)
    cases = list(range(6))
    pol = ScalarDrawPolicy()
    assert batched(scs, cases, pol, 48, seed=0) == reference(scs, cases, pol, 48, seed=0)


def test_split_generator_serves_each_case_its_own_draws():
    gens = [case_rng(0, (8, 8), 3, k) for k in range(4)]
    refs = [case_rng(0, (8, 8), 3, k) for k in range(4)]
    split = SplitGenerator(gens, 3)
    assert isinstance(split, np.random.Generator)
    got = split.random((12, 5))
    want = np.concatenate([g.random((3, 5)) for g in refs])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(split.integers(0, 5, 12), np.concatenate([g.integers(0, 5, 3) for g in refs]))
    np.testing.assert_array_equal(split.gumbel(size=(12, 5)), np.concatenate([g.gumbel(size=(3, 5)) for g in refs]))
    lo = np.arange(12.0)  # an argument aligned with the robots is split with them
    np.testing.assert_array_equal(
        split.uniform(lo, lo + 1),
        np.concatenate([g.uniform(lo[3 * i : 3 * i + 3], lo[3 * i : 3 * i + 3] + 1) for i, g in enumerate(refs)]),
    )
    for bad in (lambda: split.random(), lambda: split.random(5), lambda: split.spawn(2), lambda: split.permutation(3)):
        with pytest.raises(SplitUnsupported):
            bad()
    # a refused draw consumed nothing
    np.testing.assert_array_equal(split.random((12,)), np.concatenate([g.random(3) for g in refs]))


def test_batch_actor_makes_one_policy_call_per_step():
    scs = load_dhc(40, 4)[:20]
    pol = GreedyPolicy("random")
    calls = []

    class Counting:
        border = "wall"

        def act(self, obs, rng=None):
            calls.append(len(obs))
            return pol.act(obs, rng)

    recs = policy_episodes(scs, list(range(20)), Counting(), 256, seed=0)
    longest = max(r.steps for r in recs)
    assert len(calls) == longest  # one call per step, however many cases are active
    assert calls[0] == 20 * 4 and min(calls) >= 4  # active cases only
    assert sorted(calls, reverse=True) == calls


@pytest.fixture(scope="module")
def tirl_checkpoint(tmp_path_factory):
    pytest.importorskip("torch")
    policy = pytest.importorskip("tirl_phys.policy")
    from tirl_phys.policy.networks import build_network

    path = tmp_path_factory.mktemp("ckpt") / "tirl_random.pt"
    policy.save_checkpoint(path, build_network("tirl", seed=0), selection=policy.ActionSelection("softmax", 1.0))
    return path


@pytest.mark.parametrize("mode", ["softmax", "greedy"])
def test_learned_policy_batched_equals_per_case(tirl_checkpoint, mode):
    import torch

    from tirl_phys.policy import ActionSelection, load

    torch.set_num_threads(1)
    pol = load(tirl_checkpoint, selection=ActionSelection(mode, temperature=1.0))
    scs = random_suite(2, 10, 3, 0.15, 6)
    cases = list(range(6))
    seed = 4 if mode == "softmax" else None
    kinds = []

    class Watch:  # records what the evaluator hands the policy
        border = pol.border

        def act(self, obs, rng=None):
            kinds.append(type(rng).__name__)
            return pol.act(obs, rng)

    got = batched(scs, cases, Watch(), 32, seed, deterministic=mode == "greedy")
    assert got == reference(scs, cases, pol, 32, seed)
    # sampled: every step was ONE call with the per-case split streams; greedy: no randomness at all
    assert set(kinds) == ({"SplitGenerator"} if mode == "softmax" else {"NoneType"})
