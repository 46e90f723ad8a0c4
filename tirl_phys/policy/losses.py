"""TIRL's training losses: Double DQN (L1) + supervised contrastive imitation (L2).

    loss = alpha * L1 + beta * L2                                    (``combined``)

L1, Double DQN (van Hasselt et al.): the online network picks the next action, the target
network values it, terminal transitions do not bootstrap:

    y_b  = r_b + gamma * (1 - done_b) * Q_target(s'_b, argmax_a Q_online(s'_b, a))
    L1   = mean_b (Q_online(s_b, a_b) - y_b)^2                       (y is a constant: no gradient)

L2, supervised contrastive imitation on expert actions a*_b (TIRL; SupCon, Khosla et al. 2020).
The anchor of sample i is the hot vector h(a*_i) in R^5 (1 - tau at a*_i, -tau elsewhere);
sample k is represented by its Q-values Q(s_k).  sim(u, v) = u . v, the plain dot product
(not normalised: Q-values carry the DDQN scale, so normalising would fight L1).

    P(i) = {p != i : a*_p = a*_i}     (positives: other samples with the same expert action)
    A(i) = {k != i}                   (SupCon's contrast set: everyone but the anchor)
    l_i  = -1/|P(i)| sum_{p in P(i)} log( exp(h_i . Q_p / tau) / sum_{k in A(i)} exp(h_i . Q_k / tau) )
    L2   = mean of l_i over the anchors with |P(i)| >= 1

Anchors whose expert action occurs only once in the batch have no positives: they are left
out of the mean (their log term is undefined), as in SupCon.  A batch with no positives at
all gives 0 (with a gradient path, so the combined loss still backpropagates).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..rules import NUM_ACTIONS


def ddqn_loss(
    q_online_s: torch.Tensor,
    actions: torch.Tensor,
    rewards: torch.Tensor,
    q_online_next: torch.Tensor,
    q_target_next: torch.Tensor,
    done: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """Double DQN MSE.  q_* float[B, 5]; actions int[B]; rewards float[B]; done bool/float[B] -> scalar."""
    q_sa = q_online_s.gather(1, actions.long().view(-1, 1)).squeeze(1)  # [B]
    with torch.no_grad():
        a_next = q_online_next.argmax(dim=1, keepdim=True)  # [B, 1], online net selects
        q_next = q_target_next.gather(1, a_next).squeeze(1)  # [B], target net evaluates
        y = rewards.to(q_sa.dtype) + gamma * (1.0 - done.to(q_sa.dtype)) * q_next  # [B]
    return F.mse_loss(q_sa, y)


def hot_vectors(
    expert_actions: torch.Tensor, tau: float, num_actions: int = NUM_ACTIONS, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """[B] -> float[B, 5]: 1 - tau at the expert action, -tau elsewhere."""
    return F.one_hot(expert_actions.long(), num_actions).to(dtype) - tau


def supcon_imitation_loss(q: torch.Tensor, expert_actions: torch.Tensor, tau: float) -> torch.Tensor:
    """Supervised contrastive imitation loss L2 (module docstring).  q float[B, 5]; expert_actions int[B]."""
    if not 0.0 < tau:
        raise ValueError(f"tau must be > 0 (TIRL uses 0 < tau < 0.2), got {tau}")
    a = expert_actions.long()
    B = q.shape[0]
    h = hot_vectors(a, tau, q.shape[1], q.dtype)  # [B, 5]
    logits = (h @ q.T) / tau  # [B(anchor i), B(sample k)]: sim(h_i, Q_k) / tau
    eye = torch.eye(B, dtype=torch.bool, device=q.device)
    logits = logits.masked_fill(eye, float("-inf"))  # k ranges over A(i) = everyone but i
    log_prob = logits - torch.logsumexp(logits, dim=1, keepdim=True)  # [B, B]
    pos = (a.view(-1, 1) == a.view(1, -1)) & ~eye  # [B, B] positives P(i)
    n_pos = pos.sum(dim=1)  # [B]
    has = n_pos > 0
    if not bool(has.any()):
        return q.sum() * 0.0  # no anchor has a positive: nothing to contrast
    # the diagonal is -inf but never a positive: zero it before the masked sum to avoid 0 * inf
    per_anchor = -(log_prob.masked_fill(~pos, 0.0).sum(dim=1)[has]) / n_pos[has]  # [A]
    return per_anchor.mean()


def combined(l1: torch.Tensor, l2: torch.Tensor, alpha: float = 1.0, beta: float = 1.0) -> torch.Tensor:
    """TIRL's total loss alpha * L1 + beta * L2."""
    return alpha * l1 + beta * l2
