"""R_H from preferences: a Bradley-Terry reward model and the queue that picks the pairs to ask.

Beside the good / bad model (``reward.RewardModel``), a reward learnt from answers to "A or B?"
between two clips (Christiano et al. 2017; PEBBLE, Lee et al. 2021):

- ``preference_loss``: pure; the cross-entropy of ``P(A > B) = sigmoid(sum r(A) - sum r(B))``
  against the answer (A: 1, B: 0, same: 0.5), from the clips' predicted returns;
- ``PreferenceRewardModel``: the same network and reward form as ``RewardModel`` (a ``PairNet``
  on the run's observation-history features, ``r = r_max tanh(f / 2)`` in [-r_max, r_max]),
  trained by that loss on clips of steps; a drop-in R_H for the actor-critic
  (``reward_tensor``, checkpoints, ``human_reward``);
- ``PreferenceData``: the answered pairs (skips dropped), each clip a block of (s, a) steps;
- ``uncertainty_scores`` / ``select_pairs``: pure; which candidate pairs to ask next, by the
  disagreement of an ensemble's ``P(A > B)`` (its standard deviation over members) or, with one
  model, by how near ``P(A > B)`` is to 0.5 (``1 - |2 P - 1|``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from col_core.learn.networks import PairNet
from col_core.learn.reward import LearnedRewardBase
from col_core.vocab import Preference

#: The Bradley-Terry target of each answer that is learnt from ("skip" teaches nothing).
TARGET = {Preference.A.value: 1.0, Preference.B.value: 0.0, Preference.SAME.value: 0.5}


# ----------------------------------------------------------------------------- the loss (pure)
def segment_returns(step_rewards: torch.Tensor, segment: torch.Tensor, n_segments: int) -> torch.Tensor:
    """Sum of the per-step rewards ``[N]`` of each segment (``segment[i]`` in ``0..n_segments-1``)."""
    return torch.zeros(n_segments, dtype=step_rewards.dtype).index_add(0, segment, step_rewards)


def preference_loss(return_a: torch.Tensor, return_b: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """Bradley-Terry cross-entropy of answered pairs.

    Args:
        return_a, return_b: ``[P]`` predicted returns of each pair's clips.
        target: ``[P]`` 1 (A preferred), 0 (B), 0.5 (same).

    Returns:
        (mean loss, {"loss", "accuracy"}): accuracy over the pairs with a strict answer.
    """
    logits = return_a - return_b
    loss = nn.functional.binary_cross_entropy_with_logits(logits, target)
    strict = target != 0.5
    right = ((logits > 0) == (target > 0.5))[strict]
    acc = float(right.float().mean()) if len(right) else float("nan")
    return loss, {"loss": float(loss.detach()), "accuracy": acc}


# ----------------------------------------------------------------------------- the queue (pure)
def uncertainty_scores(returns_a, returns_b) -> np.ndarray:
    """How unsure the reward model is of each candidate pair, higher first to ask.

    Args:
        returns_a, returns_b: ``[M, P]`` (or ``[P]``: M = 1) the predicted returns of each
            candidate pair's clips by M ensemble members.

    Returns:
        ``[P]``: with M > 1 the standard deviation over members of ``P(A > B)`` (disagreement);
        with M = 1, ``1 - |2 P(A > B) - 1|`` (1 at P = 0.5, 0 when sure).
    """
    ra, rb = np.atleast_2d(np.asarray(returns_a, np.float64)), np.atleast_2d(np.asarray(returns_b, np.float64))
    if ra.shape != rb.shape or ra.ndim != 2 or not (np.isfinite(ra).all() and np.isfinite(rb).all()):
        raise ValueError("returns_a and returns_b must be finite arrays of one shape [M, P]")
    p = 0.5 * (1.0 + np.tanh(0.5 * (ra - rb)))  # sigmoid, without overflow
    return p.std(axis=0) if len(p) > 1 else 1.0 - np.abs(2.0 * p[0] - 1.0)


def select_pairs(scores, k: int) -> np.ndarray:
    """Indices of the ``k`` most uncertain candidates, most uncertain first (ties: lower index first)."""
    s = np.asarray(scores, np.float64).reshape(-1)
    if k < 0 or np.isnan(s).any():
        raise ValueError("k must be >= 0 and the scores not NaN")
    return np.argsort(-s, kind="stable")[: int(k)]


# ----------------------------------------------------------------------------- data
class PreferenceData:
    """Answered pairs of clips (features [H, dim] and actions [H, act_dim] each); skips dropped."""

    def __init__(self, obs_dim: int, act_dim: int):
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.obs: list[np.ndarray] = []
        self.act: list[np.ndarray] = []
        self.pairs: list[tuple[int, int, float]] = []  # (clip a, clip b, target)

    def add(self, obs_a, act_a, obs_b, act_b, answer: str) -> bool:
        """One answered pair; returns whether it was kept (a "skip" is not)."""
        if answer == Preference.SKIP.value:
            return False
        if answer not in TARGET:
            raise ValueError(f"answer must be one of {tuple(TARGET) + (Preference.SKIP.value,)}, got {answer!r}")
        ids = []
        for o, a in ((obs_a, act_a), (obs_b, act_b)):
            o, a = np.asarray(o, np.float32), np.asarray(a, np.float32)
            if o.ndim != 2 or o.shape[1] != self.obs_dim or a.shape != (len(o), self.act_dim) or not len(o):
                raise ValueError(f"a clip needs obs [H, {self.obs_dim}] and actions [H, {self.act_dim}], H > 0")
            if not (np.isfinite(o).all() and np.isfinite(a).all()):
                raise ValueError("clip contains NaN or inf")
            ids.append(len(self.obs))
            self.obs.append(o)
            self.act.append(a)
        self.pairs.append((ids[0], ids[1], TARGET[answer]))
        return True

    def __len__(self) -> int:
        return len(self.pairs)


# ----------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class PreferenceRewardConfig:
    """The Bradley-Terry R_H: ``RewardModelConfig``'s network and reward range, its own fit."""

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "elu"
    lr: float = 1e-3
    batch_pairs: int = 32
    """Pairs per minibatch."""
    fit_steps: int = 500
    r_max: float = 1.0
    weight_decay: float = 1e-4

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.batch_pairs < 1 or self.fit_steps < 0 or self.r_max <= 0 or self.weight_decay < 0:
            raise ValueError("lr > 0, batch_pairs >= 1, fit_steps >= 0, r_max > 0, weight_decay >= 0 required")

    @classmethod
    def like(cls, reward_config) -> PreferenceRewardConfig:
        """The network, reward range and optimiser of a ``RewardModelConfig``."""
        c = reward_config
        return cls(hidden=tuple(c.hidden), activation=c.activation, lr=c.lr, fit_steps=c.fit_steps, r_max=c.r_max,
                   weight_decay=c.weight_decay)


