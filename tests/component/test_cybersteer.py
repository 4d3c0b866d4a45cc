"""CyberSteer (SPEC §6) learning on its task: a DDPG smoke run whose reward network learns from
interventions, and the trainer's refusal of batches the reward cache cannot serve."""

from __future__ import annotations

import pytest
import torch

from col_core.envs.quadrotor.avoidance import QuadrotorAvoidanceEnv
from col_core.learn.cybersteer import (
    FEATURE_DIM,
    CyberSteerConfig,
    CyberSteerTrainer,
    DepthFeatures,
    HumanLikeness,
    HumanSupervisor,
    collect_data,
    init_module,
)
from col_core.learn.ddpg import DDPG, DDPGConfig
from col_core.learn.trainer import TrainConfig
from col_core.pilots import avoidance_human

torch.set_num_threads(1)


def test_ddpg_with_cybersteer_runs_and_the_reward_network_learns_from_interventions():
    short = dict(max_steps=80)  # 4 s courses keep the smoke run short
    env, eval_env = DepthFeatures(QuadrotorAvoidanceEnv(**short)), DepthFeatures(QuadrotorAvoidanceEnv(**short))
    data = collect_data(env, avoidance_human(seed=0), demo_episodes=1, random_episodes=1, seed=50)
    assert len(data.human_obs) >= 80 and len(data.other_obs) > 0 and data.other_obs.shape[1] == FEATURE_DIM
    config = CyberSteerConfig(variant=1, fit_steps=20, refit_steps=5, refit_every=10, batch_size=32)
    module, fit = init_module(data, config, seed=0)
    assert {"loss", "accuracy"} <= set(fit)
    n_human, before = len(module.human_obs), module.updates
    weights = [p.detach().clone() for p in module.net.parameters()]
    algo = DDPG(FEATURE_DIM, 1, DDPGConfig(hidden=(32, 32), batch_size=32, buffer_size=400), seed=0)
    tc = TrainConfig(env_steps=150, learning_starts=40, eval_every=10_000, eval_episodes=1, final_eval_episodes=2)
    trainer = CyberSteerTrainer(env, eval_env, algo, tc, module,
                                intervener=HumanSupervisor(env, avoidance_human(seed=1)))
    final = trainer.run()
    assert final["phase"] == "final" and 0.0 <= final["eval_return"] <= 1.0
    assert algo.updates == 111 and trainer.human_samples > 10
    assert trainer.module_updates >= 1 and module.updates == before + 5 * trainer.module_updates
    assert len(module.human_obs) > n_human
    assert any(not torch.equal(a, b) for a, b in zip(weights, module.net.parameters()))
    batch = trainer._sample(False)
    assert batch.reward.abs().max() <= config.r_max and len(batch.reward) == 32


def test_cache_requires_plain_ddpg_batches():
    env = DepthFeatures(QuadrotorAvoidanceEnv())
    algo = DDPG(FEATURE_DIM, 1, DDPGConfig(hidden=(8,), buffer_size=10, prioritized=True), seed=0)
    with pytest.raises(ValueError):
        CyberSteerTrainer(env, env, algo, TrainConfig(env_steps=1), HumanLikeness(1))
