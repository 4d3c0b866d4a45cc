"""On-policy baselines: Stable-Baselines3's PPO and sb3-contrib's TRPO, wrapped, plus our GAE.

What is wrapped (not rewritten): ``stable_baselines3.PPO`` and ``sb3_contrib.TRPO``, each with
its ``MlpPolicy`` (a diagonal-Gaussian actor and a separate value MLP), on one environment.
Both estimate advantages with GAE (Schulman et al. 2016) in
``stable_baselines3.common.buffers.RolloutBuffer.compute_returns_and_advantage``; ``gae`` below is
our own pure version of the same recursion, used by DAPG (dapg.py) and tested against both a
plain loop and SB3's buffer on the same numbers (tests/unit/test_onpolicy.py), which also shows the
library computes what we think it does.

Rewards: ``BinarySuccess`` replaces an env's reward by the seed's binary task completion (PPO
baseline of the demonstrations chapter, SPEC §2/§3): 1 at the last step of a successful episode
(``info["success"]``), 0 otherwise. ``LearnedReward`` replaces it by a learned ``R_H(s, a)``
(GAIL's discriminator, gail.py; GCL's cost, gcl.py) and records the (s, a) pairs the policy produced, for
the reward learner to read after each roll-out. Both keep the env's own reward in
``info["env_reward"]``.

Observation scaling: the quadrotor's observation mixes metres with pixel values near 160, so by
default SB3's ``VecNormalize`` standardises observations (running statistics, frozen for
evaluation); rewards are not normalised, except in ``quadrotor_ppo_config`` (the binary
reward: see there).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

import col_core  # noqa: F401  (registers the envs)


# ----------------------------------------------------------------------------- GAE
def gae(rewards, values, dones, last_value, gamma: float = 0.99, lam: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and lambda-returns of one roll-out.

    ``delta_t = r_t + gamma V(s_{t+1}) (1 - d_t) - V(s_t)``, ``A_t = delta_t + gamma lam (1 - d_t) A_{t+1}``,
    returns ``A_t + V(s_t)``. ``dones[t]`` is 1 where the episode *terminated* after step t (no
    bootstrap across it); ``last_value`` is ``V`` of the observation after the final step. A
    truncated (time-limit) step is not terminal: fold ``gamma V(s_T)`` into its reward, as SB3 does.
    Arrays are ``[T]`` or ``[T, n_envs]``.
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    d = np.asarray(dones, dtype=np.float64)
    if r.shape != v.shape or r.shape != d.shape or r.ndim not in (1, 2):
        raise ValueError("rewards, values and dones must share a shape [T] or [T, n_envs]")
    if not 0 <= gamma <= 1 or not 0 <= lam <= 1:
        raise ValueError("gamma and lam must lie in [0, 1]")
    next_v = np.concatenate([v[1:], np.asarray(last_value, dtype=np.float64).reshape((1,) + v.shape[1:])])
    nonterminal = 1.0 - d
    delta = r + gamma * next_v * nonterminal - v
    adv = np.zeros_like(r)
    running = np.zeros(r.shape[1:])
    for t in range(len(r) - 1, -1, -1):
        running = delta[t] + gamma * lam * nonterminal[t] * running
        adv[t] = running
    return adv, adv + v


# ----------------------------------------------------------------------------- reward wrappers
class BinarySuccess(gym.Wrapper):
    """Reward 1 at the end of a successful episode (``info["success"]``), 0 at every other step."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, env_reward=float(reward))
        done = terminated or truncated
        return obs, float(done and bool(info.get("success", False))), terminated, truncated, info


