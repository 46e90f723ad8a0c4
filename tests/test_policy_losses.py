"""Losses against numbers worked out by hand for tiny batches."""

from __future__ import annotations

import math

import pytest
import torch

from tirl_phys.policy.losses import combined, ddqn_loss, hot_vectors, supcon_imitation_loss


def test_ddqn_loss_by_hand():
    q_s = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0], [0.5, 0.0, 0.0, 0.0, 0.0]], requires_grad=True)
    actions = torch.tensor([2, 0])
    rewards = torch.tensor([-0.075, 3.0])
    q_online_next = torch.tensor([[0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 9.0]])
    q_target_next = torch.tensor([[10.0, 20.0, 30.0, 40.0, 50.0], [1.0, 2.0, 3.0, 4.0, 5.0]])
    done = torch.tensor([False, True])
    loss = ddqn_loss(q_s, actions, rewards, q_online_next, q_target_next, done, gamma=0.9)
    # sample 0: Q(s,2)=3; online argmax at s' is action 1 -> target value 20 (not the target's own max 50)
    #           y = -0.075 + 0.9 * 20 = 17.925, error -14.925, squared 222.755625
    # sample 1: terminal -> y = r = 3, Q(s,0)=0.5, error -2.5, squared 6.25
    assert loss.item() == pytest.approx((222.755625 + 6.25) / 2, rel=1e-6)
    loss.backward()
    # d/dQ(s,a) of the mean squared error: 2 * (Q - y) / B at the taken action only
    want = torch.zeros(2, 5)
    want[0, 2], want[1, 0] = 2 * -14.925 / 2, 2 * -2.5 / 2
    assert torch.allclose(q_s.grad, want)


def test_ddqn_target_carries_no_gradient():
    q_next = torch.zeros(3, 5, requires_grad=True)
    q_tgt = torch.ones(3, 5, requires_grad=True)
    loss = ddqn_loss(torch.zeros(3, 5, requires_grad=True), torch.zeros(3, dtype=torch.long), torch.zeros(3), q_next,
                     q_tgt, torch.zeros(3), 0.99)  # fmt: skip
    loss.backward()
    assert q_next.grad is None and q_tgt.grad is None


def test_hot_vectors():
    h = hot_vectors(torch.tensor([3, 0]), tau=0.1)
    assert torch.allclose(h, torch.tensor([[-0.1, -0.1, -0.1, 0.9, -0.1], [0.9, -0.1, -0.1, -0.1, -0.1]]))


def test_supcon_loss_by_hand():
    q = torch.tensor([[1.0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0], [0, 1.0, 0, 0, 0]], requires_grad=True)
    expert = torch.tensor([0, 0, 1])
    tau = 0.5
    # h(0) = [0.5, -0.5, -0.5, -0.5, -0.5]; dot products with Q_0, Q_1, Q_2: 0.5, 0.25, -0.5; / tau: 1, 0.5, -1
    # anchor 0: positive {1}, contrast {1, 2}: -log(e^0.5 / (e^0.5 + e^-1))
    # anchor 1: positive {0}, contrast {0, 2}: -log(e^1 / (e^1 + e^-1))
    # anchor 2: expert action 1 occurs once -> no positive -> left out of the mean
    l0 = -math.log(math.exp(0.5) / (math.exp(0.5) + math.exp(-1.0)))
    l1 = -math.log(math.exp(1.0) / (math.exp(1.0) + math.exp(-1.0)))
    loss = supcon_imitation_loss(q, expert, tau)
    assert loss.item() == pytest.approx((l0 + l1) / 2, rel=1e-6)
    loss.backward()
    assert torch.isfinite(q.grad).all()


def test_supcon_loss_two_classes_by_hand():
    # float64: the loss is ~3e-5 here, below float32's resolution of a log-sum-exp around 18
    q = torch.tensor([[2.0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0], [0, 0, 0, 0, 1.0], [0, 0, 0, 0, 3.0]], dtype=torch.float64)
    expert = torch.tensor([0, 0, 4, 4])
    tau = 0.1
    # h(0) . Q_k = 0.9*Q_k0 - 0.1*(others): [1.8, 0.9, -0.1, -0.3]; h(4) . Q_k = [-0.2, -0.1, 0.9, 2.7]; / tau
    s0 = [18.0, 9.0, -1.0, -3.0]
    s4 = [-2.0, -1.0, 9.0, 27.0]

    def term(s, anchor, positive):
        denom = sum(math.exp(s[k]) for k in range(4) if k != anchor)
        return -math.log(math.exp(s[positive]) / denom)

    want = (term(s0, 0, 1) + term(s0, 1, 0) + term(s4, 2, 3) + term(s4, 3, 2)) / 4
    assert supcon_imitation_loss(q, expert, tau).item() == pytest.approx(want, rel=1e-9)


def test_supcon_perfect_imitation_scores_lower():
    expert = torch.tensor([0, 1, 2, 3, 4, 0, 1, 2, 3, 4])
    aligned = hot_vectors(expert, 0.1) * 5
    shuffled = aligned.roll(1, dims=0)
    assert supcon_imitation_loss(aligned, expert, 0.1) < supcon_imitation_loss(shuffled, expert, 0.1)


def test_supcon_without_any_positive_is_zero_and_differentiable():
    q = torch.randn(3, 5, requires_grad=True)
    loss = supcon_imitation_loss(q, torch.tensor([0, 1, 2]), 0.1)
    assert loss.item() == 0.0
    combined(loss, loss).backward()
    assert torch.equal(q.grad, torch.zeros(3, 5))
    with pytest.raises(ValueError, match="tau"):
        supcon_imitation_loss(q, torch.tensor([0, 0, 1]), 0.0)


def test_combined():
    assert combined(torch.tensor(2.0), torch.tensor(3.0), alpha=0.5, beta=2.0).item() == 7.0
