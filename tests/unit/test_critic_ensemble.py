"""The critic ensemble (RLPD / REDQ): the subset-minimum target, the per-member TD loss, and an
ensemble of one being the seed's single critic."""

import numpy as np
import pytest
import torch

from col_core.learn.col import CoL, CoLConfig
from col_core.learn.losses import LossWeights, col_loss, member_values, target_values
from col_core.learn.networks import CriticEnsemble, PairNet, make_critic, mlp
from col_core.learn.registry import ALGORITHMS, algo_config
from col_core.learn.types import make_batch
from tests.helpers import LinearActor


def _linear_ensemble(coefs: list[tuple[float, float]], subset: int) -> CriticEnsemble:
    """Members Q_i(s, a) = c1 s + c2 a (no hidden layer, no bias)."""
    ens = CriticEnsemble(1, 1, hidden=(), n=len(coefs), target_subset=subset)
    with torch.no_grad():
        for m, (c1, c2) in zip(ens.members, coefs, strict=True):
            lin = m.net[0]
            lin.weight.copy_(torch.tensor([[c1, c2]]))
            lin.bias.zero_()
    return ens


def _batch():
    return make_batch(obs=[[1.0], [2.0]], action=[[0.2], [-1.0]], reward=[1.0, 0.0],
                      next_obs=[[2.0], [0.0]], done=[0.0, 1.0], is_expert=[True, False])


def test_the_target_is_the_minimum_over_the_subset_of_target_members():
    ens = _linear_ensemble([(1.0, 0.0), (0.5, 0.0), (2.0, 0.0)], subset=3)
    s, a = torch.tensor([[2.0], [-1.0]]), torch.zeros(2, 1)
    assert torch.equal(member_values(ens, s, a), torch.tensor([[2.0, -1.0], [1.0, -0.5], [4.0, -2.0]]))
    # subset = n: the minimum of all members, per sample
    assert torch.equal(target_values(ens, s, a), torch.tensor([1.0, -2.0]))
    # subset = 1: one member's values, whichever was drawn
    one = _linear_ensemble([(1.0, 0.0), (0.5, 0.0), (2.0, 0.0)], subset=1)
    v = target_values(one, s, a)
    assert any(torch.equal(v, row) for row in member_values(one, s, a))


def test_a_single_critic_is_an_ensemble_of_one():
    critic = PairNet(1, 1, hidden=())
    s, a = torch.tensor([[1.0]]), torch.tensor([[0.5]])
    assert member_values(critic, s, a).shape == (1, 1)
    assert torch.equal(target_values(critic, s, a), critic(s, a))


def test_each_member_learns_the_target_as_a_lone_critic_would():
    # Two identical members Q = s + 2a, target critic Q' = 0.5 s + a (both members): the
    # ensemble's logged L_Q1 is the lone critic's, and each member gets the lone critic's gradient.
    batch, actor, actor_t = _batch(), LinearActor(0.5), LinearActor(1.0)
    ens = _linear_ensemble([(1.0, 2.0), (1.0, 2.0)], subset=2)
    ens_t = _linear_ensemble([(0.5, 1.0), (0.5, 1.0)], subset=2)
    lone, lone_t = _linear_ensemble([(1.0, 2.0)] * 2, 2).members[0], _linear_ensemble([(0.5, 1.0)] * 2, 2).members[0]
    w = LossWeights(bc=0.0, actor=0.0, l2_critic=0.0, l2_actor=0.0)
    total_e, m_e, td_e = col_loss(actor, ens, actor_t, ens_t, batch, w, gamma=0.5)
    total_1, m_1, td_1 = col_loss(actor, lone, actor_t, lone_t, batch, w, gamma=0.5)
    assert m_e["loss_q1"].item() == pytest.approx(m_1["loss_q1"].item()) == pytest.approx(0.5 * 1.1**2 / 2)
    assert total_e.item() == pytest.approx(2 * total_1.item())  # the sum over the two members
    assert torch.allclose(td_e, td_1) and m_e["q_spread"].item() == 0.0 and "q_spread" not in m_1
    total_e.backward()
    total_1.backward()
    for member in ens.members:
        assert torch.allclose(member.net[0].weight.grad, lone.net[0].weight.grad)


