"""Roll-outs of a policy or pilot: success rate, return and episode length, with seeds.

Episode ``i`` of an evaluation is reset with seed ``seed + i``, so two policies evaluated with
the same seed face the same start positions (and, on the quadrotor, the same gust draws as long
as they take the same number of steps).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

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


def fly_quadrotor(episodes: int = 10, seed: int = 0, gusts: bool = True, pilot: str = "scripted",
                  n_actions: int = 4, on_episode=None) -> dict:
    """The quadrotor task flown by the scripted pilot or the simulated human (``col fly``)."""
    from col_core.envs.quadrotor import QuadrotorLandingEnv
    from col_core.pilots import QuadrotorPilot, quadrotor_human

    env = QuadrotorLandingEnv(gusts=gusts, n_actions=n_actions)
    if pilot == "scripted":
        flyer = QuadrotorPilot(n_actions=n_actions)
    elif pilot == "human":
        flyer = quadrotor_human(n_actions=n_actions, seed=seed)
    else:
        raise ValueError(f"unknown pilot {pilot!r}: choose 'scripted' or 'human'")
    result = evaluate(env, flyer, episodes, seed, on_episode=on_episode)
    result["mean_reward"] = result["mean_return"]  # sparse: the return is the final reward
    return result
