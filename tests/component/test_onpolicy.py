"""The reward wrappers; PPO/TRPO smoke runs and the bench (GAE is tests/unit/test_onpolicy.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import col_core  # noqa: F401
from col_core.evaluate import evaluate
from col_core.learn.onpolicy import BinarySuccess, LearnedReward, OnPolicyConfig, load_policy, train_ppo, train_trpo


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
