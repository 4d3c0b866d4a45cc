"""Pure loss functions of the CoL actor-critic (SPEC §4, AAMAS-20 chapter).

    L = l_BC * L_BC + l_A * L_A + l_Q1 * L_Q1 + l_L2Q * L2(theta_Q) + l_L2pi * L2(theta_pi)

Modules and a batch in, a scalar tensor and a metrics dict out; no optimiser, no state.
Gradient flow is part of each definition:
- ``L_BC`` acts on expert samples only (``batch.is_expert``): agent samples give it no gradient;
- ``L_Q1``'s target ``r + gamma (1 - done) Q'(s', pi'(s'))`` is computed without gradient (target
  networks), and its Q(s, a) uses the stored action, so it trains the critic only;
- ``L_A = -Q(s, pi(s))`` trains the actor only: the critic's parameters are frozen for that
  forward pass, so the actor term never pushes the critic up.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import torch
from torch import nn

from col_core.learn.types import Batch


@dataclass(frozen=True)
class LossWeights:
    """The five weights of the combined loss (SPEC §4 defaults)."""

    bc: float = 1.0
    actor: float = 1.0
    q1: float = 1.0
    l2_critic: float = 1e-5
    l2_actor: float = 1e-5

    def __post_init__(self) -> None:
        for name in ("bc", "actor", "q1", "l2_critic", "l2_actor"):
            if getattr(self, name) < 0:
                raise ValueError(f"loss weight {name} must be >= 0")


def bc_loss(pred_action: torch.Tensor, action: torch.Tensor, is_expert: torch.Tensor) -> torch.Tensor:
    """``1/2 ||pi(s) - a_E||^2`` averaged over the expert samples of the batch (0 if none).

    Summed over action dimensions, averaged over expert samples: the scale does not depend on
    the batch's expert fraction.
    """
    mask = is_expert.to(pred_action.dtype)
    per_sample = 0.5 * ((pred_action - action) ** 2).sum(dim=-1)
    return (per_sample * mask).sum() / mask.sum().clamp(min=1.0)


def td_target(reward: torch.Tensor, done: torch.Tensor, next_q: torch.Tensor, gamma: float) -> torch.Tensor:
    """One-step return ``R_1 = r + gamma (1 - done) Q'(s', pi'(s'))``, detached."""
    return (reward + gamma * (1.0 - done) * next_q).detach()


def q1_loss(q: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """``1/2 (R_1 - Q(s, a))^2``, averaged (importance-weighted under prioritized replay)."""
    err = 0.5 * (target.detach() - q) ** 2
    return err.mean() if weights is None else (weights * err).mean()


def actor_q_loss(q_pi: torch.Tensor, scale: torch.Tensor | float = 1.0) -> torch.Tensor:
    """``-Q(s, pi(s))`` averaged; ``scale`` divides it (1 for the seed's loss)."""
    return -q_pi.mean() / scale


def l2(module: nn.Module) -> torch.Tensor:
    """Sum of squared weights of the module's linear layers (biases are not regularised)."""
    total = torch.zeros(())
    for m in module.modules():
        if isinstance(m, nn.Linear):
            total = total + (m.weight**2).sum()
    return total


@contextmanager
def frozen(module: nn.Module):
    """Temporarily stop gradients into ``module``'s parameters (not through its inputs)."""
    params = [p for p in module.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield module
    finally:
        for p in params:
            p.requires_grad_(True)


def member_values(critic: nn.Module, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Each critic member's Q, ``[n, B]``; a single critic is an ensemble of one."""
    if hasattr(critic, "member_values"):
        return critic.member_values(obs, action)
    return critic(obs, action).unsqueeze(0)


def target_values(critic_target: nn.Module, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """The target critic's value in the TD target, ``[B]``: one critic's Q, or the minimum over
    a random ``target_subset`` of an ensemble's members (RLPD / REDQ's clipped double Q)."""
    values = member_values(critic_target, obs, action)
    if values.shape[0] == 1:
        return values[0]
    pick = torch.randperm(values.shape[0])[: critic_target.target_subset]
    return values[pick].min(0).values


def col_loss(
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    batch: Batch,
    weights: LossWeights,
    gamma: float,
    q_scale: str = "none",
) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
    """The combined CoL loss on one batch, its components (detached) for logging, and the
    per-sample TD errors ``R_1 - Q(s, a)`` (detached; prioritized replay needs them).

    ``q_scale``: ``"none"`` is the seed's ``L_A``; ``"mean_abs"`` divides ``L_A`` by the batch's
    mean |Q(s, pi(s))| (detached), a documented remedy that keeps the actor's Q term of order 1
    beside the BC term whatever the reward scale (as TD3+BC does).
    """
    with torch.no_grad():
        next_q = target_values(critic_target, batch.next_obs, actor_target(batch.next_obs))
    target = td_target(batch.reward, batch.done, next_q, gamma)
    qs = member_values(critic, batch.obs, batch.action)
    # Each member regresses on the same target; the sum gives each the gradient a lone critic
    # gets (an ensemble of one is the seed's loss exactly), the logged value is the mean.
    member_q1 = torch.stack([q1_loss(q_i, target, batch.weights) for q_i in qs])
    loss_q1, q = member_q1.sum(), qs.mean(0)
    pi = actor(batch.obs)
    with frozen(critic):
        q_pi = member_values(critic, batch.obs, pi).mean(0)
    scale = q_pi.detach().abs().mean().clamp(min=1e-6) if q_scale == "mean_abs" else 1.0
    if q_scale not in ("none", "mean_abs"):
        raise ValueError(f"unknown q_scale {q_scale!r}")
    loss_a = actor_q_loss(q_pi, scale)
    loss_bc = bc_loss(pi, batch.action, batch.is_expert)
    l2_q, l2_pi = l2(critic), l2(actor)
    total = (weights.bc * loss_bc + weights.actor * loss_a + weights.q1 * loss_q1
             + weights.l2_critic * l2_q + weights.l2_actor * l2_pi)
    metrics = {
        "loss": total, "loss_bc": loss_bc, "loss_actor": loss_a, "loss_q1": member_q1.mean(),
        "l2_critic": l2_q, "l2_actor": l2_pi, "q_mean": q.mean(), "q_pi_mean": q_pi.mean(),
        "td_abs": (target - q).abs().mean(),
    }
    if qs.shape[0] > 1:
        metrics["q_spread"] = qs.std(0).mean()  # the members' disagreement (an uncertainty)
    return total, {k: v.detach() for k, v in metrics.items()}, (target - q).detach()
