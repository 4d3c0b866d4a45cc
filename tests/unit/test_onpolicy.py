"""GAE against a plain loop and against SB3's RolloutBuffer, and the on-policy settings' validation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from col_core.learn.onpolicy import OnPolicyConfig, gae


def _loop_gae(r, v, d, last, gamma, lam):
    """The textbook recursion, one step at a time, no vectorisation."""
    n = len(r)
    adv = [0.0] * n
    nxt_adv = 0.0
    for t in reversed(range(n)):
        nxt_v = last if t == n - 1 else v[t + 1]
        delta = r[t] + gamma * nxt_v * (1 - d[t]) - v[t]
        nxt_adv = delta + gamma * lam * (1 - d[t]) * nxt_adv
        adv[t] = nxt_adv
    return np.array(adv)


ROLLOUT = dict(r=[1.0, 0.0, -0.5, 2.0, 0.3, 1.2, 0.0], v=[0.5, 0.2, -0.1, 0.8, 0.0, 0.4, 0.9],
               d=[0, 0, 1, 0, 0, 1, 0], last=0.7)


def test_gae_matches_plain_loop():
    R = ROLLOUT
    adv, ret = gae(R["r"], R["v"], R["d"], R["last"], gamma=0.9, lam=0.8)
    np.testing.assert_allclose(adv, _loop_gae(R["r"], R["v"], R["d"], R["last"], 0.9, 0.8), rtol=1e-12)
    np.testing.assert_allclose(ret, adv + np.array(R["v"]))


def test_gae_hand_value_single_step():
    # one terminal step: A = r - V
    adv, _ = gae([2.0], [0.5], [1.0], 10.0, 0.99, 0.95)
    assert adv[0] == pytest.approx(1.5)
    # one non-terminal step: A = r + gamma V' - V
    adv, _ = gae([2.0], [0.5], [0.0], 10.0, 0.9, 0.95)
    assert adv[0] == pytest.approx(2.0 + 9.0 - 0.5)


def test_gae_agrees_with_sb3_rollout_buffer():
    from stable_baselines3.common.buffers import RolloutBuffer

    R = ROLLOUT
    n = len(R["r"])
    obs_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    buf = RolloutBuffer(n, obs_space, act_space, device="cpu", gamma=0.9, gae_lambda=0.8, n_envs=1)
    # SB3 stores episode_start[t] = "obs t begins an episode" = done after step t - 1
    starts = [1.0] + R["d"][:-1]
    for t in range(n):
        buf.add(np.zeros((1, 2), np.float32), np.zeros((1, 1), np.float32), np.array([R["r"][t]]),
                np.array([starts[t]]), torch.tensor([R["v"][t]]), torch.tensor([0.0]))
    buf.compute_returns_and_advantage(last_values=torch.tensor([R["last"]]), dones=np.array([R["d"][-1]]))
    adv, ret = gae(R["r"], R["v"], R["d"], R["last"], gamma=0.9, lam=0.8)
    np.testing.assert_allclose(buf.advantages[:, 0], adv, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(buf.returns[:, 0], ret, rtol=1e-5, atol=1e-6)


def test_gae_vectorised_columns_are_independent():
    R = ROLLOUT
    r = np.stack([R["r"], R["r"][::-1]], 1)
    v = np.stack([R["v"], R["v"][::-1]], 1)
    d = np.stack([R["d"], R["d"][::-1]], 1)
    adv, _ = gae(r, v, d, np.array([R["last"], 0.1]), 0.9, 0.8)
    np.testing.assert_allclose(adv[:, 1], gae(r[:, 1], v[:, 1], d[:, 1], 0.1, 0.9, 0.8)[0])


def test_gae_rejects_bad_shapes():
    with pytest.raises(ValueError):
        gae([1.0, 2.0], [0.0], [0, 0], 0.0)


def test_config_validation():
    with pytest.raises(ValueError):
        OnPolicyConfig(total_timesteps=0)
    with pytest.raises(ValueError):
        OnPolicyConfig(gamma=1.5)
