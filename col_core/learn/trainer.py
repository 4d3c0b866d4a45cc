"""The off-policy training loop for CoL, its ablations and DDPG (the seed's Algorithm "CoL").

    load R and R_E with the expert data -> L pre-training updates on R_E only
    -> roll out pi (+ exploration noise), store in R -> after each env step, K updates on
       batches of 25% R_E and 75% R (or one prioritized buffer for CoL+PER)

Human (or simulated human) interventions during roll-outs go into R_E. Evaluations use the
deterministic actor on a separate env, seeded so that every run sees the same start states.
The loop is split into named steps (``_pretrain``, ``_collect``, ``_update``, ``_evaluate``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from col_core.evaluate import evaluate
from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.col import CoL
from col_core.learn.demos import Transitions
from col_core.learn.prioritized import PrioritizedReplay

if TYPE_CHECKING:
    from col_core.learn.interventions import TakeoverRelabel


@dataclass(frozen=True)
class TrainConfig:
    """Budget and bookkeeping of one training run."""

    env_steps: int = 50_000
    """Environment steps of roll-outs after pre-training."""
    updates_per_step: int = 1
    """Gradient updates after each environment step."""
    learning_starts: int = 1_000
    """Agent steps collected before the first post-pre-training update."""
    eval_every: int = 5_000
    """Environment steps between evaluations."""
    eval_episodes: int = 20
    """Episodes of each evaluation during training."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation (the return reported)."""
    eval_seed: int = 10_000
    """Evaluation episode i is seeded ``eval_seed + i`` in every run."""
    seed: int = 0
    """Seed of the networks, the exploration and the demonstrations."""

    def __post_init__(self) -> None:
        if self.env_steps < 0 or self.updates_per_step < 0 or self.eval_every < 1:
            raise ValueError("env_steps, updates_per_step >= 0 and eval_every >= 1 required")
        if self.eval_episodes < 1 or self.final_eval_episodes < 1:
            raise ValueError("evaluation needs at least one episode")


class OUNoise:
    """Ornstein-Uhlenbeck exploration noise (theta 0.15, dt 1), reset every episode."""

    def __init__(self, dim: int, sigma: float, rng: np.random.Generator, theta: float = 0.15):
        self.dim, self.sigma, self.theta, self.rng = dim, sigma, theta, rng
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.dim)

    def __call__(self) -> np.ndarray:
        self.x = self.x - self.theta * self.x + self.sigma * self.rng.standard_normal(self.dim)
        return self.x


class GaussianNoise:
    def __init__(self, dim: int, sigma: float, rng: np.random.Generator):
        self.dim, self.sigma, self.rng = dim, sigma, rng

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        return self.sigma * self.rng.standard_normal(self.dim)


class ZeroNoise(GaussianNoise):
    def __call__(self) -> np.ndarray:
        return np.zeros(self.dim)


_NOISE = {"ou": OUNoise, "gaussian": GaussianNoise, "none": ZeroNoise}

#: An intervention source during roll-outs: (obs, agent_action) -> (executed_action, human).
Intervener = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, bool]]


