"""SB3's PPO with roll-outs of whole episodes: the seed's "number of episodes per training batch".

The tracking chapter (Table hyperparameters_tt) sizes each policy update by episodes (20, 60 or
100), not by environment steps as SB3's ``n_steps`` does, and its episodes end early when the
target leaves the frame, so a fixed step count would mix partial episodes and change the batch's
episode count as the policy improves. ``EpisodeBatchPPO`` keeps everything of
``stable_baselines3.PPO`` (the clipped loss, GAE, the epochs, ``target_kl``'s early stop) and
replaces only ``collect_rollouts``: it collects exactly ``episodes_per_batch`` whole episodes
into a roll-out buffer sized for the longest possible batch (``episodes_per_batch *
max_episode_steps``) and then marks the buffer full at the steps it holds. Time-limit ends are
bootstrapped with the value of the last observation, as SB3 does (its issue 633).
``total_episodes`` (> 0) ends ``learn`` once that many episodes were collected.

One environment only (``DummyVecEnv`` of one env, as ``col_core.learn.onpolicy`` builds).
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.utils import obs_as_tensor


class EpisodeBatchPPO(PPO):
    """``PPO`` whose every roll-out is ``episodes_per_batch`` whole episodes."""

    def __init__(self, *args, episodes_per_batch: int, max_episode_steps: int, total_episodes: int = 0, **kwargs):
        if episodes_per_batch < 1 or max_episode_steps < 1 or total_episodes < 0:
            raise ValueError("episodes_per_batch, max_episode_steps >= 1 and total_episodes >= 0 required")
        self.episodes_per_batch, self.total_episodes, self.episodes_done = episodes_per_batch, total_episodes, 0
        kwargs["n_steps"] = episodes_per_batch * max_episode_steps  # the buffer's capacity
        super().__init__(*args, **kwargs)
        if self.env.num_envs != 1:
            raise ValueError("EpisodeBatchPPO drives one environment")
        self._capacity = self.n_steps

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """Fill ``rollout_buffer`` with ``episodes_per_batch`` episodes (``n_rollout_steps`` unused)."""
        if self.total_episodes and self.episodes_done >= self.total_episodes:
            return False
        self.policy.set_training_mode(False)
        rollout_buffer.buffer_size = self._capacity
        rollout_buffer.reset()
        callback.on_rollout_start()
        episodes = 0
        while episodes < self.episodes_per_batch:
            if rollout_buffer.full:
                raise RuntimeError("an episode ran past max_episode_steps")
            with th.no_grad():
                actions, values, log_probs = self.policy(obs_as_tensor(self._last_obs, self.device))
            actions = actions.cpu().numpy()
            new_obs, rewards, dones, infos = env.step(np.clip(actions, self.action_space.low, self.action_space.high))
            self.num_timesteps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            if dones[0] and infos[0].get("terminal_observation") is not None and infos[0].get("TimeLimit.truncated"):
                with th.no_grad():
                    terminal = self.policy.obs_to_tensor(infos[0]["terminal_observation"])[0]
                    rewards[0] += self.gamma * self.policy.predict_values(terminal)[0].item()
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
            self._last_obs, self._last_episode_starts = new_obs, dones
            episodes += int(dones[0])
        # the buffer holds pos steps: SB3's get() and GAE read buffer_size, so that is what it becomes
        rollout_buffer.buffer_size, rollout_buffer.full = rollout_buffer.pos, True
        with th.no_grad():
            last_values = self.policy.predict_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=last_values, dones=dones)
        self.episodes_done += episodes
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True
