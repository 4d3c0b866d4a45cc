"""Demonstrations from datasets recorded elsewhere: a Minari dataset as ``Transitions``.

Needs ``minari`` (the ``export`` extra). Its spaces must be the env's: a dataset of another task
(or another observation layout) is refused with both spaces named, before anything is trained.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from col_core.learn.demos import Transitions


class DatasetMismatch(ValueError):
    """A dataset whose observation or action space is not the env's."""


def check_spaces(dataset_id: str, dataset_obs: gym.Space, dataset_act: gym.Space, env: gym.Env) -> None:
    """``DatasetMismatch`` unless the dataset's spaces equal the env's (shape, dtype and bounds)."""
    for what, ours, theirs in (("observation", env.observation_space, dataset_obs),
                               ("action", env.action_space, dataset_act)):  # fmt: skip
        if ours != theirs:
            raise DatasetMismatch(f"dataset {dataset_id!r} has {what} space {theirs}, the env "
                                  f"{getattr(env.spec, 'id', env)!r} has {ours}: not its demonstrations")  # fmt: skip


def minari_transitions(dataset_id: str, env: gym.Env) -> Transitions:
    """Every episode of Minari dataset ``dataset_id`` as transitions for ``env`` (its spaces
    checked first). ``human`` comes from the per-step info of that name where the dataset has it
    (col's exports: ``infos["human"][k + 1]`` is who flew step k), else every step counts as a
    demonstration."""
    import minari

    ds = minari.load_dataset(dataset_id)
    check_spaces(dataset_id, ds.observation_space, ds.action_space, env)
    parts = []
    for i, ep in enumerate(ds.iterate_episodes()):
        n = len(ep.actions)
        human = np.asarray(ep.infos["human"], bool)[1:] if "human" in (ep.infos or {}) else np.ones(n, bool)
        obs = np.asarray(ep.observations, np.float32)
        parts.append(Transitions(
            obs=obs[:-1], action=np.asarray(ep.actions, np.float32), reward=np.asarray(ep.rewards, np.float32),
            next_obs=obs[1:], done=np.asarray(ep.terminations, np.float32), truncated=np.asarray(ep.truncations, bool),
            episode=np.full(n, i, np.int64), human=human,
        ))  # fmt: skip
    if not parts:
        raise ValueError(f"dataset {dataset_id!r} has no episodes")
    return Transitions.concat(parts)