def test_the_actor_follows_the_members_mean():
    batch, actor, actor_t = _batch(), LinearActor(0.5), LinearActor(1.0)
    ens = _linear_ensemble([(1.0, 1.0), (1.0, 3.0)], subset=2)  # mean: Q = s + 2a
    w = LossWeights(bc=0.0, q1=0.0, l2_critic=0.0, l2_actor=0.0)
    _, m, _ = col_loss(actor, ens, actor_t, ens, batch, w, gamma=0.5)
    assert m["loss_actor"].item() == pytest.approx(-3.0)  # -mean(s + 2 * 0.5 s) over s = 1, 2
    assert m["q_spread"].item() > 0


def test_layer_norm_sits_before_each_hidden_activation():
    net = mlp([3, 8, 8, 1], "elu", layer_norm=True)
    kinds = [type(m).__name__ for m in net]
    assert kinds == ["Linear", "LayerNorm", "ELU", "Linear", "LayerNorm", "ELU", "Linear"]
    assert [type(m).__name__ for m in mlp([3, 8, 1])] == ["Linear", "ELU", "Linear"]


def test_make_critic_and_the_configs_checks():
    assert isinstance(make_critic(3, 2, (8,), "elu"), PairNet)
    ens = make_critic(3, 2, (8,), "elu", ensemble=4, layer_norm=True, target_subset=2)
    assert isinstance(ens, CriticEnsemble) and len(ens.members) == 4
    assert ens(torch.zeros(5, 3), torch.zeros(5, 2)).shape == (5,)
    for bad in ({"critic_ensemble": 0}, {"critic_ensemble": 3, "target_subset": 4}, {"target_subset": 0}):
        with pytest.raises(ValueError):
            CoLConfig(**bad)
    with pytest.raises(ValueError):
        CriticEnsemble(3, 2, n=1)


def test_an_ensemble_learner_round_trips_through_its_state_dict():
    algo = CoL(4, 2, CoLConfig(critic_ensemble=3, critic_layer_norm=True, batch_size=4), seed=1)
    algo.set_obs_scaling(np.ones(4), 2 * np.ones(4))
    batch = make_batch(obs=np.random.default_rng(0).normal(size=(4, 4)), action=np.zeros((4, 2)),
                       reward=[1.0, 0.0, 0.5, 0.2], next_obs=np.zeros((4, 4)), done=[0, 1, 0, 0],
                       is_expert=[True, True, False, False])
    metrics = algo.update(batch)
    assert {"loss_q1", "q_spread"} <= set(metrics)
    back = CoL.from_state_dict(algo.state_dict())
    obs = np.arange(4, dtype=np.float32)
    assert np.array_equal(back.act(obs), algo.act(obs))
    o, a = torch.zeros(2, 4), torch.zeros(2, 2)
    assert torch.equal(back.critic(o, a), algo.critic(o, a))


def test_the_seeds_single_critic_keeps_its_checkpoint_layout():
    keys = set(CoL(4, 2).critic.state_dict())
    assert keys == {"obs_mean", "obs_std", *(f"net.{i}.{p}" for i in (0, 2, 4, 6) for p in ("weight", "bias"))}


def test_the_rlpd_preset():
    c = algo_config("rlpd")
    assert (c.critic_ensemble, c.critic_layer_norm, c.target_subset, c.expert_fraction) == (10, True, 2, 0.5)
    assert c.pretrain_steps == 0 and c.weights.bc == 0.0
    assert ALGORITHMS["rlpd"].updates_per_step > 1 and ALGORITHMS["col"].updates_per_step == 1
