"""GAE against a plain loop and against SB3's RolloutBuffer; the reward wrappers; PPO/TRPO smoke runs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import col_core  # noqa: F401
from col_core.evaluate import evaluate
from col_core.learn.onpolicy import (BinarySuccess, LearnedReward, OnPolicyConfig, gae, load_policy, train_ppo,
                                     train_trpo)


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


class _Toy(gym.Env):
    """Three steps; success when the summed action is positive."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.total = 0, 0.0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        self.total += float(action[0])
        done = self.t == 3
        return np.zeros(1, np.float32), 0.25, done, False, {"success": done and self.total > 0}


def test_binary_success_pays_one_at_successful_end_only():
    env = BinarySuccess(_Toy())
    env.reset(seed=0)
    rewards = [env.step(np.array([1.0]))[1] for _ in range(3)]
    assert rewards == [0.0, 0.0, 1.0]
    env.reset(seed=0)
    out = [env.step(np.array([-1.0])) for _ in range(3)]
    assert [o[1] for o in out] == [0.0, 0.0, 0.0]
    assert out[-1][4]["env_reward"] == 0.25


def test_learned_reward_replaces_reward_and_records_pairs():
    env = LearnedReward(_Toy(), lambda o, a: float(a[0]) * 2)
    env.reset(seed=0)
    assert env.step(np.array([0.5]))[1] == pytest.approx(1.0)
    env.step(np.array([0.1]))
    env.step(np.array([0.2]))
    obs, act, end = env.take()
    assert obs.shape == (3, 1) and act[:, 0].tolist() == pytest.approx([0.5, 0.1, 0.2])
    assert end.tolist() == [False, False, True]
    assert len(env.take()[0]) == 0


def test_config_validation():
    with pytest.raises(ValueError):
        OnPolicyConfig(total_timesteps=0)
    with pytest.raises(ValueError):
        OnPolicyConfig(gamma=1.5)


@pytest.mark.parametrize("trainer", [train_ppo, train_trpo])
def test_smoke_runs_and_evaluates(trainer, tmp_path):
    cfg = OnPolicyConfig(total_timesteps=256, n_steps=128, batch_size=64, n_epochs=2, binary_reward=True)
    curve_evals = []
    res = trainer("col/QuadrotorLanding2Action-v0", cfg, seed=0, out=tmp_path,
                  eval_fn=lambda p: curve_evals.append(1) or {"mean_return": 0.0}, eval_every=128)
    assert len(res.curve) == 2
    out = evaluate(gym.make("col/QuadrotorLanding2Action-v0"), res.policy, episodes=1, seed=0)
    assert 0.0 <= out["success_rate"] <= 1.0
    again = load_policy(tmp_path)
    obs, _ = gym.make("col/QuadrotorLanding2Action-v0").reset(seed=3)
    np.testing.assert_allclose(again.act(obs), res.policy.act(obs), atol=1e-6)


