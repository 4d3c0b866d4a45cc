"""MLP actor (tanh-bounded actions) and critic Q(s, a), with built-in observation scaling.

Observation scaling is a fixed affine map stored in the network (buffers, saved with the
weights): ``(obs - mean) / std``. The quadrotor's observation mixes metres with pixel values
near 160, which saturates an unscaled MLP; the statistics are taken once from the expert data
at the start of training (``set_obs_scaling``) and never change, so a checkpoint is
self-contained. With the defaults (mean 0, std 1) it is the identity.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


def mlp(sizes: Sequence[int], activation: str = "elu", out_activation: nn.Module | None = None,
        layer_norm: bool = False) -> nn.Sequential:
    """Fully connected layers ``sizes[0] -> ... -> sizes[-1]`` with ``activation`` between
    (after a ``LayerNorm`` of each hidden layer when ``layer_norm``: RLPD's critic, which keeps
    Q from extrapolating far beyond the data at a high update-to-data ratio)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; choose from {sorted(ACTIVATIONS)}")
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            if layer_norm:
                layers.append(nn.LayerNorm(sizes[i + 1]))
            layers.append(ACTIVATIONS[activation]())
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


class _Scaled(nn.Module):
    def __init__(self, obs_dim: int):
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def set_obs_scaling(self, mean, std, min_std: float = 1e-3) -> None:
        """Fix the observation scaling (e.g. from the expert data)."""
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(self.obs_mean.shape)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(self.obs_std.shape)
        self.obs_mean.copy_(mean)
        self.obs_std.copy_(torch.clamp(std, min=min_std))

    def scale(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std


class Actor(_Scaled):
    """Deterministic policy ``pi(s)`` with outputs in [-1, 1] (tanh), or unbounded (``bounded=False``:
    a linear output, e.g. the mean of DAPG's Gaussian policy)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (128, 128, 128),
                 activation: str = "elu", init_std: float | None = None, bounded: bool = True):
        super().__init__(obs_dim)
        self.net = mlp([obs_dim, *hidden, act_dim], activation, nn.Tanh() if bounded else None)
        if init_std is not None:
            _normal_init(self.net, init_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.scale(obs))

    @torch.no_grad()
    def act(self, obs) -> np.ndarray:
        """Deterministic action for one observation (float32 numpy; in [-1, 1] when bounded)."""
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)
        return self(o)[0].numpy()


class EnsembleActor(nn.Module):
    """The mean action of ``n`` actors trained independently on the same data (``BCConfig.ensemble``).

    On a few demonstrations one network's errors are partly the luck of its initialisation and
    its minibatches; averaging independently trained members cancels that part (measured on the
    quadrotor in gusts: docs/learning.md, "Observation history")."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (128, 128, 128),
                 activation: str = "elu", init_std: float | None = None, n: int = 2):
        super().__init__()
        if n < 2:
            raise ValueError("an ensemble has at least 2 members (use Actor for one)")
        self.members = nn.ModuleList(Actor(obs_dim, act_dim, hidden, activation, init_std) for _ in range(n))

    def member_outputs(self, obs: torch.Tensor) -> torch.Tensor:
        """Each member's action, ``[n, B, act_dim]``."""
        return torch.stack([m(obs) for m in self.members])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.member_outputs(obs).mean(0)

    def set_obs_scaling(self, mean, std, min_std: float = 1e-3) -> None:
        for m in self.members:
            m.set_obs_scaling(mean, std, min_std)

    act = Actor.act  # one observation in, the members' mean action out (float32 numpy)


def make_actor(obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str, init_std: float | None = None,
               ensemble: int = 1) -> Actor | EnsembleActor:
    """One actor, or the mean of ``ensemble`` of them."""
    if ensemble == 1:
        return Actor(obs_dim, act_dim, hidden, activation, init_std=init_std)
    return EnsembleActor(obs_dim, act_dim, hidden, activation, init_std, n=ensemble)


class PairNet(_Scaled):
    """A scalar of a state-action pair, ``f(s, a)``: the observation (scaled) and the action are
    concatenated into one MLP. The one network of every (s, a) -> scalar learner: the critic's
    ``Q(s, a)`` (``Critic``), R_H's logits (``reward.RewardModel``), GAIL's discriminator and
    GCL's cost (``gail.py``, ``gcl.py``)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (128, 128, 128),
                 activation: str = "elu", layer_norm: bool = False):
        super().__init__(obs_dim)
        self.net = mlp([obs_dim + act_dim, *hidden, 1], activation, layer_norm=layer_norm)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self.scale(obs), action], dim=-1)).squeeze(-1)


#: The action value ``Q(s, a)`` of the actor-critics.
Critic = PairNet


class CriticEnsemble(nn.Module):
    """``n`` independent critics (RLPD / REDQ): each learns the TD target, the target is the
    minimum over a random subset of ``target_subset`` target members, and the actor follows the
    members' mean. ``forward`` is the mean, so every caller of a critic (the advantage estimate,
    switching) reads it as one Q."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (128, 128, 128),
                 activation: str = "elu", n: int = 2, layer_norm: bool = False, target_subset: int = 2):
        super().__init__()
        if n < 2 or not 1 <= target_subset <= n:
            raise ValueError("an ensemble has n >= 2 members and 1 <= target_subset <= n")
        self.target_subset = int(target_subset)
        self.members = nn.ModuleList(PairNet(obs_dim, act_dim, hidden, activation, layer_norm) for _ in range(n))

    def member_values(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Each member's Q, ``[n, B]``."""
        return torch.stack([m(obs, action) for m in self.members])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.member_values(obs, action).mean(0)

    def set_obs_scaling(self, mean, std, min_std: float = 1e-3) -> None:
        for m in self.members:
            m.set_obs_scaling(mean, std, min_std)


def make_critic(obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str, ensemble: int = 1,
                layer_norm: bool = False, target_subset: int = 2) -> PairNet | CriticEnsemble:
    """One critic (the seed's), or an ensemble of ``ensemble`` (``CoLConfig.critic_ensemble``)."""
    if ensemble == 1:
        return PairNet(obs_dim, act_dim, hidden, activation, layer_norm)
    return CriticEnsemble(obs_dim, act_dim, hidden, activation, ensemble, layer_norm, target_subset)


def _normal_init(net: nn.Module, std: float) -> None:
    """The seed's "weights sampled from a normal distribution" (demonstrations chapter)."""
    for m in net.modules():
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0.0, std)
            nn.init.zeros_(m.bias)
