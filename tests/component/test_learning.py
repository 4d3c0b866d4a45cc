"""Algorithms and the trainer learning on a tiny problem (fast smoke runs); the learners' settings
are tests/unit/test_learning.py."""

from __future__ import annotations


import gymnasium as gym

import numpy as np
import pytest
import torch

from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.demos import Transitions, collect
from col_core.learn.trainer import OffPolicyTrainer, TrainConfig
from col_core.learn.types import make_batch


class Point(gym.Env):
    """Drive x to 0: x' = x + 0.2 a, reward -|x'|, 15 steps."""

    observation_space = gym.spaces.Box(-5, 5, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, self.t / 15], np.float32)

    def step(self, action):
        self.x = float(np.clip(self.x + 0.2 * float(np.asarray(action).reshape(-1)[0]), -5, 5))
        self.t += 1
        return self._obs(), -abs(self.x), False, self.t >= 15, {}


def expert(obs):
    return np.clip([-3.0 * obs[0]], -1, 1).astype(np.float32)


SMALL = dict(hidden=(32, 32), batch_size=64, pretrain_steps=200, buffer_size=10_000)


def _demos(n=10):
    return collect(Point(), expert, n, seed=100)[0]


def test_col_smoke_run_improves_over_its_initial_policy():
    algo = CoL(2, 1, CoLConfig(**SMALL), seed=0)
    before = evaluate(Point(), algo, 20, seed=0)["mean_return"]
    trainer = OffPolicyTrainer(Point(), Point(), algo, TrainConfig(env_steps=300, learning_starts=50, eval_every=300,
                                                                     eval_episodes=5, final_eval_episodes=20),
                               expert=_demos())
    final = trainer.run()
    expert_return = evaluate(Point(), expert, 20, seed=10_000)["mean_return"]
    assert final["eval_return"] > before + 1.0
    assert final["eval_return"] > expert_return - 1.5
    assert algo.updates == 200 + 251


def test_same_seed_same_weights_different_seed_different():
    def train(seed):
        algo = CoL(2, 1, CoLConfig(**SMALL), seed=seed)
        t = OffPolicyTrainer(Point(), Point(), algo, TrainConfig(env_steps=60, learning_starts=20, eval_every=1000,
                                                                   eval_episodes=1, final_eval_episodes=1, seed=seed),
                             expert=_demos(3))
        t.run()
        return torch.cat([p.flatten() for p in algo.actor.parameters()])

    a, b, c = train(1), train(1), train(2)
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_checkpoint_round_trip_gives_the_same_policy_and_optimiser_state():
    algo = CoL(2, 1, CoLConfig(**SMALL), seed=0)
    d = _demos(2)
    batch = make_batch(d.obs, d.action, d.reward, d.next_obs, d.done, np.ones(len(d), bool))
    for _ in range(5):
        algo.update(batch)
    state = algo.state_dict()
    other = CoL(2, 1, CoLConfig(**SMALL), seed=99)
    other.load_state_dict(state)
    obs = np.array([0.3, 0.1], np.float32)
    np.testing.assert_array_equal(algo.act(obs), other.act(obs))
    m1, m2 = algo.update(batch), other.update(batch)
    assert m1 == m2  # optimiser moments and targets came along too
    with pytest.raises(ValueError):
        CoL(3, 1, CoLConfig(**SMALL)).load_state_dict(state)


def test_bc_pretraining_loss_leaves_the_critic_alone():
    algo = CoL(2, 1, CoLConfig(**{**SMALL, "pretrain_loss": "bc"}), seed=0)
    before = [p.clone() for p in algo.critic.parameters()]
    d = _demos(2)
    batch = make_batch(d.obs, d.action, d.reward, d.next_obs, d.done, np.ones(len(d), bool))
    algo.update(batch, pretraining=True)
    assert all(torch.equal(a, b) for a, b in zip(before, algo.critic.parameters()))


def test_prioritized_trainer_updates_priorities_and_interventions_join_the_expert_buffer():
    algo = CoL(2, 1, CoLConfig(**{**SMALL, "prioritized": True}), seed=0)
    calls = {"n": 0}

    def intervene(obs, action):  # the "human" takes every third step
        calls["n"] += 1
        return (expert(obs), True) if calls["n"] % 3 == 0 else (action, False)

    t = OffPolicyTrainer(Point(), Point(), algo, TrainConfig(env_steps=90, learning_starts=10, eval_every=1000,
                                                               eval_episodes=1, final_eval_episodes=1),
                         expert=_demos(2), intervener=intervene)
    n_expert_before = len(t.expert_buffer)
    t.run()
    assert t.human_samples == 30 and len(t.expert_buffer) == n_expert_before + 30
    assert t.per.n_expert == n_expert_before + 30
    assert len(np.unique(t.per.priorities()[: len(t.per)])) > 2  # TD errors set the priorities


def test_pretraining_without_demos_is_refused():
    with pytest.raises(ValueError):
        OffPolicyTrainer(Point(), Point(), CoL(2, 1, CoLConfig(**SMALL)), TrainConfig())


def test_realtime_bc_trains_until_threshold_or_budget():
    d = _demos(5)
    bc = BC(2, 1, BCConfig(max_updates=50))
    out = bc.train_until(d.obs, d.action)
    assert out["updates"] == 50 or out["loss_bc"] < 0.005
    easy = BC(2, 1, BCConfig(loss_threshold=10.0))
    assert easy.train_until(d.obs, d.action)["updates"] == 1
    with pytest.raises(ValueError):
        bc.train_until(np.zeros((0, 2)), np.zeros((0, 1)))


def test_bc_baseline_fit_clones_the_expert():
    d = _demos(20)
    bc = BC(2, 1, BCConfig.baseline())
    bc.set_obs_scaling(d.obs.mean(0), d.obs.std(0))
    bc.fit(d.obs, d.action)
    cloned = evaluate(Point(), bc, 20, seed=0)["mean_return"]
    assert cloned > evaluate(Point(), expert, 20, seed=0)["mean_return"] - 0.5


def test_transitions_count_only_human_samples():
    d = _demos(3)
    mixed = Transitions.concat([d, d.select(np.arange(len(d)) < 10)])
    mixed.human[:5] = False
    assert mixed.human_samples == len(mixed) - 5 and len(mixed.only_human()) == len(mixed) - 5
    assert mixed.episode.max() == 3  # episodes renumbered across the parts