def test_bench_table_smoke(capsys):
    from col_core.bench.onpolicy import main

    argv = ["ppo-quad", "--env-steps", "128", "--seeds", "1", "--evals", "1", "--eval-episodes", "1",
            "--final-episodes", "1", "--actions", "2", "--no-save"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "command: python -m col_core.bench.onpolicy ppo-quad --env-steps 128" in out
    assert "ppo-2a" in out and "success" in out


@pytest.mark.parametrize("gusts", [False, True])
def test_bench_evaluates_ppo_in_the_air_it_trained_in(monkeypatch, gusts):
    import gymnasium as gym

    from col_core.bench import onpolicy as bench
    from col_core.learn.onpolicy import quadrotor_ppo_config

    made, real = [], gym.make

    def spy(env_id, **kw):
        made.append((env_id, kw))
        return real(env_id, **kw)

    monkeypatch.setattr(gym, "make", spy)
    cfg = bench.OnPolicyBenchConfig(env_steps=128, evals=1, eval_episodes=1, final_eval_episodes=1, gusts=gusts)
    row = bench._ppo_quad_job((2, 0, cfg))
    train_kwargs = quadrotor_ppo_config(gusts=gusts, total_timesteps=128).env_kwargs
    assert train_kwargs.get("gusts") is gusts
    evals = [kw for env_id, kw in made if env_id == bench.QUAD_IDS[2]]
    assert evals and all(kw == train_kwargs for kw in evals)  # training and evaluation envs alike
    assert len(row["success_per_100_episodes"]) == -(-row["training_episodes"] // 100)  # ceil


def test_bench_gail_on_the_calm_quadrotor_only(monkeypatch):
    import gymnasium as gym

    from col_core.bench import onpolicy as bench

    cfg = bench.OnPolicyBenchConfig(env_steps=128, seeds=1, evals=1, eval_episodes=1, final_eval_episodes=1,
                                    demos=1, gail_envs=("quad",), calm=True)
    fn, args = bench.jobs("gail", cfg)
    assert [(a[0], a[1]) for a in args] == [(bench.QUAD_IDS[4], "gail"), (bench.QUAD_IDS[4], "trpo")]
    made, real = [], gym.make

    def spy(env_id, **kw):
        made.append((env_id, kw))
        return real(env_id, **kw)

    monkeypatch.setattr(gym, "make", spy)
    row = fn(args[0])
    assert row["algo"] == "gail"
    # demonstrations, training and evaluation: every env but the one read for its sizes is calm
    calm = [kw.get("gusts") is False for env_id, kw in made if env_id == bench.QUAD_IDS[4]]
    assert sum(calm) >= 4 and len(calm) - sum(calm) <= 1


# ----------------------------------------------------------------------------- the quadrotor PPO baseline
def test_quadrotor_ppo_config_is_the_seeds_baseline():
    from col_core.learn.onpolicy import make_eval_env, quadrotor_ppo_config

    cfg = quadrotor_ppo_config(total_timesteps=1000)
    assert cfg.binary_reward and not cfg.normalize_advantage and cfg.total_timesteps == 1000
    assert cfg.env_kwargs == {"gusts": False}  # the demonstrations study's calm air
    env = make_eval_env("col/QuadrotorLanding2Action-v0", cfg)
    assert not env.unwrapped.config.gusts.enabled and env.unwrapped.config.n_actions == 2
    gusty = quadrotor_ppo_config(gusts=True, env_kwargs={"max_steps": 7})
    assert gusty.env_kwargs == {"max_steps": 7, "gusts": True}
    assert make_eval_env("col/QuadrotorLanding-v0", gusty).unwrapped.config.gusts.enabled
    # the training env gets the same kwargs
    from col_core.learn.onpolicy import make_env
    assert not make_env("col/QuadrotorLanding2Action-v0", cfg).unwrapped.config.gusts.enabled


class _NeverSucceeds(_Toy):
    """Never a success (zero binary reward everywhere); the observation is the time step / 3."""

    def step(self, action):
        _, r, term, trunc, info = super().step(action)
        return np.full(1, self.t / 3, np.float32), r, term, trunc, dict(info, success=False)


gym.register("col-test/Toy-v0", entry_point=_Toy)
gym.register("col-test/NeverSucceeds-v0", entry_point=_NeverSucceeds)


def test_training_episode_log_counts_every_episode_and_success():
    cfg = OnPolicyConfig(total_timesteps=192, n_steps=96, batch_size=32, n_epochs=1, binary_reward=True,
                         normalize_obs=False)
    res = train_ppo("col-test/Toy-v0", cfg, seed=0)
    eps = res.episodes
    assert len(eps) == 192 // 3
    assert [e["env_steps"] for e in eps] == list(range(3, 193, 3))
    assert all(e["length"] == 3 and e["env_reward"] == 0.25 for e in eps)
    assert 0 < sum(e["success"] for e in eps) < len(eps)  # a random policy sums > 0 about half the time
    none = train_ppo("col-test/NeverSucceeds-v0", cfg, seed=0).episodes
    assert len(none) == 64 and not any(e["success"] for e in none)


def test_quadrotor_settings_reach_sb3():
    from col_core.learn.onpolicy import quadrotor_ppo_config

    cfg = quadrotor_ppo_config(total_timesteps=64, n_steps=64, batch_size=32, n_epochs=1)
    res = train_ppo("col/QuadrotorLanding2Action-v0", cfg, seed=0)
    assert res.policy.model.normalize_advantage is False
    norm = res.policy.obs_norm
    assert norm.norm_obs and norm.norm_reward and norm.ret_rms.count > 1  # rewards scaled in training
    assert not res.env.unwrapped.config.gusts.enabled  # trained in calm air
    plain = train_ppo("col/QuadrotorLanding2Action-v0", OnPolicyConfig(total_timesteps=64, n_steps=64, batch_size=32,
                                                                       n_epochs=1), seed=0)
    assert plain.policy.model.normalize_advantage is True and not plain.policy.obs_norm.norm_reward
    with pytest.raises(ValueError):
        OnPolicyConfig(normalize_obs=False, normalize_reward=True)
