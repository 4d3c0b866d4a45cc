"""The one batch type every buffer yields and every algorithm's ``update`` takes."""

from __future__ import annotations

from typing import NamedTuple

import torch


class Batch(NamedTuple):
    """A minibatch of transitions (all tensors share the leading batch dimension B).

    ``done`` is 1.0 where the episode *terminated* at ``next_obs`` (no bootstrapping); a time
    limit truncation is stored as 0.0. ``is_expert`` marks samples from the expert buffer (human
    or pilot), on which alone the behaviour-cloning term acts. ``weights`` are importance
    weights (prioritized replay; ones otherwise) and ``indices`` the buffer slots the samples
    came from (for priority updates; -1 where not applicable).
    """

    obs: torch.Tensor  # [B, obs_dim] float32
    action: torch.Tensor  # [B, act_dim] float32
    reward: torch.Tensor  # [B] float32
    next_obs: torch.Tensor  # [B, obs_dim] float32
    done: torch.Tensor  # [B] float32
    is_expert: torch.Tensor  # [B] bool
    weights: torch.Tensor  # [B] float32
    indices: torch.Tensor  # [B] int64


def make_batch(obs, action, reward, next_obs, done, is_expert=None, weights=None, indices=None) -> Batch:
    """Build a ``Batch`` from array-likes, filling the optional fields with their defaults."""
    obs_t = torch.as_tensor(obs, dtype=torch.float32)
    n = obs_t.shape[0]
    return Batch(
        obs=obs_t,
        action=torch.as_tensor(action, dtype=torch.float32),
        reward=torch.as_tensor(reward, dtype=torch.float32).reshape(n),
        next_obs=torch.as_tensor(next_obs, dtype=torch.float32),
        done=torch.as_tensor(done, dtype=torch.float32).reshape(n),
        is_expert=(torch.zeros(n, dtype=torch.bool) if is_expert is None
                   else torch.as_tensor(is_expert, dtype=torch.bool).reshape(n)),
        weights=torch.ones(n) if weights is None else torch.as_tensor(weights, dtype=torch.float32).reshape(n),
        indices=(torch.full((n,), -1, dtype=torch.int64) if indices is None
                 else torch.as_tensor(indices, dtype=torch.int64).reshape(n)),
    )
