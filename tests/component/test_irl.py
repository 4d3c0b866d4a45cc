"""GAIL and GCL learning runs: the pendulum's scripted expert, and smoke runs of GAIL on the lander
and GCL on the pendulum."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from col_core.learn.demos import collect
from col_core.learn.gail import GAILConfig, train_gail
from col_core.learn.gcl import GCLConfig, train_gcl
from col_core.learn.onpolicy import OnPolicyConfig
from col_core.pilots.pendulum import PendulumSwingUp


def test_pendulum_expert_is_near_optimal():
    from col_core.evaluate import evaluate

    res = evaluate(gym.make("Pendulum-v1"), PendulumSwingUp(), episodes=5, seed=0)
    assert res["mean_return"] > -250


def test_smoke_gail_on_lunar():
    env_id = "LunarLanderContinuous-v3"
    from col_core.learn.registry import demonstrator

    expert, _ = collect(gym.make(env_id), demonstrator(env_id, "clean"), 1, seed=0)
    cfg = OnPolicyConfig(total_timesteps=256, n_steps=128, batch_size=64)
    disc, res, fits = train_gail(env_id, expert, GAILConfig(disc_steps=3, batch_size=32), cfg, seed=0)
    assert len(fits) == 2 and disc.updates == 6 and np.isfinite(fits[-1]["loss"])
    assert res.policy.act(expert.obs[0]).shape == (2,)


def test_smoke_gcl_on_pendulum():
    expert, _ = collect(gym.make("Pendulum-v1"), PendulumSwingUp(), 2, seed=0)
    cfg = OnPolicyConfig(total_timesteps=400, n_steps=200, batch_size=100, n_epochs=1, normalize_obs=False)
    cost, res, fits = train_gcl("Pendulum-v1", expert, GCLConfig(cost_steps=2), cfg, seed=0)
    assert len(fits) == 2 and cost.updates == 4
    assert all(np.isfinite(f["loss"]) for f in fits) and fits[-1]["ess"] >= 1.0
    assert 0 < fits[-1]["ess_fraction"] <= 1.0
    assert res.policy.act(expert.obs[0]).shape == (1,)
