"""``col/LunarLanderContinuousSparse-v0``: gymnasium's lander with its reward paid at the end.

SPEC §5: the sparse variant is the standard ``LunarLanderContinuous`` whose per-step rewards are
summed during the roll-out and paid only at the episode's last step (0 before). The dense
variant is gymnasium's own ``LunarLanderContinuous-v3``, used as is.

The episode's last step is the one that terminates *or* truncates, so the time limit must sit
inside this wrapper: ``make_sparse_lunar`` builds the dense env with ``gymnasium.make`` (which
adds its 1000-step ``TimeLimit``) and wraps that. Pass ``max_episode_steps`` to
``make_sparse_lunar`` itself; ``gymnasium.make("col/LunarLanderContinuousSparse-v0",
max_episode_steps=n)`` would put a second ``TimeLimit`` *outside* the wrapper, whose
truncation this wrapper never sees, so that episode would pay nothing.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

DENSE_ID = "LunarLanderContinuous-v3"


class SparseRewardWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Pays the sum of the wrapped env's rewards at the episode's last step, 0 before.

    ``info["dense_reward"]`` is the wrapped env's reward for the step and
    ``info["dense_return"]`` the running sum, so learning curves can still be drawn in the dense
    return the seed reports.
    """

    def __init__(self, env: gym.Env) -> None:
        """Wraps ``env``; it must signal its own time limit (truncation) to be paid on it."""
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._dense_return = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets the wrapped env and the running sum."""
        self._dense_return = 0.0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Steps the wrapped env; the reward is the dense return on the last step, else 0."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        dense = float(reward)
        self._dense_return += dense
        # A new dict: the wrapped env's info object is not ours to mutate.
        info = {**info, "dense_reward": dense, "dense_return": self._dense_return}
        sparse = self._dense_return if (terminated or truncated) else 0.0
        return obs, sparse, terminated, truncated, info


def make_sparse_lunar(**kwargs: Any) -> SparseRewardWrapper:
    """The sparse lander: ``gymnasium.make(DENSE_ID, **kwargs)`` inside ``SparseRewardWrapper``.

    Args:
        **kwargs: passed to ``gymnasium.make`` (e.g. ``max_episode_steps``, ``render_mode``,
            ``enable_wind``).

    Returns:
        The wrapped env; its time limit sits inside the wrapper, so truncation pays.
    """
    return SparseRewardWrapper(gym.make(DENSE_ID, **kwargs))