class OffPolicyTrainer:
    """Runs one training run of an actor-critic (``CoL`` or ``DDPG``) on one env."""

    def __init__(self, env: gym.Env, eval_env: gym.Env, algo: CoL, config: TrainConfig,
                 expert: Transitions | None = None, log: Callable[[dict], None] | None = None,
                 intervener: Intervener | None = None, relabel: TakeoverRelabel | None = None):
        self.env, self.eval_env, self.algo, self.config = env, eval_env, algo, config
        self.log = log or (lambda row: None)
        self.intervener = intervener
        self.relabel = relabel
        """RLIF: rewards from the person's take-overs instead of the env's (``interventions.py``)."""
        self._episode = 0
        self.rng = np.random.default_rng(config.seed)
        ac = algo.config
        obs_dim, act_dim = algo.obs_dim, algo.act_dim
        self.expert_buffer = ExpertBuffer(obs_dim, act_dim, seed=config.seed)
        if ac.prioritized:
            self.per = PrioritizedReplay(ac.buffer_size, obs_dim, act_dim, seed=config.seed + 1)
            self.agent_buffer = None
        else:
            self.per = None
            self.agent_buffer = ReplayBuffer(ac.buffer_size, obs_dim, act_dim, seed=config.seed + 1)
        if expert is not None and len(expert):
            self._load_expert(expert)
        if ac.pretrain_steps and not len(self.expert_buffer):
            raise ValueError("pre-training needs expert data")
        noise_cls = _NOISE[ac.noise]
        self.noise = noise_cls(act_dim, ac.noise_sigma, self.rng)
        self.env_steps = 0
        self.human_samples = 0
        self.history: list[dict] = []
        self._t0 = time.perf_counter()

    # ------------------------------------------------------------------ data
    def _load_expert(self, t: Transitions) -> None:
        """The seed loads R_E and R with the expert data; R's copy is FIFO-evicted later."""
        args = (t.obs, t.action, t.reward, t.next_obs, t.done)
        self.expert_buffer.add_batch(*args)
        if self.per is not None:
            self.per.add_batch(*args, expert=True)
        else:
            self.agent_buffer.add_batch(*args)
        self.algo.set_obs_scaling(t.obs.mean(axis=0), t.obs.std(axis=0))

    def _sample(self, pretraining: bool):
        n = self.algo.config.batch_size
        if pretraining:
            return self.expert_buffer.sample(n)
        if self.per is not None:
            self.per.anneal(min(1.0, self.env_steps / max(1, self.config.env_steps)))
            return self.per.sample(n)
        frac = self.algo.config.expert_fraction if len(self.expert_buffer) else 0.0
        return MixedSampler(self.expert_buffer, self.agent_buffer, frac).sample(n)

    # ------------------------------------------------------------------ phases
    def run(self) -> dict:
        """Pre-train, evaluate, then roll out and update; returns the final evaluation."""
        self._pretrain()
        self._evaluate(self.config.eval_episodes, phase="after_pretraining")
        obs = self._reset(self.config.seed)
        while self.env_steps < self.config.env_steps:
            obs = self._collect(obs)
            if self.env_steps >= self.config.learning_starts:
                for _ in range(self.config.updates_per_step):
                    self._update(pretraining=False)
            if self.env_steps % self.config.eval_every == 0:
                self._evaluate(self.config.eval_episodes, phase="training")
        return self._evaluate(self.config.final_eval_episodes, phase="final")

    def _pretrain(self) -> None:
        for i in range(self.algo.config.pretrain_steps):
            metrics = self._update(pretraining=True)
            if (i + 1) % 1000 == 0:
                self.log({"phase": "pretraining", "updates": self.algo.updates, **metrics})

    def _collect(self, obs: np.ndarray) -> np.ndarray:
        action = np.clip(self.algo.act(obs) + self.noise(), -1.0, 1.0).astype(np.float32)
        human = False
        if self.intervener is not None:
            action, human = self.intervener(obs, action)
        nxt, reward, term, trunc, _ = self.env.step(action)
        args = (obs[None], action[None], np.array([reward]), nxt[None], np.array([float(term)]))
        stored = [(args, human)] if self.relabel is None else self.relabel.step(args, human)
        if term or trunc:
            stored += [] if self.relabel is None else self.relabel.end()
        for t, by_human in stored:
            self._store(t, by_human)
        self.env_steps += 1
        if term or trunc:
            nxt = self._reset(None)
        return nxt

    def _store(self, args, human: bool) -> None:
        if human:  # interventions join the permanent expert buffer
            self.expert_buffer.add_batch(*args)
            self.human_samples += 1
        if self.per is not None:
            self.per.add_batch(*args, expert=human)
        else:
            self.agent_buffer.add_batch(*args)

    def _reset(self, seed: int | None) -> np.ndarray:
        """A new roll-out episode (the person watching it, if any, starts afresh too)."""
        self.noise.reset()
        obs, _ = self.env.reset(seed=seed)
        if self.intervener is not None and hasattr(self.intervener, "reset"):
            self.intervener.reset(self.config.seed * 100_003 + self._episode)
        self._episode += 1
        return obs

    def _update(self, pretraining: bool) -> dict:
        batch = self._sample(pretraining)
        metrics = self.algo.update(batch, pretraining=pretraining)
        if self.per is not None and not pretraining:
            self.per.update_priorities(batch.indices.numpy(), metrics.td_errors.numpy())
        return metrics

    def _evaluate(self, episodes: int, phase: str) -> dict:
        res = evaluate(self.eval_env, self.algo, episodes, seed=self.config.eval_seed)
        row = {
            "phase": phase, "env_steps": self.env_steps, "updates": self.algo.updates,
            "eval_return": res["mean_return"], "eval_se": res["se_return"],
            "eval_success": res["success_rate"], "human_samples": self.human_samples,
            "wall_s": round(time.perf_counter() - self._t0, 1),
        }
        self.history.append(row)
        self.log(row)
        return row