class LearnedReward(gym.Wrapper):
    """Reward ``reward_fn(obs, action)`` (an R_H: ``__call__(obs, actions) -> float``).

    ``record`` keeps every (obs, action) pair the policy sent, with episode boundaries, until the
    learner calls ``take()``. The action is the one the env received (SB3 clips to the box).
    """

    def __init__(self, env: gym.Env, reward_fn, record: bool = True):
        super().__init__(env)
        self.reward_fn, self.record = reward_fn, record
        self._obs = None
        self._rows: list[tuple[np.ndarray, np.ndarray, bool]] = []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        a = np.asarray(action, dtype=np.float32)
        r = float(self.reward_fn(np.asarray(self._obs, np.float32), a))
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.record:
            self._rows.append((np.asarray(self._obs, np.float32), a, bool(terminated or truncated)))
        self._obs = obs
        return obs, r, terminated, truncated, dict(info, env_reward=float(reward))

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(obs [n, d], actions [n, k], episode_end [n]) recorded since the last call."""
        rows, self._rows = self._rows, []
        if not rows:
            return np.zeros((0,) + self.observation_space.shape, np.float32), \
                np.zeros((0,) + self.action_space.shape, np.float32), np.zeros(0, bool)
        o, a, e = zip(*rows)
        return np.stack(o), np.stack(a), np.asarray(e)


def learned_reward_of(model) -> LearnedReward:
    """The ``LearnedReward`` wrapper inside an SB3 model's (vectorised, maybe normalised) env."""
    venv = model.get_env()
    while hasattr(venv, "venv"):
        venv = venv.venv
    env = venv.envs[0]
    while not isinstance(env, LearnedReward):
        env = env.env
    return env


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class OnPolicyConfig:
    """Budget and hyper-parameters of one PPO or TRPO run (SB3's defaults unless noted)."""

    total_timesteps: int = 50_000
    n_steps: int = 2048
    """Environment steps per roll-out (one policy iteration)."""
    batch_size: int = 256
    """Minibatch of PPO's epochs / TRPO's critic updates (SB3: 64 and 128; larger is faster here)."""
    n_epochs: int = 10
    """PPO only: passes over each roll-out."""
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    """PPO only."""
    ent_coef: float = 0.0
    """PPO only."""
    normalize_advantage: bool = True
    """PPO only: standardise the advantages of each minibatch (SB3's default)."""
    target_kl: float = 0.01
    """TRPO only: the KL trust region."""
    hidden: tuple[int, ...] = (64, 64)
    normalize_obs: bool = True
    """Standardise observations with SB3's VecNormalize (frozen at evaluation)."""
    normalize_reward: bool = False
    """Also scale rewards by VecNormalize's running std of the discounted return (rl-zoo's
    ``normalize: true``; needs ``normalize_obs``, the same wrapper)."""
    binary_reward: bool = False
    """Replace the env's reward by 1 at a successful episode's end, else 0 (``BinarySuccess``)."""
    env_kwargs: dict = field(default_factory=dict)
    episodes_per_batch: int = 0
    """PPO only: > 0 makes each roll-out that many whole episodes (``episodic_ppo.EpisodeBatchPPO``,
    the tracking chapter's batch) instead of ``n_steps`` steps."""
    total_episodes: int = 0
    """With ``episodes_per_batch``: stop after this many training episodes, ``total_timesteps``
    then ignored (0: ``total_timesteps`` decides)."""
    ppo_target_kl: float | None = None
    """PPO only: SB3's ``target_kl`` (stop an update's epochs once the KL to the old policy passes
    1.5 x this); None: no limit (SB3's default). ``target_kl`` above is TRPO's trust region."""

    def __post_init__(self) -> None:
        if self.episodes_per_batch < 0 or self.total_episodes < 0 or (self.ppo_target_kl is not None and self.ppo_target_kl <= 0):
            raise ValueError("episodes_per_batch, total_episodes >= 0 and ppo_target_kl > 0 required")
        if min(self.total_timesteps, self.n_steps, self.batch_size, self.n_epochs) < 1:
            raise ValueError("total_timesteps, n_steps, batch_size and n_epochs must be >= 1")
        if not (0 <= self.gamma <= 1 and 0 <= self.gae_lambda <= 1) or self.learning_rate <= 0:
            raise ValueError("gamma, gae_lambda in [0, 1] and learning_rate > 0 required")
        if self.target_kl <= 0 or self.clip_range <= 0:
            raise ValueError("target_kl and clip_range must be > 0")
        if self.normalize_reward and not self.normalize_obs:
            raise ValueError("normalize_reward needs normalize_obs (both are VecNormalize)")


class SB3Policy:
    """A trained SB3 model as a policy for ``col_core.evaluate``: ``act(obs)`` / ``__call__``."""

    def __init__(self, model, obs_norm=None, deterministic: bool = True):
        self.model, self.obs_norm, self.deterministic = model, obs_norm, deterministic

    def act(self, obs) -> np.ndarray:
        o = np.asarray(obs, np.float32)
        if self.obs_norm is not None:
            o = self.obs_norm.normalize_obs(o)
        return self.model.predict(o, deterministic=self.deterministic)[0]

    __call__ = act

    def save(self, path: Path) -> None:
        """``path``/model.zip and, with observation scaling, ``path``/vecnormalize.pkl."""
        path.mkdir(parents=True, exist_ok=True)
        self.model.save(path / "model.zip")
        if self.obs_norm is not None:
            self.obs_norm.save(str(path / "vecnormalize.pkl"))


def make_env(env_id: str, cfg: OnPolicyConfig, reward_fn=None) -> gym.Env:
    env = gym.make(env_id, **cfg.env_kwargs)
    if cfg.binary_reward:
        env = BinarySuccess(env)
    if reward_fn is not None:
        env = LearnedReward(env, reward_fn)
    return env


