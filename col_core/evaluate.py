"""Roll-outs of a policy or pilot: success rate, return and episode length, with seeds.

Episode ``i`` of an evaluation is reset with seed ``seed + i``, so two policies evaluated with
the same seed face the same start positions (and, on the quadrotor, the same gust draws as long
as they take the same number of steps).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class EpisodeResult:
    ret: float
    length: int
    success: bool
    info: dict


def _act_fn(policy) -> Callable[[np.ndarray], np.ndarray]:
    return policy.act if hasattr(policy, "act") else policy


def run_episode(env: gym.Env, policy, seed: int | None = None) -> EpisodeResult:
    """One episode of ``policy`` (an object with ``act(obs)`` or a callable ``obs -> action``)."""
    if hasattr(policy, "reset"):
        policy.reset(seed)
    act = _act_fn(policy)
    obs, info = env.reset(seed=seed)
    ret, length = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        ret += float(reward)
        length += 1
        if terminated or truncated:
            break
    info = dict(info, reward=float(reward))
    return EpisodeResult(ret, length, bool(info.get("success", False)), info)


def evaluate(env: gym.Env, policy, episodes: int = 100, seed: int = 0,
             on_episode: Callable[[int, dict, int], None] | None = None) -> dict:
    """Run ``episodes`` seeded episodes; return rates, means and standard errors."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    results = []
    for i in range(episodes):
        res = run_episode(env, policy, seed + i)
        results.append(res)
        if on_episode is not None:
            on_episode(i, dict(res.info, step=res.length), episodes)
    returns = np.array([r.ret for r in results])
    successes = sum(r.success for r in results)
    return {
        "episodes": episodes,
        "successes": successes,
        "success_rate": successes / episodes,
        "mean_return": float(returns.mean()),
        "se_return": float(returns.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else 0.0,
        "mean_length": float(np.mean([r.length for r in results])),
        "returns": returns,
    }


@dataclass(frozen=True)
class FlyConfig:
    """``col fly``: who flies the quadrotor task, on which variant, how many seeded episodes."""

    episodes: int = 10
    """Seeded episodes (episode i: seed + i)."""
    seed: int = 0
    """Seed of the first episode and of the simulated human."""
    gusts: bool = True
    """Gusts (``--no-gusts``: calm air)."""
    pilot: Literal["scripted", "human"] = "scripted"
    """The scripted expert or the simulated human."""
    actions: Literal[2, 3, 4] = 4
    """Task variant: 4 (the full stick), 3 or 2 actions."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError("--episodes must be >= 1")
        if self.pilot not in ("scripted", "human"):
            raise ValueError(f"unknown pilot {self.pilot!r}: choose 'scripted' or 'human'")
        if self.actions not in (2, 3, 4):
            raise ValueError("--actions must be 2, 3 or 4")


def fly_quadrotor(config: FlyConfig = FlyConfig(), on_episode=None) -> dict:
    """The quadrotor task flown by the scripted pilot or the simulated human (``col fly``)."""
    from col_core.envs.quadrotor import QuadrotorLandingEnv
    from col_core.pilots import QuadrotorPilot, quadrotor_human

    episodes, seed, n_actions = config.episodes, config.seed, config.actions
    env = QuadrotorLandingEnv(gusts=config.gusts, n_actions=n_actions)
    if config.pilot == "scripted":
        flyer = QuadrotorPilot(n_actions=n_actions)
    else:
        flyer = quadrotor_human(n_actions=n_actions, seed=seed)
    result = evaluate(env, flyer, episodes, seed, on_episode=on_episode)
    result["mean_reward"] = result["mean_return"]  # sparse: the return is the final reward
    return result