class PreferenceRewardModel(LearnedRewardBase):
    """R_H(s, a) = r_max tanh(f(s, a) / 2), f a ``PairNet``, learnt from answered pairs."""

    config_cls = PreferenceRewardConfig

    def __init__(self, obs_dim: int, act_dim: int, config: PreferenceRewardConfig | None = None, seed: int = 0):
        self.config = config or PreferenceRewardConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        c = self.config
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.net = PairNet(obs_dim, act_dim, c.hidden, c.activation)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        self.updates = 0

    def _reward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.config.r_max * torch.tanh(0.5 * self.net(obs, action))

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """R_H on tensors [B, obs_dim], [B, act_dim] -> [B] (no gradient); 0 before the first fit
        (a model that has seen no answer says nothing, rather than its random initial weights)."""
        if not self.updates:
            return torch.zeros(obs.shape[0])
        return self._reward(obs, action)

    @torch.no_grad()
    def clip_return(self, obs, actions) -> float:
        """The predicted return of one clip (sum of R_H over its steps)."""
        return float(np.sum(self(obs, actions)))

    def fit(self, data: PreferenceData, steps: int | None = None,
            progress: Callable[[int, int], None] | None = None) -> dict[str, float]:
        """``steps`` Adam updates of ``preference_loss`` on minibatches of ``batch_pairs`` pairs."""
        if not len(data):
            raise ValueError("no answered pairs to learn from")
        steps = self.config.fit_steps if steps is None else int(steps)
        pairs = np.asarray(data.pairs, dtype=np.float64)
        metrics = {}
        for i in range(steps):
            idx = self.rng.choice(len(pairs), size=min(self.config.batch_pairs, len(pairs)), replace=False)
            loss, metrics = self._pair_loss(data, pairs[idx])
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
            if progress is not None:
                progress(i + 1, steps)
        with torch.no_grad():
            _, metrics = self._pair_loss(data, pairs)
        return {**metrics, "samples": float(len(pairs))}

    def _pair_loss(self, data: PreferenceData, pairs: np.ndarray) -> tuple[torch.Tensor, dict]:
        clips = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(int)
        o = torch.as_tensor(np.concatenate([data.obs[c] for c in clips]))
        a = torch.as_tensor(np.concatenate([data.act[c] for c in clips]))
        seg = torch.as_tensor(np.repeat(np.arange(len(clips)), [len(data.obs[c]) for c in clips]))
        ret = segment_returns(self._reward(o, a), seg, len(clips))
        n = len(pairs)
        return preference_loss(ret[:n], ret[n:], torch.as_tensor(pairs[:, 2], dtype=torch.float32))