def _max_episode_steps(env: gym.Env) -> int:
    """The longest episode of ``env``: its own ``max_steps`` (the tracking task's minute) or its TimeLimit's."""
    steps = getattr(env.unwrapped, "max_steps", None) or (env.spec.max_episode_steps if env.spec else None)
    if not steps:
        raise ValueError("episodes_per_batch needs an env with a known longest episode")
    return int(steps)


def _build(algo: str, env: gym.Env, cfg: OnPolicyConfig, seed: int):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    venv = DummyVecEnv([lambda: env])
    venv.seed(seed)
    norm = None
    if cfg.normalize_obs:
        venv = norm = VecNormalize(venv, norm_obs=True, norm_reward=cfg.normalize_reward, gamma=cfg.gamma)
    common = dict(n_steps=cfg.n_steps, batch_size=cfg.batch_size, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                  gae_lambda=cfg.gae_lambda, policy_kwargs={"net_arch": list(cfg.hidden)}, seed=seed,
                  device="cpu", verbose=0)
    if algo == "ppo" and cfg.episodes_per_batch:
        from col_core.learn.episodic_ppo import EpisodeBatchPPO
        common.pop("n_steps")
        model = EpisodeBatchPPO("MlpPolicy", venv, episodes_per_batch=cfg.episodes_per_batch,
                                max_episode_steps=_max_episode_steps(env), total_episodes=cfg.total_episodes,
                                n_epochs=cfg.n_epochs, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
                                normalize_advantage=cfg.normalize_advantage, target_kl=cfg.ppo_target_kl, **common)
    elif algo == "ppo":
        from stable_baselines3 import PPO
        model = PPO("MlpPolicy", venv, n_epochs=cfg.n_epochs, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
                    normalize_advantage=cfg.normalize_advantage, target_kl=cfg.ppo_target_kl,
                    **common)
    elif algo == "trpo":
        from sb3_contrib import TRPO
        model = TRPO("MlpPolicy", venv, target_kl=cfg.target_kl, **common)
    else:
        raise ValueError('algo must be "ppo" or "trpo"')
    return model, norm


class _Callback(BaseCallback):
    """Every ``every`` env steps evaluate the policy; after each roll-out (before the policy
    update) call ``on_rollout(model)``, the reward learner's hook. Logs every finished training
    episode (``episodes``: the seed's training axis is episodes, not env steps)."""

    def __init__(self, eval_fn, every: int, on_rollout):
        super().__init__()
        self.eval_fn, self.every, self.on_rollout, self.next_eval = eval_fn, every, on_rollout, every
        self.curve: list[tuple[int, dict]] = []
        self.episodes: list[dict] = []
        self._length = 0

    def _on_step(self) -> bool:
        self._length += 1
        for done, info in zip(self.locals.get("dones", ()), self.locals.get("infos", ())):
            if done:
                self.episodes.append({"env_steps": int(self.num_timesteps), "length": self._length,
                                      "success": bool(info.get("success", False)),
                                      "env_reward": float(info.get("env_reward", np.nan))})
                self._length = 0
        if self.every and self.eval_fn is not None and self.num_timesteps >= self.next_eval:
            self.curve.append((self.num_timesteps, self.eval_fn()))
            self.next_eval += self.every
        return True

    def _on_rollout_end(self) -> None:
        if self.on_rollout is not None:
            self.on_rollout(self.model)


@dataclass
class OnPolicyResult:
    policy: SB3Policy
    curve: list[tuple[int, dict]]
    """(env steps, evaluation dict) every ``eval_every`` steps (empty without an eval_fn)."""
    env: gym.Env
    """The (wrapped) training env: ``LearnedReward.take()`` is reachable through it."""
    episodes: list[dict] = field(default_factory=list)
    """Every finished training episode of the (stochastic) policy, in order: ``env_steps`` at its
    end, ``length``, ``success`` (``info["success"]``), ``env_reward`` (the env's own final reward
    when a reward wrapper replaced it, else NaN)."""


def train(algo: str, env_id: str, cfg: OnPolicyConfig | None = None, seed: int = 0, *, reward_fn=None,
          eval_fn: Callable[[SB3Policy], dict] | None = None, eval_every: int = 0,
          on_rollout: Callable | None = None, out: Path | None = None) -> OnPolicyResult:
    """Train SB3's PPO (``algo="ppo"``) or sb3-contrib's TRPO (``"trpo"``) on ``env_id``.

    Args:
        reward_fn: a learned reward R_H(s, a) replacing the env's (``LearnedReward``).
        eval_fn: ``policy -> dict``, called every ``eval_every`` env steps (the training curve).
        on_rollout: ``model -> None``, called after each roll-out before the policy update.
        out: where to write ``model.zip``, ``vecnormalize.pkl`` and ``config.json`` (None: nowhere).
    """
    cfg = cfg or OnPolicyConfig()
    env = make_env(env_id, cfg, reward_fn)
    model, norm = _build(algo, env, cfg, seed)
    policy = SB3Policy(model, norm)

    def evaluate_now() -> dict:
        if norm is not None:
            norm.training = False
        try:
            return eval_fn(policy)
        finally:
            if norm is not None:
                norm.training = True

    callback = _Callback(evaluate_now if eval_fn else None, eval_every, on_rollout)
    steps = cfg.total_timesteps
    if cfg.episodes_per_batch and cfg.total_episodes:  # the episode budget ends learn; no step limit before it
        steps = cfg.total_episodes * _max_episode_steps(env)
    model.learn(total_timesteps=steps, callback=callback)
    if norm is not None:
        norm.training = False
    if out is not None:
        policy.save(out)
        (out / "config.json").write_text(json.dumps({"algo": algo, "env_id": env_id, "seed": seed, **asdict(cfg)},
                                                    indent=2, default=str))
    return OnPolicyResult(policy, callback.curve, env, callback.episodes)


