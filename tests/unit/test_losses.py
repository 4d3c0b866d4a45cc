"""The CoL loss terms on tiny hand-made tensors, values and gradient flow worked out by hand."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from col_core.learn.losses import LossWeights, actor_q_loss, bc_loss, col_loss, l2, q1_loss, td_target
from col_core.learn.types import make_batch
from tests.helpers import LinearActor


def test_bc_loss_averages_over_expert_samples_only():
    pred = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.5, 0.0]], requires_grad=True)
    act = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    loss = bc_loss(pred, act, torch.tensor([True, False, True]))
    assert loss.item() == pytest.approx((0.5 + 0.125) / 2)
    loss.backward()
    assert torch.equal(pred.grad[1], torch.zeros(2))  # no BC gradient from the agent sample
    assert torch.allclose(pred.grad[0], torch.tensor([-0.5, 0.0]))


def test_bc_loss_is_zero_without_expert_samples():
    pred = torch.ones(3, 2, requires_grad=True)
    assert bc_loss(pred, torch.zeros(3, 2), torch.zeros(3, dtype=torch.bool)).item() == 0.0


def test_td_target_bootstraps_only_non_terminal_and_is_detached():
    next_q = torch.tensor([2.0, 5.0], requires_grad=True)
    t = td_target(torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0]), next_q, 0.9)
    assert torch.allclose(t, torch.tensor([2.8, 0.0]))
    assert not t.requires_grad


def test_q1_loss_plain_and_importance_weighted():
    q = torch.tensor([1.0, 2.0])
    target = torch.tensor([2.0, 2.0])
    assert q1_loss(q, target).item() == pytest.approx(0.25)
    assert q1_loss(q, target, torch.tensor([2.0, 1.0])).item() == pytest.approx(0.5)


def test_actor_q_loss_and_its_scaling():
    assert actor_q_loss(torch.tensor([1.0, 3.0])).item() == -2.0
    assert actor_q_loss(torch.tensor([1.0, 3.0]), 2.0).item() == -1.0


def test_l2_sums_squared_weights_not_biases():
    lin = nn.Linear(2, 1)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0, 2.0]]))
        lin.bias.fill_(5.0)
    assert l2(nn.Sequential(lin)).item() == 5.0


class _Critic(nn.Module):
    def __init__(self, c1: float, c2: float):
        super().__init__()
        self.lin = nn.Linear(2, 1, bias=False)
        with torch.no_grad():
            self.lin.weight.copy_(torch.tensor([[c1, c2]]))

    def forward(self, s, a):
        return self.lin(torch.cat([s, a], -1)).squeeze(-1)


def _setup():
    # pi(s) = 0.5 s, pi'(s) = s, Q(s, a) = s + 2a, Q'(s, a) = 0.5 s + a
    actor, actor_t = LinearActor(0.5), LinearActor(1.0)
    critic, critic_t = _Critic(1.0, 2.0), _Critic(0.5, 1.0)
    batch = make_batch(obs=[[1.0], [2.0]], action=[[0.2], [-1.0]], reward=[1.0, 0.0],
                       next_obs=[[2.0], [0.0]], done=[0.0, 1.0], is_expert=[True, False])
    return actor, critic, actor_t, critic_t, batch


def test_col_loss_value_and_components_by_hand():
    actor, critic, actor_t, critic_t, batch = _setup()
    total, m, td = col_loss(actor, critic, actor_t, critic_t, batch, LossWeights(), gamma=0.5)
    # target = [1 + 0.5 * Q'(2, 2), 0] = [2.5, 0]; Q(s, a) = [1.4, 0]
    assert m["loss_q1"].item() == pytest.approx(0.5 * (1.1**2) / 2)
    assert m["loss_actor"].item() == pytest.approx(-3.0)  # -mean(Q(s, pi(s))) = -mean([2, 4])
    assert m["loss_bc"].item() == pytest.approx(0.5 * 0.3**2)  # expert sample only
    assert m["l2_actor"].item() == pytest.approx(0.25) and m["l2_critic"].item() == pytest.approx(5.0)
    assert total.item() == pytest.approx(0.045 - 3.0 + 0.3025 + 1e-5 * 5.0 + 1e-5 * 0.25)
    assert torch.allclose(td, torch.tensor([1.1, 0.0]))


def test_col_loss_gradients_flow_only_where_they_should():
    actor, critic, actor_t, critic_t, batch = _setup()
    total, _, _ = col_loss(actor, critic, actor_t, critic_t, batch, LossWeights(), gamma=0.5)
    total.backward()
    # Actor: -mean(2 s) from L_A, (0.5 - 0.2) * 1 from L_BC, 2 w 1e-5 from L2.
    assert actor.lin.weight.grad.item() == pytest.approx(-3.0 + 0.3 + 1e-5)
    # Critic: only L_Q1 and L2. Had L_A leaked into the critic it would add [-1.5, -0.75].
    expected = torch.tensor([[-0.55 + 2e-5, -0.11 + 4e-5]])
    assert torch.allclose(critic.lin.weight.grad, expected, atol=1e-6)
    # Targets never get gradients.
    assert actor_t.lin.weight.grad is None and critic_t.lin.weight.grad is None
    assert all(p.requires_grad for p in critic.parameters())  # unfrozen again afterwards


def test_bc_term_alone_gives_no_gradient_from_agent_samples():
    actor, critic, actor_t, critic_t, batch = _setup()
    agent_only = batch._replace(is_expert=torch.zeros(2, dtype=torch.bool))
    w = LossWeights(bc=1.0, actor=0.0, q1=0.0, l2_critic=0.0, l2_actor=0.0)
    total, _, _ = col_loss(actor, critic, actor_t, critic_t, agent_only, w, gamma=0.5)
    total.backward()
    assert actor.lin.weight.grad.abs().item() == 0.0


def test_mean_abs_scaling_divides_the_actor_term_by_mean_abs_q():
    actor, critic, actor_t, critic_t, batch = _setup()
    _, m, _ = col_loss(actor, critic, actor_t, critic_t, batch, LossWeights(), 0.5, q_scale="mean_abs")
    assert m["loss_actor"].item() == pytest.approx(-1.0)  # -3 / mean(|[2, 4]|)
    with pytest.raises(ValueError):
        col_loss(actor, critic, actor_t, critic_t, batch, LossWeights(), 0.5, q_scale="bogus")


def test_loss_weights_reject_negative():
    with pytest.raises(ValueError):
        LossWeights(bc=-1.0)
