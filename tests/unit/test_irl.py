"""GAIL's discriminator and GCL's importance-sampled cost: hand values and toy separations (the smoke
runs are tests/component/test_irl.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from col_core.learn.gail import GAILConfig, GAILDiscriminator, discriminator_loss, gail_reward
from col_core.learn.gcl import GCLConfig, GCLCost, Trajectory, gcl_loss, importance_weights, mixture_log_density, per_step
from col_core.learn.reward import RelabelledSampler, human_reward
from col_core.learn.types import Batch


def _sig(x):
    return 1 / (1 + math.exp(-x))


def test_discriminator_loss_hand_bce_batch_of_4():
    le = torch.tensor([2.0, -1.0, 0.5, 0.0])   # expert logits
    lp = torch.tensor([-3.0, 1.0, 0.2, -0.5])  # policy logits
    hand_e = -sum(math.log(_sig(x)) for x in le.tolist()) / 4
    hand_p = -sum(math.log(1 - _sig(x)) for x in lp.tolist()) / 4
    loss, m = discriminator_loss(le, lp)
    assert float(loss) == pytest.approx(hand_e + hand_p, rel=1e-6)
    assert m["acc_expert"] == pytest.approx(0.5)   # 2.0 and 0.5 are > 0
    assert m["acc_policy"] == pytest.approx(0.5)   # -3.0 and -0.5 are < 0


def test_reward_forms_hand_values():
    x = torch.tensor([0.0, 1.0])
    d = [_sig(0.0), _sig(1.0)]
    np.testing.assert_allclose(gail_reward(x, "logit"), [0.0, 1.0])
    np.testing.assert_allclose(gail_reward(x, "gail"), [-math.log(1 - v) for v in d], rtol=1e-6)
    np.testing.assert_allclose(gail_reward(x, "log_d"), [math.log(v) for v in d], rtol=1e-6)
    np.testing.assert_allclose(gail_reward(x, "bounded", 2.0), [2 * (2 * v - 1) for v in d], rtol=1e-6)
    with pytest.raises(ValueError):
        gail_reward(x, "nope")


def _toy_expert_policy(n=512, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    expert_act = (0.5 * obs[:, :1]).astype(np.float32)               # a = s0 / 2
    policy_act = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)  # random
    return obs, expert_act, policy_act


def test_discriminator_separates_expert_from_policy():
    obs, ea, pa = _toy_expert_policy()
    disc = GAILDiscriminator(2, 1, GAILConfig(lr=3e-3, batch_size=128), seed=0)
    m = disc.fit_pairs(obs, ea, obs, pa, steps=300)
    assert m["acc_expert"] > 0.8 and m["acc_policy"] > 0.7
    assert disc(obs, ea).mean() > disc(obs, pa).mean() + 1.0  # logit reward


def test_discriminator_has_reward_model_interface():
    obs, ea, pa = _toy_expert_policy(64)
    disc = GAILDiscriminator(2, 1, GAILConfig(batch_size=16, reward_form="bounded"), seed=0)
    labels = np.r_[np.ones(64), -np.ones(64)]
    disc.fit(np.r_[obs, obs], np.r_[ea, pa], labels, np.ones(128), steps=5)  # RewardModel.fit's signature
    assert disc.updates == 5 and isinstance(disc(obs[0], ea[0]), np.floating)
    batch = Batch(*(torch.as_tensor(x) for x in (obs[:4], ea[:4], np.zeros(4, np.float32), obs[:4],
                                                 np.zeros(4, np.float32), np.ones(4, bool), np.ones(4, np.float32),
                                                 np.arange(4))))
    sampler = type("S", (), {"sample": lambda self, n: batch})()
    relabelled = RelabelledSampler(sampler, human_reward(disc, 0.0)).sample(4)
    np.testing.assert_allclose(relabelled.reward.numpy(), disc(obs[:4], ea[:4]), rtol=1e-6)
    assert np.all(np.abs(relabelled.reward.numpy()) <= 1.0)
    clone = GAILDiscriminator.from_state_dict(disc.state_dict())
    np.testing.assert_allclose(clone(obs, ea), disc(obs, ea))


def test_importance_weights_hand_values_with_demos_in_background():
    # background = 2 policy samples + 1 demo; costs c, log q (sampler) and log p~ (demo density)
    costs = torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64)
    log_q = np.array([-1.0, -2.0, -6.0])      # the demo is unlikely under the sampler...
    log_p = np.array([-8.0, -9.0, -0.5])      # ...and likely under the demo density
    dens = [0.5 * math.exp(p) + 0.5 * math.exp(q) for p, q in zip(log_p, log_q)]
    np.testing.assert_allclose(mixture_log_density(log_p, log_q).numpy(), np.log(dens), rtol=1e-12)
    z = [math.exp(-c) / d for c, d in zip(costs.tolist(), dens)]
    w = importance_weights(costs, mixture_log_density(log_p, log_q))
    np.testing.assert_allclose(w.numpy(), np.array(z) / sum(z), rtol=1e-10)
    assert float(w.sum()) == pytest.approx(1.0)
    demo_costs = torch.tensor([0.5], dtype=torch.float64)
    loss, m = gcl_loss(demo_costs, costs, mixture_log_density(log_p, log_q))
    assert float(loss) == pytest.approx(0.5 + math.log(sum(z) / 3), rel=1e-10)
    assert m["ess"] == pytest.approx(1 / sum((v / sum(z)) ** 2 for v in z), rel=1e-8)


def test_mixture_log_density_balance_heuristic_hand_values():
    log_p, log_q = np.array([-1.0, -3.0]), np.array([-2.0, -0.5])
    hand = [math.log(0.25 * math.exp(p) + 0.75 * math.exp(q)) for p, q in zip(log_p, log_q)]
    np.testing.assert_allclose(mixture_log_density(log_p, log_q, 0.25).numpy(), hand, rtol=1e-12)
    with pytest.raises(ValueError):
        mixture_log_density(log_p, log_q, 1.0)


def _two_trajectory_background():
    """A 3-step policy sample and a 2-step demo, with per-step log q and log p~."""
    rng = np.random.default_rng(3)
    sample = Trajectory(rng.normal(size=(3, 2)).astype(np.float32), rng.normal(size=(3, 1)).astype(np.float32),
                        np.array([-1.0, -1.5, -0.7]))
    demo = Trajectory(rng.normal(size=(2, 2)).astype(np.float32), rng.normal(size=(2, 1)).astype(np.float32),
                      np.array([-4.0, -3.0]))
    log_p = [np.array([-6.0, -5.0, -7.0]), np.array([-0.2, -0.4])]  # log p~ per step
    return sample, demo, log_p


def test_gcl_step_weights_loss_hand_values():
    # per-step weights: the 5 background steps are the samples; mixture f = 2 demo steps / 5
    sample, demo, log_p = _two_trajectory_background()
    cost = GCLCost(2, 1, GCLConfig(weights="step"), seed=0)
    with torch.no_grad():
        c = cost.step_costs([sample, demo]).numpy()
    lq = np.r_[sample.log_q, demo.log_q]
    lp = np.concatenate(log_p)
    ld = np.log(0.4 * np.exp(lp) + 0.6 * np.exp(lq))
    z = np.exp(-c - ld)
    hand = c[3:].mean() + math.log(z.sum() / 5)
    m = cost.fit_trajectories([demo], [sample, demo], log_p, steps=1)  # metrics of the loss before the step
    assert m["loss"] == pytest.approx(hand, rel=1e-6)
    w = z / z.sum()
    assert m["ess"] == pytest.approx(1 / (w ** 2).sum(), rel=1e-6)
    assert m["ess_fraction"] == pytest.approx(m["ess"] / 5, rel=1e-9)
    # the paper's whole-trajectory weights on the same data: 2 samples, sums over steps, f = 1/2
    cost_t = GCLCost(2, 1, GCLConfig(weights="trajectory"), seed=0)
    C = np.array([c[:3].sum(), c[3:].sum()])
    LD = np.log(0.5 * np.exp([lp[:3].sum(), lp[3:].sum()]) + 0.5 * np.exp([lq[:3].sum(), lq[3:].sum()]))
    hand_t = C[1] + math.log(np.exp(-C - LD).sum() / 2)
    m_t = cost_t.fit_trajectories([demo], [sample, demo], log_p, steps=1)
    assert m_t["loss"] == pytest.approx(hand_t, rel=1e-6)
    assert abs(hand_t - hand) > 0.1  # the two estimators really differ on this data
    # "half": the paper's f = 1/2 for the per-step mixture too
    cost_h = GCLCost(2, 1, GCLConfig(weights="step", mixture="half"), seed=0)
    ld_h = np.log(0.5 * np.exp(lp) + 0.5 * np.exp(lq))
    hand_h = c[3:].mean() + math.log(np.exp(-c - ld_h).sum() / 5)
    assert cost_h.fit_trajectories([demo], [sample, demo], log_p, steps=1)["loss"] == pytest.approx(hand_h, rel=1e-6)


def test_per_step_needs_one_value_per_step():
    np.testing.assert_allclose(per_step([np.array([1.0, 2.0]), 3.0], [2, 1]), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        per_step([5.0], [3])  # a trajectory's sum cannot be split into steps


def test_quadratic_cost_is_nonnegative_and_state_only():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(50, 3)).astype(np.float32)
    a1, a2 = rng.normal(size=(50, 1)).astype(np.float32), rng.normal(size=(50, 1)).astype(np.float32)
    cost = GCLCost(3, 1, GCLConfig(cost_form="quadratic", feature_dim=4), seed=0)
    with torch.no_grad():
        c1, c2 = -cost(obs, a1), -cost(obs, a2)  # cost = -reward
        feats = cost.net.net(cost.net.scale(torch.as_tensor(obs))).numpy()
    assert np.all(c1 >= 0)
    np.testing.assert_allclose(c1, c2)  # no action dependence without the torque penalty
    np.testing.assert_allclose(c1, (feats ** 2).sum(1), rtol=1e-5)
    cost_u = GCLCost(3, 1, GCLConfig(cost_form="quadratic", feature_dim=4, action_weight=0.5), seed=0)
    np.testing.assert_allclose(-cost_u(obs, a1) + cost_u(obs, a2), 0.5 * (a1[:, 0] ** 2 - a2[:, 0] ** 2),
                               rtol=1e-4, atol=1e-5)
    clone = GCLCost.from_state_dict(cost_u.state_dict())
    np.testing.assert_allclose(clone(obs, a1), cost_u(obs, a1))


def test_gcl_cost_ranks_expert_below_random():
    # 1-step "trajectories": expert a = s0 / 2, sampler uniform on [-1, 1] (density 1/2)
    obs, ea, pa = _toy_expert_policy(128)
    demos = [Trajectory(obs[i : i + 1], ea[i : i + 1], 0.0) for i in range(64)]
    samples = [Trajectory(obs[i : i + 1], pa[i : i + 1], math.log(0.5)) for i in range(64, 128)]
    std = 0.05
    log_p = [float(-0.5 * ((t.act[0, 0] - 0.5 * t.obs[0, 0]) / std) ** 2 - math.log(std * math.sqrt(2 * math.pi)))
             for t in samples + demos]
    for d in demos:  # the demos under the (uniform) sampler
        d.log_q = math.log(0.5)
    cost = GCLCost(2, 1, GCLConfig(lr=3e-3), seed=0)
    cost.fit_trajectories(demos, samples + demos, np.array(log_p), steps=200)
    test_obs, test_ea, test_pa = _toy_expert_policy(256, seed=1)
    with torch.no_grad():
        c_expert = -cost(test_obs, test_ea).mean()
        c_random = -cost(test_obs, test_pa).mean()
    assert c_expert < c_random - 0.5
    # R_H = -c through the cycle's relabelling hook, and a checkpoint round trip
    o, a = torch.as_tensor(test_obs[:4]), torch.as_tensor(test_ea[:4])
    np.testing.assert_allclose(human_reward(cost, 0.0)(Batch(o, a, torch.zeros(4), o, torch.zeros(4),
                                                             torch.ones(4, dtype=torch.bool), torch.ones(4),
                                                             torch.arange(4))).numpy(), cost(test_obs[:4], test_ea[:4]))
    np.testing.assert_allclose(GCLCost.from_state_dict(cost.state_dict())(test_obs, test_ea), cost(test_obs, test_ea))