def train_ppo(env_id: str, cfg: OnPolicyConfig | None = None, seed: int = 0, **kwargs) -> OnPolicyResult:
    """SB3's ``PPO("MlpPolicy")`` on ``env_id`` (see ``train``)."""
    return train("ppo", env_id, cfg, seed, **kwargs)


def train_trpo(env_id: str, cfg: OnPolicyConfig | None = None, seed: int = 0, **kwargs) -> OnPolicyResult:
    """sb3-contrib's ``TRPO("MlpPolicy")`` on ``env_id`` (see ``train``)."""
    return train("trpo", env_id, cfg, seed, **kwargs)


def load_policy(path: Path) -> SB3Policy:
    """Rebuild a policy saved by ``train(..., out=path)``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    meta = json.loads((path / "config.json").read_text())
    if meta["algo"] == "ppo":
        from stable_baselines3 import PPO as cls
    else:
        from sb3_contrib import TRPO as cls
    model = cls.load(path / "model.zip", device="cpu")
    norm = None
    if (path / "vecnormalize.pkl").exists():
        env = gym.make(meta["env_id"], **meta.get("env_kwargs", {}))
        norm = VecNormalize.load(str(path / "vecnormalize.pkl"), DummyVecEnv([lambda: env]))
        norm.training = False
    return SB3Policy(model, norm)


def quadrotor_ppo_config(gusts: bool = False, **overrides) -> OnPolicyConfig:
    """The seed's PPO baseline on the landing task: binary task-completion reward, calm air,
    rewards scaled, advantages not standardised.

    No advantage standardisation (``normalize_advantage=False``): with a binary reward paid only
    at a successful touchdown, most 2048-step roll-outs (about 10 episodes at a random policy's
    1-2 % success) hold no reward at all; their advantages are then nothing but the critic's
    errors, and SB3's per-minibatch standardisation rescales that noise to unit size, so the
    updates on it are as large as updates on a real signal, in a direction that carries no
    information. Schulman et al.'s PPO does not standardise advantages; SB3 exposes the switch.

    Reward scaling (``normalize_reward=True``, rl-zoo's ``normalize: true`` for SB3's PPO): a
    landing then pays 1 divided by the running std of the (mostly zero) discounted return, up to
    VecNormalize's clip of 10, instead of 1, while the freshly initialised critic's outputs
    (mean |V| about 0.4 in the first roll-out, against true values near 0.01) are what the zero-reward
    advantages are made of; scaling the reward, not the advantages, keeps the rare signal above
    that noise. Both are needed (docs/onpolicy_irl.md, 2-action task, 1e5 steps, tuning seeds
    100-102, not the bench's): either one alone left the policy drifting away from the pad on
    some seeds (final return below a random policy's); together they reached 100 %.

    Calm air by default: the PPO baseline belongs to the seed's demonstrations + interventions
    study (AAAI-19), whose task predates the gust model; the gusts arrive with the later CoL
    chapter, whose task is "a modified version of the environment ... in a simulated gusty
    environment" (the same reading as ``col_core.cycle``). The difference is not small: a linear
    position-feedback policy (sticks = 0.1 per metre towards the pad) lands 100 % of the time in
    calm air and under 10 % with gusts (docs/onpolicy_irl.md). ``gusts=True`` gives the gusty task;
    evaluate in the same air (``make_eval_env``).
    """
    env_kwargs = {**overrides.pop("env_kwargs", {}), "gusts": gusts}
    base = OnPolicyConfig(binary_reward=True, normalize_advantage=False, normalize_reward=True,
                          env_kwargs=env_kwargs)
    return replace(base, **overrides)


def make_eval_env(env_id: str, cfg: OnPolicyConfig) -> gym.Env:
    """The env a policy trained with ``cfg`` is evaluated on: same ``env_kwargs``, own reward."""
    return gym.make(env_id, **cfg.env_kwargs)
