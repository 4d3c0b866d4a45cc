"""Input scales of a live policy learnt from a growing dataset (the live worker's D_H).

The actor scales its input with fixed buffers ``(obs - mean) / std`` saved in its weights
(``networks.py``). The env's observation bounds are far too loose for this (x in [-200, 200] m
where flights stay within a few metres), so the scales come from the data, and a refresh while
the policy is already trained must not change what it does: ``rescale_inputs`` re-expresses the
first layer for the new scales (``W' = W diag(s_new / s_old)``, ``b' = b + W (m_new - m_old) /
s_old``). Each std is floored (``STD_FLOOR``): a person's first seconds barely move some values
(yaw, body rates), and dividing by that tiny spread would blow up every later input. On history
features the floor is ``STD_FLOOR`` for the current and each past observation and
``ACTION_STD_FLOOR`` for each past stick axis (``std_floor``).
"""

from __future__ import annotations

import numpy as np
import torch

from col_core.learn.history import History
from col_core.learn.networks import Actor

#: Smallest std of each input (the quadrotor's OBS_NAMES order): m, rad, m/s, rad/s, pixels.
STD_FLOOR = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 10.0, 10.0, 5.0],
                     dtype=np.float32)
ACTION_STD_FLOOR = 0.2
"""Smallest std of a past stick axis in the features (axes are in [-1, 1])."""


def std_floor(history: History | None, width: int) -> np.ndarray:
    """The std floor of each input: ``STD_FLOOR`` for the current and each past observation, then
    ``ACTION_STD_FLOOR`` for each past action (``History``'s feature order)."""
    if history is not None and history.obs_dim == len(STD_FLOOR) and history.feature_dim == width:
        return np.concatenate([np.tile(STD_FLOOR, history.k + 1),
                               np.full(history.k * history.act_dim, ACTION_STD_FLOOR, np.float32)]).astype(np.float32)
    if width == len(STD_FLOOR):
        return STD_FLOOR
    return np.full(width, 1e-2, np.float32)


def obs_scales(obs: np.ndarray, history: History | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and floored std of the inputs in ``D_H`` (bare observations, or ``history``'s features)."""
    mean = obs.mean(0).astype(np.float32)
    std = obs.std(0).astype(np.float32)
    return mean, np.maximum(std, std_floor(history, obs.shape[1]))


@torch.no_grad()
def rescale_inputs(actor: Actor, mean: np.ndarray, std: np.ndarray) -> None:
    """Set new input scales and re-express the first layer so that ``actor(obs)`` is unchanged."""
    m0, s0 = actor.obs_mean.clone(), actor.obs_std.clone()
    actor.set_obs_scaling(mean, std)
    m1, s1 = actor.obs_mean, actor.obs_std
    first = actor.net[0]
    first.bias += first.weight @ ((m1 - m0) / s0)
    first.weight *= (s1 / s0)[None, :]
